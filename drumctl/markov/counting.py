"""Counting cell transitions: from cell trajectories to counts ``C[to, from]`` over one lag.

A cell trajectory is an integer array ``(n_samples, n_particles)`` of cell indices, -1 where a
particle is in no cell (:meth:`drumctl.cells.CellGrid.assign`). A transition goes from the
cell at a start sample ``t`` to the cell at ``t + lag``.
"""

from __future__ import annotations

import re

import numpy as np
from numba import njit

from drumctl.errors import ValidationError, check_integer, is_integer

MODES = ("sliding", "strided")
"""How start samples are taken: every sample, or non-overlapping windows of one lag."""


def check_lag(lag) -> int:
    """``lag`` as an int, or a :class:`ValidationError` unless it is a whole number >= 1.

    Parameters
    ----------
    lag : int
        Step of the chain in samples.
    """
    return check_integer("lag", lag, 1, what="an integer number of samples")


def check_cell_traj(cell_traj, n_cells=None) -> tuple[np.ndarray, int]:
    """A validated cell trajectory as int64 ``(n_samples, n_particles)`` and the cell count.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles) or (n_samples,)
        Cell indices, -1 for "in no cell".
    n_cells : int, optional
        Number of cells (default: the largest index + 1).
    """
    traj = np.asarray(cell_traj)
    if traj.ndim == 1:
        traj = traj[:, None]
    if traj.ndim != 2:
        raise ValidationError(f"cell_traj has shape {traj.shape}; (n_samples, n_particles) is "
                              "required")
    if traj.dtype.kind not in "iu":
        if traj.dtype.kind == "f" and traj.size and np.all(np.isfinite(traj)) and np.all(
                traj == np.round(traj)):
            traj = traj.astype(np.int64)
        elif traj.size:
            raise ValidationError(f"cell_traj has dtype {traj.dtype}; integer cell indices "
                                  "(-1 for 'no cell') are required")
    traj = np.ascontiguousarray(traj, dtype=np.int64)
    lo = int(traj.min()) if traj.size else -1
    hi = int(traj.max()) if traj.size else -1
    if lo < -1:
        raise ValidationError(f"cell_traj holds {lo}; cell indices must be >= 0 (or -1 for "
                              "'no cell, ignore')")
    if n_cells is None:
        n_cells = hi + 1
        if n_cells < 1:
            raise ValidationError("cell_traj holds no cell index (all -1 or empty); pass "
                                  "n_cells or give data")
    else:
        if not is_integer(n_cells) or n_cells < 1:
            raise ValidationError(f"n_cells = {n_cells!r}; a positive integer is required")
        n_cells = int(n_cells)
        if hi >= n_cells:
            raise ValidationError(f"cell_traj holds cell {hi}, but n_cells = {n_cells} allows "
                                  f"0..{n_cells - 1}")
    return traj, n_cells


def start_samples(n_samples: int, lag: int, mode: str = "sliding", start_mask=None) -> np.ndarray:
    """Indices of the samples at which counted transitions start.

    Parameters
    ----------
    n_samples : int
        Samples of the trajectory.
    lag : int
        Step in samples.
    mode : {"sliding", "strided"}
        ``"sliding"``: every sample ``t`` with ``t + lag < n_samples``; ``"strided"``: ``0, lag,
        2 lag, ...`` (non-overlapping windows, the paper's eq. 8).
    start_mask : array_like of bool, shape (n_samples,), optional
        Then keep only the starts where it is True.
    """
    lag = check_lag(lag)
    if mode not in MODES:
        raise ValidationError(f"mode = {mode!r} is not allowed: use one of "
                              f"{', '.join(map(repr, MODES))}")
    step = 1 if mode == "sliding" else lag
    starts = np.arange(0, max(n_samples - lag, 0), step, dtype=np.int64)
    if start_mask is not None:
        mask = np.asarray(start_mask)
        if mask.shape != (n_samples,) or mask.dtype != bool:
            raise ValidationError(f"start_mask has shape {mask.shape} and dtype {mask.dtype}; a "
                                  f"bool array of shape ({n_samples},) is required")
        starts = starts[mask[starts]]
    return starts


def count_transitions(cell_traj, lag: int, mode: str = "sliding", start_mask=None,
                      n_cells: int | None = None) -> np.ndarray:
    """Count cell-to-cell transitions of all particles over ``lag`` samples.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell index of each particle at each sample; -1 marks "in no cell": a transition with
        either end -1 is not counted.
    lag : int
        Lag in samples (one revolution = ``samples_per_revolution``).
    mode : {"sliding", "strided"}
        ``"sliding"`` counts a transition from every start sample; ``"strided"`` only from
        samples ``0, lag, 2 lag, ...`` (the paper's eq. 8, non-overlapping revolutions).
    start_mask : array_like of bool, shape (n_samples,), optional
        Only start samples where this is True are counted (e.g. to pool the transitions of a
        scheduled run by the speed in effect at the start).
    n_cells : int, optional
        Number of cells (default: largest index + 1).

    Returns
    -------
    ndarray of int64, shape (n_cells, n_cells)
        ``C[to, from]``.
    """
    lag = check_lag(lag)
    traj, n = check_cell_traj(cell_traj, n_cells)
    starts = start_samples(traj.shape[0], lag, mode, start_mask)
    counts = np.zeros((n, n), dtype=np.int64)
    _count_kernel(traj, starts, lag, counts)
    return counts


@njit(cache=True)
def _count_kernel(traj, starts, lag, counts):
    n_p = traj.shape[1]
    for s in range(starts.shape[0]):
        t = starts[s]
        for p in range(n_p):
            a = traj[t, p]
            b = traj[t + lag, p]
            if a >= 0 and b >= 0:
                counts[b, a] += 1


def visited_cells(cell_traj, n_cells: int) -> np.ndarray:
    """Bool (n_cells,): cells that any particle occupies at any sample.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell indices (-1: in no cell).
    n_cells : int
        Number of cells.
    """
    return occupancy(cell_traj, n_cells) > 0


def occupancy(cell_traj, n_cells: int) -> np.ndarray:
    """Share of all (particle, sample) pairs found in each cell (pairs in no cell left out).

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell indices (-1: in no cell).
    n_cells : int
        Number of cells.

    Returns
    -------
    ndarray, shape (n_cells,)
        Sums to 1 (all zeros when no particle is in any cell).
    """
    traj, n = check_cell_traj(cell_traj, n_cells)
    flat = traj.ravel()
    h = np.bincount(flat[flat >= 0], minlength=n).astype(float)
    return h / h.sum() if h.sum() > 0 else h


def cell_distributions(cell_traj, n_cells: int, *, every: int = 1,
                       particles=None) -> np.ndarray:
    """The distribution of the particles over the cells at samples ``0, every, 2 every, ...``.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell indices (-1: in no cell, left out).
    n_cells : int
        Number of cells.
    every : int
        Take every so many samples (``samples_per_revolution``: one per revolution).
    particles : array_like of int, optional
        Follow only these particles (a tagged subset).

    Returns
    -------
    ndarray, shape (n_rows, n_cells)
        One distribution per row (each sums to 1).
    """
    traj, n = check_cell_traj(cell_traj, n_cells)
    rows = traj[::check_integer("every", every, 1)]
    if particles is not None:
        rows = rows[:, particles]
    out = np.stack([np.bincount(r[r >= 0], minlength=n) for r in rows]).astype(float)
    return out / out.sum(axis=1, keepdims=True)


def parse_lag(text, samples_per_revolution: int) -> int:
    """Turn a lag given as ``"1rev"``, ``"0.5rev"`` or ``"20"`` (samples) into samples.

    Parameters
    ----------
    text : str or int
        Revolutions (``"1rev"``) or samples (``"20"``, or an int).
    samples_per_revolution : int
        Samples per drum revolution of the data.
    """
    if is_integer(text):
        return check_lag(text)
    s = str(text).strip().lower()
    m = re.fullmatch(r"([0-9]*\.?[0-9]+)\s*(rev|revs|revolutions?)?", s)
    if not m:
        raise ValidationError(f"lag = {text!r} is not understood: give samples ('10') or "
                              "revolutions ('1rev', '0.5rev')")
    value = float(m.group(1))
    if m.group(2):
        samples = value * samples_per_revolution
        if abs(samples - round(samples)) > 1e-9 or round(samples) < 1:
            raise ValidationError(f"lag = {text!r} is {samples:g} samples at "
                                  f"{samples_per_revolution} samples per revolution; it must be "
                                  "a whole number >= 1")
        return int(round(samples))
    if value != int(value):
        raise ValidationError(f"lag = {text!r}: a lag in samples must be a whole number")
    return check_lag(int(value))


def paper_eq8(cell_traj, lag: int, n_cells: int | None = None) -> np.ndarray:
    """P exactly as the paper's eq. (8) writes it: the per-step fractions averaged over steps.

    ``P[j, i] = mean_k  n_{i->j}(k) / n_i(k - 1)`` over the non-overlapping steps ``k`` of
    ``lag`` samples in which cell ``i`` is occupied at the start (eq. 8 divides by zero
    otherwise). :func:`drumctl.markov.estimate` instead pools the counts, ``sum_k n_{i->j}(k) /
    sum_k n_i(k - 1)``: the maximum-likelihood estimate, which weights steps by how many
    particles they carry. Both agree when the occupancy of every cell is the same at every step;
    cells never occupied get a self-loop here too.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell indices (-1: in no cell).
    lag : int
        Step in samples.
    n_cells : int, optional
        Number of cells (default: largest index + 1).
    """
    lag = check_lag(lag)
    traj, n = check_cell_traj(cell_traj, n_cells)
    starts = start_samples(traj.shape[0], lag, "strided")
    total = np.zeros((n, n))
    steps = np.zeros(n)
    C = np.zeros((n, n), dtype=np.int64)
    for t in starts:
        C[:] = 0
        _count_kernel(traj, np.array([t], dtype=np.int64), lag, C)
        occ = C.sum(axis=0)
        has = occ > 0
        total[:, has] += C[:, has] / occ[has]
        steps += has
    P = np.zeros((n, n))
    seen = steps > 0
    P[:, seen] = total[:, seen] / steps[seen]
    idx = np.flatnonzero(~seen)
    P[idx, idx] = 1.0
    return P
