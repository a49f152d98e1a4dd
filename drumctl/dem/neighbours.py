"""Neighbour search: linked cells feeding a Verlet list (CSR of pairs) with a skin.

The list holds every pair whose centres are closer than ``r_i + r_j + skin``. It is valid until
some particle has moved more than half the skin since the build (then two particles may have
closed the whole skin between them), so the integrator rebuilds only then.

Layout (all arrays owned by the caller, nothing allocated here):

* ``start[i] : start[i + 1]`` indexes row ``i`` of ``nbr``: the partners of particle ``i``
  that come after it in cell order (each pair is held once, by the particle of lower rank in
  the cell sort of the build), so the force loop streams through memory;
* ``hist[k]`` is the tangential spring (3 floats) of list entry ``k``, seen from the row's
  particle. On a rebuild every spring is moved to its pair's new entry (and changes sign if the
  pair now sits in the other particle's row), so contact history survives rebuilds.

A build sorts the particles into cells (their coordinates copied in cell order, so that the
search reads contiguous memory), searches the cells in runs of three consecutive cells and only
the runs that can hold higher ranks, writes the rows in rank order, moves the springs over and
copies the rows into particle order.

Cells cover the box ``[-R, R]^2 x [0, L]`` of the drum; particles slightly outside (pressed into
the wall) are clamped into the edge cells. Along a periodic axis the cells wrap and distances use
the minimum image.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


@njit(cache=True)
def _cell_of(x, y, z, x0, inv_cs, ncx, ncy, ncz):
    cx = int(math.floor((x - x0) * inv_cs[0]))
    cy = int(math.floor((y - x0) * inv_cs[1]))
    cz = int(math.floor(z * inv_cs[2]))
    cx = min(max(cx, 0), ncx - 1)
    cy = min(max(cy, 0), ncy - 1)
    cz = min(max(cz, 0), ncz - 1)
    return cx, cy, cz


@njit(cache=True, error_model="numpy")
def _sort_into_cells(pos, radius, grid, cell_start, pcell, order, rank, cpos):
    # Counting sort of the particles by cell: rank r holds particle order[r], the particles of
    # cell c have ranks cell_start[c]:cell_start[c + 1], and cpos[:, r] = (x, y, z, radius) of
    # rank r, so that the search below reads neighbours from contiguous memory.
    n = pos.shape[1]
    x0 = grid[0]
    inv_cs = grid[1:4]
    ncx = int(grid[4])
    ncy = int(grid[5])
    ncz = int(grid[6])
    ncells = ncx * ncy * ncz
    for c in range(ncells + 1):
        cell_start[c] = 0
    for i in range(n):
        cx, cy, cz = _cell_of(pos[0, i], pos[1, i], pos[2, i], x0, inv_cs, ncx, ncy, ncz)
        c = (cz * ncy + cy) * ncx + cx
        pcell[i] = c
        cell_start[c + 1] += 1
    for c in range(ncells):
        cell_start[c + 1] += cell_start[c]
    for i in range(n):
        c = pcell[i]
        # cell_start[c] is used as a running cursor, restored below
        r = cell_start[c]
        order[r] = i
        rank[i] = r
        cpos[0, r] = pos[0, i]
        cpos[1, r] = pos[1, i]
        cpos[2, r] = pos[2, i]
        cpos[3, r] = radius[i]
        cell_start[c] += 1
    for c in range(ncells, 0, -1):
        cell_start[c] = cell_start[c - 1]
    cell_start[0] = 0


@njit(cache=True, error_model="numpy")
def _rows(r0, r1, base, limit, skin, grid, periodic, length, cell_start, pcell, order, cpos,
          new_start, new_end, new_nbr):
    # Rows of ranks r0..r1 (row r: particle order[r]), written from offset ``base`` on;
    # returns the end offset, or -1 if the rows would pass ``limit``. Row r holds the partners
    # of higher rank: those in later cells of the 3x3x3 block, and the later ones of its own
    # cell.
    ncx = int(grid[4])
    ncy = int(grid[5])
    ncz = int(grid[6])
    # z offsets without duplicates when the periodic axis has fewer than 3 cells
    if periodic:
        if ncz >= 3:
            zlo, zhi = -1, 1
        elif ncz == 2:
            zlo, zhi = 0, 1
        else:
            zlo, zhi = 0, 0
    else:
        zlo, zhi = -1, 1
    half = 0.5 * length
    count = base
    for r in range(r0, r1):
        new_start[r] = count
        xi = cpos[0, r]
        yi = cpos[1, r]
        zi = cpos[2, r]
        ri = cpos[3, r] + skin
        c = pcell[order[r]]
        cx = c % ncx
        cy = (c // ncx) % ncy
        cz = c // (ncx * ncy)
        own_row = c - cx
        for oz in range(zlo, zhi + 1):
            z = cz + oz
            if periodic:
                if z < 0:
                    z += ncz
                elif z >= ncz:
                    z -= ncz
            elif z < 0 or z >= ncz:
                continue
            for oy in range(-1, 2):
                y = cy + oy
                if y < 0 or y >= ncy:
                    continue
                # cells x-1..x+1 of a row of cells are consecutive, and so are their particles:
                # one range per row. Rows before the particle's own hold only lower ranks.
                row = (z * ncy + y) * ncx
                if row < own_row:
                    continue
                p0 = r + 1 if row == own_row else cell_start[row + max(cx - 1, 0)]
                p1 = cell_start[row + min(cx + 1, ncx - 1) + 1]
                if count + (p1 - p0) > limit:
                    return -1
                for p in range(p0, p1):
                    # branch-free: write the candidate, keep it by advancing the count
                    dx = cpos[0, p] - xi
                    dy = cpos[1, p] - yi
                    dz = cpos[2, p] - zi
                    if periodic:
                        dz = dz - length if dz > half else dz
                        dz = dz + length if dz < -half else dz
                    cut = ri + cpos[3, p]
                    new_nbr[count] = order[p]
                    count += 1 if dx * dx + dy * dy + dz * dz < cut * cut else 0
        new_end[r] = count
    return count


@njit(cache=True, error_model="numpy")
def _carry_history(i0, i1, old_start, old_nbr, old_hist, new_start, new_end, new_nbr, new_hist,
                   rank):
    # Move the springs of the old rows of particles i0..i1 to the new list, whose rows are in
    # rank order (row rank[i] is particle i's) and whose springs are zero. A pair (i, j) sits in
    # the new row of i or, if j now ranks first, in the row of j: the spring is then seen from
    # j, and changes sign.
    for i in range(i0, i1):
        for a in range(old_start[i], old_start[i + 1]):
            hx = old_hist[a, 0]
            hy = old_hist[a, 1]
            hz = old_hist[a, 2]
            if hx == 0.0 and hy == 0.0 and hz == 0.0:  # not in contact: nothing to carry
                continue
            j = old_nbr[a]
            rn = rank[i]
            placed = False
            for b in range(new_start[rn], new_end[rn]):
                if new_nbr[b] == j:
                    new_hist[b, 0] = hx
                    new_hist[b, 1] = hy
                    new_hist[b, 2] = hz
                    placed = True
                    break
            if not placed:
                rn = rank[j]
                for b in range(new_start[rn], new_end[rn]):
                    if new_nbr[b] == i:
                        new_hist[b, 0] = -hx
                        new_hist[b, 1] = -hy
                        new_hist[b, 2] = -hz
                        break


@njit(cache=True, error_model="numpy")
def _particle_starts(n, rank, tmp_start, tmp_end, start):
    # row offsets in particle order from the lengths of the rows in rank order
    start[0] = 0
    for i in range(n):
        r = rank[i]
        start[i + 1] = start[i] + tmp_end[r] - tmp_start[r]


@njit(cache=True, error_model="numpy")
def _copy_rows(i0, i1, rank, tmp_start, tmp_end, tmp_nbr, tmp_hist, start, nbr, hist):
    # rows of particles i0..i1 from rank order (tmp) to particle order (the list)
    for i in range(i0, i1):
        r = rank[i]
        q = start[i]
        for b in range(tmp_start[r], tmp_end[r]):
            nbr[q] = tmp_nbr[b]
            hist[q, 0] = tmp_hist[b, 0]
            hist[q, 1] = tmp_hist[b, 1]
            hist[q, 2] = tmp_hist[b, 2]
            q += 1


@njit(cache=True, error_model="numpy")
def build_list(pos, radius, skin, grid, periodic, length, cell_start, pcell, cpos, rank,
               cell_order, start, nbr, hist, tmp_start, tmp_end, tmp_nbr, tmp_hist):
    """Rebuild the Verlet list ``start/nbr/hist`` in place, carrying the history over.

    Parameters
    ----------
    pos : (3, N) float64
    radius : (N,) float64
    skin : float
    grid : (7,) float64
        ``x0, 1/csx, 1/csy, 1/csz, ncx, ncy, ncz`` (see :func:`cell_grid`).
    periodic : bool
        Wrap cells and distances along z with period ``length``.
    cell_start : (ncells + 1,) int64, pcell : (N,) int64, cpos : (4, N) float64,
    rank : (N,) int64, cell_order : (N,) uint32
        Scratch for the sort of the particles into cells.
    start : (N + 1,) int64, nbr : (cap,) uint32, hist : (cap, 3) float64
        The list: the partners of particle ``i`` are ``nbr[start[i]:start[i + 1]]``, and
        ``hist`` holds the spring of each entry.
    tmp_start, tmp_end : (N,) int64, tmp_nbr : (cap,) uint32, tmp_hist : (cap, 3) float64
        Scratch for the new list in rank order.

    Returns
    -------
    int
        Number of list entries, or -1 if the capacity is too small (the list is then
        untouched).
    """
    n = pos.shape[1]
    _sort_into_cells(pos, radius, grid, cell_start, pcell, cell_order, rank, cpos)
    count = _rows(0, n, 0, tmp_nbr.shape[0], skin, grid, periodic, length, cell_start, pcell,
                  cell_order, cpos, tmp_start, tmp_end, tmp_nbr)
    if count < 0:
        return -1
    for q in range(count):
        tmp_hist[q, 0] = 0.0
        tmp_hist[q, 1] = 0.0
        tmp_hist[q, 2] = 0.0
    _carry_history(0, n, start, nbr, hist, tmp_start, tmp_end, tmp_nbr, tmp_hist, rank)
    _particle_starts(n, rank, tmp_start, tmp_end, start)
    _copy_rows(0, n, rank, tmp_start, tmp_end, tmp_nbr, tmp_hist, start, nbr, hist)
    return count


@njit(cache=True, error_model="numpy", parallel=True)
def build_list_parallel(pos, radius, skin, grid, periodic, length, cell_start, pcell, cpos,
                        rank, cell_order, start, nbr, hist, tmp_start, tmp_end, tmp_nbr,
                        tmp_hist, ends):
    """:func:`build_list` on ``T = ends.shape[0]`` threads.

    Thread ``c`` builds its share of the rows into slab ``c`` of the scratch ``tmp_*``; the
    springs are carried over from the current list (its rows split between the threads, each
    pair has one destination); then the rows are copied into the list in particle order.
    Returns the number of entries, or -1 if a slab is too small (the list is then untouched).
    """
    n = pos.shape[1]
    T = ends.shape[0]
    slab = tmp_nbr.shape[0] // T
    chunk = (n + T - 1) // T
    _sort_into_cells(pos, radius, grid, cell_start, pcell, cell_order, rank, cpos)
    for c in prange(T):
        ends[c] = _rows(min(n, c * chunk), min(n, (c + 1) * chunk), c * slab, (c + 1) * slab,
                        skin, grid, periodic, length, cell_start, pcell, cell_order, cpos,
                        tmp_start, tmp_end, tmp_nbr)
    total = 0
    for c in range(T):
        if ends[c] < 0:
            return -1
        total += ends[c] - c * slab
    for c in prange(T):
        for q in range(c * slab, ends[c]):
            tmp_hist[q, 0] = 0.0
            tmp_hist[q, 1] = 0.0
            tmp_hist[q, 2] = 0.0
    for c in prange(T):
        _carry_history(min(n, c * chunk), min(n, (c + 1) * chunk), start, nbr, hist,
                       tmp_start, tmp_end, tmp_nbr, tmp_hist, rank)
    _particle_starts(n, rank, tmp_start, tmp_end, start)
    for c in prange(T):
        _copy_rows(min(n, c * chunk), min(n, (c + 1) * chunk), rank, tmp_start, tmp_end,
                   tmp_nbr, tmp_hist, start, nbr, hist)
    return total


def cell_grid(drum_radius: float, length: float, cutoff: float) -> np.ndarray:
    """Cell grid over the drum's box with cells at least ``cutoff`` wide.

    Returns the ``grid`` vector of :func:`build_list` and the number of cells.

    Parameters
    ----------
    drum_radius : float
        m.
    length : float
        Drum length, m.
    cutoff : float
        Smallest cell width, m.
    """
    extent = 2.0 * drum_radius
    ncx = max(1, int(extent // cutoff))
    ncz = max(1, int(length // cutoff))
    grid = np.array([-drum_radius, ncx / extent, ncx / extent, ncz / length, ncx, ncx, ncz],
                    dtype=np.float64)
    return grid, ncx * ncx * ncz


def all_pairs(pos: np.ndarray, radius: np.ndarray, skin: float, periodic: bool,
              length: float) -> set[tuple[int, int]]:
    """Reference: every pair ``i < j`` closer than ``r_i + r_j + skin`` (NumPy, O(N^2)).

    Parameters
    ----------
    pos : ndarray, shape (3, N)
        Centres, m.
    radius : ndarray, shape (N,)
        Radii, m.
    skin : float
        Verlet skin, m.
    periodic : bool
        Periodic along z.
    length : float
        The period, m.
    """
    d = pos[:, None, :] - pos[:, :, None]
    if periodic:
        d[2] -= length * np.round(d[2] / length)
    dist2 = np.einsum("kij,kij->ij", d, d)
    cut = radius[:, None] + radius[None, :] + skin
    i, j = np.nonzero(np.triu(dist2 < cut * cut, k=1))
    return set(zip(i.tolist(), j.tolist()))


def list_pairs(start: np.ndarray, nbr: np.ndarray) -> set[tuple[int, int]]:
    """The pairs ``(i, j)``, ``i < j``, held by a list, as a set (to compare with
    :func:`all_pairs`).

    Parameters
    ----------
    start, nbr : ndarray of int
        The list: the neighbours of ``i`` are ``nbr[start[i]:start[i + 1]]``.
    """
    out = set()
    for i in range(start.shape[0] - 1):
        for k in range(start[i], start[i + 1]):
            j = int(nbr[k])
            out.add((min(i, j), max(i, j)))
    return out
