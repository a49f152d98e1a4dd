"""Tagged regions of the bed: cell masks, tagged distributions and output groups.

A region is a named part of the bed (:data:`TAG_REGIONS`: halves about the centre of mass of the
steady bed at a speed), a list of cell indices or a boolean mask over the cells. A *tag* is the
distribution of the particles found in a region; *groups* are output rows ``y = groups @ S``
(the fraction of particles in each region), for :meth:`SpeedScheduledModel.simulate` and
:func:`drumctl.linear.statespace`.

Named regions need the cells' centres (the model's :class:`~drumctl.cells.CellGrid`) and the
bed that is split (the stationary distribution of the surrogate at the speed, unless given).
"""

from __future__ import annotations

import numpy as np

from drumctl.errors import ValidationError

TAG_REGIONS = ("all", "left-half", "right-half", "top", "bottom")
"""Named tagged subsets: halves of the bed about its (stationary) centre of mass."""


def halves(grid, bed) -> dict[str, np.ndarray]:
    """The halves of a bed about its centre of mass, as cell masks.

    Parameters
    ----------
    grid : CellGrid
        The cells (their centres).
    bed : array_like, shape (n,)
        The distribution of the bed over the cells.

    Returns
    -------
    dict of str to ndarray of bool
        ``"left-half"``, ``"right-half"``, ``"top"``, ``"bottom"``.
    """
    xy = np.asarray(grid.centres, dtype=float)[:, :2]
    cx, cy = np.asarray(bed, dtype=float) @ xy
    return {"left-half": xy[:, 0] < cx, "right-half": xy[:, 0] >= cx,
            "top": xy[:, 1] >= cy, "bottom": xy[:, 1] < cy}


def region(model, cells, *, rpm=None, method: str | None = None, S0=None,
           bed=None) -> np.ndarray:
    """Boolean mask (n,) of a named region, a list of cell indices or a mask.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate (its cell count and grid).
    cells : str or sequence of int or array of bool
        A name of :data:`TAG_REGIONS`, cell indices, or a mask of length n.
    rpm : float, optional
        Speed whose steady bed a named half splits.
    method : str, optional
        Interpolation rule for P(rpm).
    S0 : array_like, shape (n,), optional
        Only when P(rpm) has several closed classes: the start whose long-run limit is the
        steady bed (see :meth:`SpeedScheduledModel.stationary`).
    bed : array_like, shape (n,), optional
        The bed to split instead of the steady bed at ``rpm`` (e.g. the bed at rest).
    """
    n = model.n_cells
    if isinstance(cells, str):
        if cells not in TAG_REGIONS:
            raise ValidationError(f"cells = {cells!r} is not allowed: one of {TAG_REGIONS}, "
                                  "a list of cell indices or a boolean mask")
        if cells == "all":
            return np.ones(n, bool)
        if model.grid is None or getattr(model.grid, "centres", None) is None:
            raise ValidationError(f"cells = {cells!r} needs a model with a cell grid (cell "
                                  "centres); pass explicit cell indices instead")
        if rpm is None:
            raise ValidationError(f"cells = {cells!r} needs rpm: regions are halves of the "
                                  "bed at that speed")
        if bed is None:
            bed = model.stationary(rpm, method=method, S0=S0)
        return halves(model.grid, bed)[cells]
    arr = np.asarray(cells)
    if arr.dtype == bool:
        if arr.shape != (n,):
            raise ValidationError(f"cells mask has shape {arr.shape}; ({n},) is required")
        return arr.copy()
    if arr.ndim != 1 or arr.size == 0 or not np.issubdtype(arr.dtype, np.integer):
        raise ValidationError(f"cells = {cells!r} is not allowed: a region name, a non-empty "
                              "list of cell indices or a boolean mask is required")
    if arr.min() < 0 or arr.max() >= n:
        raise ValidationError(f"cells = {cells!r}: indices must lie in [0, {n - 1}]")
    mask = np.zeros(n, bool)
    mask[arr] = True
    return mask


def tag(model, cells, *, rpm=None, weights: str | None = None, method: str | None = None,
        S0=None) -> np.ndarray:
    """Initial distribution of a tagged subset of particles.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    cells : str or sequence of int or array of bool
        A named region of :data:`TAG_REGIONS` (halves of the bed about the centre of mass of
        the stationary distribution at ``rpm``; needs a grid with cell centres and ``rpm``),
        explicit cell indices, or a boolean mask of length n.
    rpm : float, optional
        Speed whose stationary bed is tagged.
    weights : {"stationary", "uniform"}, optional
        ``"stationary"`` (default when rpm is given): the tagged particles are those found in
        the cells at steady state, so each cell is weighted by S̄. ``"uniform"``: equal weight
        in each selected cell.
    method : str, optional
        Interpolation rule for P(rpm).
    S0 : array_like, shape (n,), optional
        Only when P(rpm) has several closed classes: the start whose long-run limit is the
        steady bed (see :meth:`SpeedScheduledModel.stationary`).

    Returns
    -------
    ndarray, shape (n,)
        A probability vector supported on the selected cells.
    """
    if weights is None:
        weights = "uniform" if rpm is None else "stationary"
    if weights not in ("stationary", "uniform"):
        raise ValidationError(f"weights = {weights!r} is not allowed: 'stationary' or "
                              "'uniform'")
    if weights == "stationary" and rpm is None:
        raise ValidationError("weights = 'stationary' needs rpm (the speed whose steady bed "
                              "is tagged)")
    sbar = model.stationary(rpm, method=method, S0=S0) if rpm is not None else None
    mask = region(model, cells, rpm=rpm, method=method, bed=sbar)
    wts = sbar * mask if weights == "stationary" else mask.astype(float)
    total = wts.sum()
    if total <= 0:
        raise ValidationError(f"cells = {cells!r} selects no particles at rpm {rpm}: the "
                              "stationary bed has no weight in those cells")
    return wts / total


def groups(model, regions, *, rpm=None, method: str | None = None) -> np.ndarray:
    """Output matrix (p, n) whose rows are indicators of cell groups.

    Row ``i`` of ``groups(...) @ S`` is the fraction of particles in group i.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    regions : sequence
        Regions as :func:`region` takes them (names, cell index lists, masks); one name alone
        is one group.
    rpm : float, optional
        Speed whose steady bed named halves split.
    method : str, optional
        Interpolation rule for P(rpm).
    """
    if isinstance(regions, str):
        regions = [regions]
    rows = [region(model, g, rpm=rpm, method=method).astype(float) for g in regions]
    if not rows:
        raise ValidationError("regions is empty; give at least one group of cells")
    return np.stack(rows)


def check_outputs(outputs, n: int) -> np.ndarray:
    """An output matrix (p, n) of cell groups; a single row may be given as (n,).

    Parameters
    ----------
    outputs : array_like, shape (p, n) or (n,)
        Rows of weights over the cells (e.g. indicators of cell groups).
    n : int
        Number of cells.
    """
    C = np.asarray(outputs, dtype=float)
    if C.ndim == 1:
        C = C[None, :]
    if C.ndim != 2 or C.shape[1] != n or not np.all(np.isfinite(C)):
        raise ValidationError(f"outputs has shape {C.shape}; a finite (p, {n}) matrix is "
                              "required")
    return C
