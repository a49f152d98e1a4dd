"""Neighbour search: linked cells feeding a Verlet list (CSR of pairs i < j) with a skin.

The list holds every pair whose centres are closer than ``r_i + r_j + skin``. It is valid until
some particle has moved more than half the skin since the build (then two particles may have
closed the whole skin between them), so the integrator rebuilds only then.

Layout (all arrays owned by the caller, nothing allocated here):

* ``start[i] : start[i + 1]`` indexes row ``i`` of ``nbr`` (partners ``j > i``, sorted), so the
  force loop streams through memory;
* ``hist[k]`` is the tangential spring (3 floats) of list entry ``k``. On a rebuild the new rows
  are matched against the old ones by partner id, so contact history survives rebuilds.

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
def _sort_into_cells(pos, grid, cell_start, cell_items, pcell):
    # counting sort of particles by cell: cell c holds cell_items[cell_start[c]:cell_start[c+1]]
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
        cell_items[cell_start[c]] = i
        cell_start[c] += 1
    for c in range(ncells, 0, -1):
        cell_start[c] = cell_start[c - 1]
    cell_start[0] = 0


@njit(cache=True, error_model="numpy")
def _rows(i0, i1, base, limit, pos, radius, skin, grid, periodic, length, cell_start,
          cell_items, pcell, old_start, old_nbr, old_hist, new_start, new_nbr, new_hist):
    # Rows i0..i1 of the list, written from offset ``base`` on; returns the end offset, or -1
    # if the rows would pass ``limit``.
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
    for i in range(i0, i1):
        new_start[i] = count
        xi = pos[0, i]
        yi = pos[1, i]
        zi = pos[2, i]
        ri = radius[i] + skin
        c = pcell[i]
        cx = c % ncx
        cy = (c // ncx) % ncy
        cz = c // (ncx * ncy)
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
                for ox in range(-1, 2):
                    x = cx + ox
                    if x < 0 or x >= ncx:
                        continue
                    cc = (z * ncy + y) * ncx + x
                    for p in range(cell_start[cc], cell_start[cc + 1]):
                        # branch-free: write the candidate, keep it by advancing the count
                        if count >= limit:
                            return -1
                        j = cell_items[p]
                        dx = pos[0, j] - xi
                        dy = pos[1, j] - yi
                        dz = pos[2, j] - zi
                        if periodic:
                            dz = dz - length if dz > half else dz
                            dz = dz + length if dz < -half else dz
                        cut = ri + radius[j]
                        near = (dx * dx + dy * dy + dz * dz < cut * cut) and (j > i)
                        new_nbr[count] = j
                        count += 1 if near else 0
        # sort the row by partner (rows are short: insertion sort)
        s = new_start[i]
        for a in range(s + 1, count):
            v = new_nbr[a]
            b = a - 1
            while b >= s and new_nbr[b] > v:
                new_nbr[b + 1] = new_nbr[b]
                b -= 1
            new_nbr[b + 1] = v
        # carry the history over: merge the sorted old and new rows
        a = old_start[i]
        a_end = old_start[i + 1]
        for b in range(s, count):
            j = new_nbr[b]
            while a < a_end and old_nbr[a] < j:
                a += 1
            if a < a_end and old_nbr[a] == j:
                new_hist[b, 0] = old_hist[a, 0]
                new_hist[b, 1] = old_hist[a, 1]
                new_hist[b, 2] = old_hist[a, 2]
            else:
                new_hist[b, 0] = 0.0
                new_hist[b, 1] = 0.0
                new_hist[b, 2] = 0.0
    return count


@njit(cache=True, error_model="numpy")
def build_list(pos, radius, skin, grid, periodic, length, cell_start, cell_items, pcell,
               old_start, old_nbr, old_hist, new_start, new_nbr, new_hist):
    """Build the Verlet list into ``new_*`` and carry contact history over from ``old_*``.

    Parameters
    ----------
    pos : (3, N) float64
    radius : (N,) float64
    skin : float
    grid : (7,) float64
        ``x0, 1/csx, 1/csy, 1/csz, ncx, ncy, ncz`` (see :func:`cell_grid`).
    periodic : bool
        Wrap cells and distances along z with period ``length``.
    cell_start : (ncells + 1,) int64, cell_items : (N,) int64, pcell : (N,) int64
        Scratch for the counting sort of particles into cells.
    old_start, old_nbr, old_hist
        The current list (rows sorted by partner) whose history is carried over.
    new_start : (N + 1,) int64, new_nbr : (cap,) uint32, new_hist : (cap, 3) float64
        Output. ``new_nbr.shape[0]`` is the capacity.

    Returns
    -------
    int
        Number of list entries, or -1 if the capacity is too small (outputs then undefined, the
        old list untouched).
    """
    n = pos.shape[1]
    _sort_into_cells(pos, grid, cell_start, cell_items, pcell)
    count = _rows(0, n, 0, new_nbr.shape[0], pos, radius, skin, grid, periodic, length,
                  cell_start, cell_items, pcell, old_start, old_nbr, old_hist, new_start,
                  new_nbr, new_hist)
    new_start[n] = max(count, 0)
    return count


@njit(cache=True, error_model="numpy", parallel=True)
def build_list_parallel(pos, radius, skin, grid, periodic, length, cell_start, cell_items, pcell,
                        start, nbr, hist, tmp_start, tmp_nbr, tmp_hist, ends):
    """:func:`build_list` on ``T = ends.shape[0]`` threads, straight into ``start/nbr/hist``.

    Thread ``c`` builds its share of the rows into slab ``c`` of the scratch ``tmp_*`` (the
    current list is read for the history meanwhile); the slabs are then packed into the list.
    Returns the number of entries, or -1 if a slab is too small (the list is then untouched).
    """
    n = pos.shape[1]
    T = ends.shape[0]
    slab = tmp_nbr.shape[0] // T
    chunk = (n + T - 1) // T
    _sort_into_cells(pos, grid, cell_start, cell_items, pcell)
    for c in prange(T):
        ends[c] = _rows(min(n, c * chunk), min(n, (c + 1) * chunk), c * slab, (c + 1) * slab,
                        pos, radius, skin, grid, periodic, length, cell_start, cell_items,
                        pcell, start, nbr, hist, tmp_start, tmp_nbr, tmp_hist)
    total = 0
    for c in range(T):
        if ends[c] < 0:
            return -1
        total += ends[c] - c * slab
    for c in prange(T):
        # where slab c goes: after the entries of the slabs before it
        off = 0
        for b in range(c):
            off += ends[b] - b * slab
        shift = off - c * slab
        for i in range(min(n, c * chunk), min(n, (c + 1) * chunk)):
            start[i] = tmp_start[i] + shift
        for q in range(c * slab, ends[c]):
            nbr[q + shift] = tmp_nbr[q]
            hist[q + shift, 0] = tmp_hist[q, 0]
            hist[q + shift, 1] = tmp_hist[q, 1]
            hist[q + shift, 2] = tmp_hist[q, 2]
    start[n] = total
    return total


def cell_grid(drum_radius: float, length: float, cutoff: float) -> np.ndarray:
    """Cell grid over the drum's box with cells at least ``cutoff`` wide.

    Returns the ``grid`` vector of :func:`build_list` and the number of cells.
    """
    extent = 2.0 * drum_radius
    ncx = max(1, int(extent // cutoff))
    ncz = max(1, int(length // cutoff))
    grid = np.array([-drum_radius, ncx / extent, ncx / extent, ncz / length, ncx, ncx, ncz],
                    dtype=np.float64)
    return grid, ncx * ncx * ncz


def all_pairs(pos: np.ndarray, radius: np.ndarray, skin: float, periodic: bool,
              length: float) -> set[tuple[int, int]]:
    """Reference: every pair ``i < j`` closer than ``r_i + r_j + skin`` (NumPy, O(N^2))."""
    d = pos[:, None, :] - pos[:, :, None]
    if periodic:
        d[2] -= length * np.round(d[2] / length)
    dist2 = np.einsum("kij,kij->ij", d, d)
    cut = radius[:, None] + radius[None, :] + skin
    i, j = np.nonzero(np.triu(dist2 < cut * cut, k=1))
    return set(zip(i.tolist(), j.tolist()))


def list_pairs(start: np.ndarray, nbr: np.ndarray) -> set[tuple[int, int]]:
    """The pairs held by a CSR list, as a set (for comparison with :func:`all_pairs`)."""
    out = set()
    for i in range(start.shape[0] - 1):
        for k in range(start[i], start[i + 1]):
            out.add((i, int(nbr[k])))
    return out
