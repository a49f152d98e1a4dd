"""Identification across speeds: transitions of scheduled and start-up runs pooled by speed.

A surrogate (:class:`drumctl.surrogate.SpeedScheduledModel`) holds one operator per
identified speed, from steady runs. Two more kinds of data feed it, and both are counted here:

* **transients**: a run whose speed follows a schedule. A transition from start sample ``t`` to
  ``t + lag`` belongs to the identified speed equal to the drum speed in effect at ``t`` (the
  speed of the revolution in which it starts, even when the speed changes before ``t + lag``)
  (:func:`pool_counts_by_speed`); the pooled counts are added to the steady counts
  (:func:`with_transients`).
* **start-up**: the first step of a run that starts from a settled bed at rest, pooled by the
  run's speed (:func:`startup_counts`), which makes the start-up operator
  (:meth:`~drumctl.surrogate.SpeedScheduledModel.with_startup`), and the revolutions after it
  (:func:`startup_revolution_counts`), records of a bed that is still getting under way.
* **step changes**: a run from the steady bed at one identified speed at another one; the
  transitions starting in each of its revolutions (:func:`step_counts`), pooled by the pair of
  speeds (:func:`pool_steps`), make the step responses
  (:meth:`~drumctl.surrogate.SpeedScheduledModel.with_steps`); a *chained step* starts from
  a bed a few revolutions into a step instead (:func:`pool_chained_steps`).

Each comes at two levels: on cell trajectories (arrays, for callers that already assigned the
cells) and on :class:`~drumctl.trajectory.Trajectory` objects with a grid
(:func:`pool_transients`, :func:`pool_startups`, :func:`with_startup_runs`: what the command
line and the studies call).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from drumctl.errors import ValidationError
from drumctl.markov.counting import count_transitions, start_samples
from drumctl.stochastic import counts_to_P
from drumctl.units import check_schedule


def lag_in_samples(lag_revolutions: float, samples_per_revolution: int) -> int:
    """A step of ``lag_revolutions`` revolutions in samples of a trajectory; an error unless it
    is a whole number.

    Parameters
    ----------
    lag_revolutions : float
        The model's step, revolutions.
    samples_per_revolution : int
        Samples per revolution of the trajectory.
    """
    lag = samples_per_revolution * lag_revolutions
    if abs(lag - round(lag)) > 1e-9:
        raise ValidationError(f"a trajectory with {samples_per_revolution} samples per "
                              f"revolution has no whole lag of {lag_revolutions:g} "
                              "revolutions")
    return int(round(lag))


def startup_counts(cell_traj, lag: int, *, n_cells: int | None = None) -> np.ndarray:
    """Transitions of the first step of a run started from a bed at rest: sample 0 to ``lag``.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell of each particle at each sample (-1: none) of a run whose first sample is the
        settled bed (``drumctl.dem.run(..., warmup_revolutions=0)``).
    lag : int
        Samples per step (``samples_per_revolution * model.lag_revolutions``).
    n_cells : int, optional
        Number of cells (default: largest index + 1).

    Returns
    -------
    ndarray, shape (n, n)
        ``C[to, from]``: one transition per particle (those inside the grid at both samples).
    """
    traj = np.asarray(cell_traj)
    if traj.ndim != 2 or traj.shape[0] <= lag:
        raise ValidationError(f"cell_traj has shape {traj.shape}; (n_samples, n_particles) with "
                              f"more than lag = {lag} samples is required")
    first = np.zeros(traj.shape[0], bool)
    first[0] = True
    return count_transitions(traj, lag, start_mask=first, n_cells=n_cells)


def startup_revolution_counts(cell_traj, lag: int, samples_per_revolution: int, *,
                              n_cells: int | None = None) -> np.ndarray:
    """Transitions of each revolution of a run started from a bed at rest, one start per
    particle at the beginning of the revolution.

    Row 0 is :func:`startup_counts`. Row ``j`` holds the transitions from sample
    ``j * samples_per_revolution``, ``lag`` samples long: the bed is still getting under way and
    changes within the revolution (a bed lifted into cataracting at 150 rpm is farther from its
    steady bed after two revolutions than after one), so the transitions that start later in
    it are not those of the bed at its start.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell of each particle at each sample (-1: none); the first sample is the bed at rest.
    lag : int
        Samples per step of the model.
    samples_per_revolution : int
        Samples per revolution of the run.
    n_cells : int, optional
        Number of cells (default: largest index + 1).

    Returns
    -------
    ndarray, shape (J, n, n)
        ``C[j, to, from]`` for the revolutions whose transitions end within the run.
    """
    return _per_revolution(cell_traj, lag, samples_per_revolution, n_cells, whole=False)


def step_counts(cell_traj, lag: int, samples_per_revolution: int, *,
                n_cells: int | None = None) -> np.ndarray:
    """Transitions of each revolution of a run that starts with a change of speed.

    Row 0 holds the transitions from the moment of the change (the run's first sample), ``lag``
    samples long: the surrogate applies it to the bed at the moment a schedule changes speed,
    and a bed that changes within that revolution (a ring collapsing into a slow speed falls in
    a fraction of it) is not the bed at its later samples. Row ``j`` >= 1 holds the transitions
    that start in revolution ``j + 1`` of the run (every sample of that revolution, as in
    sliding identification); the run's last revolutions whose transitions would end after its
    last sample get fewer or none.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell of each particle at each sample (-1: none); the first sample is the bed at the
        moment of the step.
    lag : int
        Samples per step of the model.
    samples_per_revolution : int
        Samples per revolution of the run.
    n_cells : int, optional
        Number of cells (default: largest index + 1).

    Returns
    -------
    ndarray, shape (J, n, n)
        ``C[j, to, from]`` for the revolutions that have at least one whole transition.
    """
    return _per_revolution(cell_traj, lag, samples_per_revolution, n_cells, whole=True)


def _per_revolution(cell_traj, lag: int, samples_per_revolution: int, n_cells, *,
                    whole: bool) -> np.ndarray:
    # transitions per revolution of a run: from its first sample only in revolution 1, and in
    # the later ones from their first sample (whole=False) or from every sample (whole=True)
    traj = np.asarray(cell_traj)
    if traj.ndim != 2 or traj.shape[0] <= lag:
        raise ValidationError(f"cell_traj has shape {traj.shape}; (n_samples, n_particles) with "
                              f"more than lag = {lag} samples is required")
    spr = int(samples_per_revolution)
    out = []
    for j in range((traj.shape[0] - 1 - lag) // spr + 1):
        mask = np.zeros(traj.shape[0], bool)
        mask[j * spr:(j + 1) * spr if whole and j else j * spr + 1] = True
        out.append(count_transitions(traj, lag, start_mask=mask, n_cells=n_cells))
    return np.stack(out)


def pool_counts_by_speed(cell_traj, rpm_per_sample, rpms, lag: int, *, mode: str = "sliding",
                         n_cells: int | None = None, atol: float = 1e-6):
    """Count the transitions of a scheduled run, pooled by the speed in which they start.

    The rule: a transition from start sample ``t`` to ``t + lag`` belongs to the identified
    speed equal (within ``atol`` rpm) to the drum speed in effect at sample ``t``, i.e. the speed
    of the revolution in which it starts, even when the speed changes before ``t + lag``.
    Transitions starting at a speed that is not an identified one (ramps, other speeds) are not
    counted; their number is returned so the caller sees what was left out.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell of each particle at each sample (-1: none), e.g. ``grid.assign(traj.cross_section)``.
    rpm_per_sample : array_like, shape (n_samples,)
        Speed in effect at each sample (``Trajectory.rpm``).
    rpms : array_like, shape (K,)
        Identified speeds (``model.rpms``).
    lag : int
        Lag in samples (``samples_per_revolution * model.lag_revolutions``).
    mode : {"sliding", "strided"}
        See :func:`drumctl.markov.count_transitions`.
    n_cells : int, optional
        Number of cells (default: largest index + 1).
    atol : float
        Tolerance in rpm for matching a sample's speed to an identified speed.

    Returns
    -------
    counts : ndarray, shape (K, n, n)
        ``C[k, to, from]`` for each identified speed.
    n_unmatched : int
        Start samples (times particles) whose speed matched no identified speed.
    """
    speed = np.asarray(rpm_per_sample, dtype=float)
    traj = np.asarray(cell_traj)
    if traj.ndim != 2 or speed.shape != (traj.shape[0],):
        raise ValidationError(f"cell_traj has shape {traj.shape} and rpm_per_sample "
                              f"{speed.shape}; (n_samples, n_particles) and (n_samples,) are "
                              "required")
    r = check_schedule(rpms, "rpms")
    if n_cells is None:
        n_cells = int(traj.max()) + 1
    out = np.zeros((r.size, n_cells, n_cells))
    matched = np.zeros(traj.shape[0], bool)
    for k, w in enumerate(r):
        mask = np.abs(speed - w) <= atol
        matched |= mask
        out[k] = count_transitions(traj, lag, mode, start_mask=mask, n_cells=n_cells)
    starts = start_samples(traj.shape[0], lag, mode)
    n_unmatched = int((~matched[starts]).sum()) * traj.shape[1]
    return out, n_unmatched


def fill_trap_columns(P, C, rpms) -> np.ndarray:
    """Replace self-loop columns of reachable but never-left cells by a neighbour speed's column.

    For each speed k and cell j with no counted exit (``C[k, :, j] = 0``) but counted entries
    from other cells (``C[k, j, i] > 0`` for some ``i != j``), column j of ``P[k]`` becomes
    column j of ``P[q]`` for the identified speed q nearest to speed k (ties: the lower) that
    has counted exits from j. Cells without such a speed keep the self-loop.

    Parameters
    ----------
    P, C : ndarray, shape (K, n, n)
        Transition matrices and the counts behind them, per speed.
    rpms : ndarray, shape (K,)
        The speeds.

    Returns
    -------
    ndarray, shape (K, n, n)
        A copy of P with the trap columns replaced.
    """
    P = np.array(P, dtype=float)
    C = np.asarray(C, dtype=float)
    r = np.asarray(rpms, dtype=float)
    exits = C.sum(axis=1)                                   # (K, n)
    inflow = C.sum(axis=2) - np.diagonal(C, axis1=1, axis2=2)  # (K, n) from other cells
    for k in range(r.size):
        for j in np.flatnonzero((exits[k] == 0) & (inflow[k] > 0)):
            donors = np.flatnonzero(exits[:, j] > 0)
            if donors.size:
                q = donors[np.lexsort((r[donors], np.abs(r[donors] - r[k])))[0]]
                P[k, :, j] = P[q, :, j]
    return P


def with_transients(model, counts, *, fill_traps: bool = True):
    """A new surrogate with ``counts`` (K, n, n) added to the counts of each identified speed.

    P is re-estimated column by column from the summed counts (the maximum-likelihood
    estimate of the pooled data). Used to combine steady-state counts with the transitions of
    scheduled runs pooled by :func:`pool_counts_by_speed` or :func:`pool_transients`.

    Parameters
    ----------
    model : SpeedScheduledModel
        With counts (built from counts or TransitionModels).
    counts : array_like, shape (K, n, n)
        One count matrix per identified speed.
    fill_traps : bool
        Pooling by start speed makes traps: a particle enters cell j in a revolution at
        speed w, the speed then changes, so its way out of j is counted at the next speed.
        Cell j then has inflow at w but no observed exit, and the self-loop that
        identification gives unobserved cells would hold every particle that enters it.
        With ``fill_traps`` (default) such columns borrow the observed column of the
        nearest identified speed (see :func:`fill_trap_columns`).

    Returns
    -------
    SpeedScheduledModel
        The start-up operator, grid, scene and regimes are those of ``model``.
    """
    if model.counts is None:
        raise ValidationError("this model has no counts to combine with; build it with "
                              "counts=... (or from TransitionModels)")
    E = np.asarray(counts, dtype=float)
    if E.shape != model.counts.shape:
        raise ValidationError(f"extra_counts has shape {E.shape}; {model.counts.shape} is "
                              "required (one count matrix per identified speed)")
    if not np.all(np.isfinite(E)) or E.min(initial=0.0) < 0:
        raise ValidationError("extra_counts has negative or non-finite entries")
    C = model.counts + E
    P = counts_to_P(C)
    if fill_traps:
        P = fill_trap_columns(P, C, model.rpms)
    return dataclasses.replace(model, P_stack=P, counts=C,
                               visited=model.visited | (E.sum(axis=1) > 0))


def _cells(traj, grid):
    return grid.assign(traj.cross_section, drop_outside=True)


def pool_transients(trajectories, grid, rpms, lag_revolutions: float = 1.0, *,
                    mode: str = "sliding"):
    """:func:`pool_counts_by_speed` over DEM runs, summed.

    Parameters
    ----------
    trajectories : sequence of Trajectory
        Scheduled runs (their ``rpm`` per sample says which speed each transition starts at).
    grid : CellGrid
        The surrogate's cell grid.
    rpms : array_like, shape (K,)
        Identified speeds (``model.rpms``).
    lag_revolutions : float
        The surrogate's step, revolutions (:func:`lag_in_samples` turns it into samples).
    mode : {"sliding", "strided"}
        See :func:`drumctl.markov.count_transitions`.

    Returns
    -------
    counts : ndarray, shape (K, n, n)
    n_unmatched : int
        Transitions left out (they started at a speed that is not identified).
    """
    r = check_schedule(rpms, "rpms")
    total = np.zeros((r.size, grid.n_cells, grid.n_cells))
    unmatched = 0
    for traj in trajectories:
        lag = lag_in_samples(lag_revolutions, traj.samples_per_revolution)
        counts, n = pool_counts_by_speed(_cells(traj, grid), traj.rpm, r, lag, mode=mode,
                                         n_cells=grid.n_cells)
        total += counts
        unmatched += n
    return total, unmatched


def pool_startups(trajectories, grid, lag_revolutions: float = 1.0):
    """Start-up counts of DEM runs from a settled bed, pooled by the speed of each run.

    Parameters
    ----------
    trajectories : sequence of Trajectory
        Runs whose first sample is the bed at rest (``drumctl.dem.run(...,
        warmup_revolutions=0)``, or the ``startup_<rpm>rpm.h5`` files of a sweep).
    grid : CellGrid
        The surrogate's cell grid.
    lag_revolutions : float
        The surrogate's step, revolutions.

    Returns
    -------
    rpms : list of float
        The speeds of the runs, sorted (runs at one speed are summed).
    counts : ndarray, shape (K', J, n, n)
        :func:`startup_revolution_counts` per speed (``J``: the longest run; shorter runs add
        nothing to the revolutions they lack). ``counts[:, 0]`` is :func:`startup_counts`.
    """
    by_speed: dict[float, list] = {}
    for traj in trajectories:
        w = round(float(traj.rpm[0]), 6)
        lag = lag_in_samples(lag_revolutions, traj.samples_per_revolution)
        by_speed.setdefault(w, []).append(startup_revolution_counts(
            _cells(traj, grid), lag, traj.samples_per_revolution, n_cells=grid.n_cells))
    if not by_speed:
        raise ValidationError("trajectories is empty; at least one start-up run is required")
    speeds = sorted(by_speed)
    J = max(C.shape[0] for runs in by_speed.values() for C in runs)
    out = np.zeros((len(speeds), J, grid.n_cells, grid.n_cells))
    for q, w in enumerate(speeds):
        for C in by_speed[w]:
            out[q, :C.shape[0]] += C
    return speeds, out


def pool_steps(trajectories, grid, rpms, lag_revolutions: float = 1.0, *, from_rpms=None,
               atol: float = 1e-6):
    """Step counts of DEM runs that start from a steady bed, pooled by the pair of speeds.

    Parameters
    ----------
    trajectories : sequence of Trajectory
        Runs at one speed that start from the steady bed of another identified speed (a
        sweep's ``step_<a>to<b>rpm.h5``). The speed stepped from is ``meta["start_rpm"]``, the
        speed the starting bed was turning at (``drumctl.dem.run`` records it).
    grid : CellGrid
        The surrogate's cell grid.
    rpms : array_like, shape (K,)
        Identified speeds: both speeds of every step must be among them.
    lag_revolutions : float
        The surrogate's step, revolutions.
    from_rpms : sequence of float, optional
        The speed each run stepped from, for runs that do not record it.
    atol : float
        Tolerance in rpm for matching the speeds to identified ones.

    Returns
    -------
    pairs : ndarray, shape (M, 2)
        ``(from_rpm, to_rpm)``, sorted; runs of one step are summed.
    counts : ndarray, shape (M, J, n, n)
        :func:`step_counts` per step (``J``: the longest run; shorter runs add nothing to the
        revolutions they lack).
    """
    keys = []
    for i, traj in enumerate(trajectories):
        a = traj.meta.get("start_rpm") if from_rpms is None else from_rpms[i]
        if a is None:
            raise ValidationError(f"step run {i} does not record the speed it stepped from "
                                  "(meta start_rpm); pass from_rpms")
        keys.append((float(a),))
    pairs, _, counts = _pool_by_step(trajectories, keys, grid, rpms, lag_revolutions, atol)
    return pairs, counts


def pool_chained_steps(trajectories, chains, grid, rpms, lag_revolutions: float = 1.0, *,
                       atol: float = 1e-6):
    """Step counts of DEM runs that start a few revolutions into a step, pooled by their path.

    Parameters
    ----------
    trajectories : sequence of Trajectory
        Runs at one speed that start from the bed of a step ``from_rpm -> via_rpm`` after
        ``revolutions`` at ``via_rpm`` (a sweep's ``chain_<a>to<b>x<m>to<c>rpm.h5``).
    chains : sequence of (float, float, int)
        ``(from_rpm, via_rpm, revolutions)`` of each run.
    grid, rpms, lag_revolutions, atol
        As in :func:`pool_steps`.

    Returns
    -------
    pairs : ndarray, shape (M, 2)
        ``(from_rpm, to_rpm)``, sorted by path; runs of one path are summed.
    via : ndarray, shape (M, 2)
        ``(via_rpm, revolutions)`` of each row.
    counts : ndarray, shape (M, J, n, n)
        :func:`step_counts` per path.
    """
    if len(chains) != len(trajectories):
        raise ValidationError(f"chains has {len(chains)} entries for {len(trajectories)} "
                              "runs; one (from_rpm, via_rpm, revolutions) per run is required")
    keys = []
    for i, (a, v, m) in enumerate(chains):
        if int(m) != m or m < 1:
            raise ValidationError(f"chained run {i}: revolutions = {m!r} at the speed between "
                                  "is not allowed: an integer >= 1 is required")
        keys.append((float(a), float(v), int(m)))
    return _pool_by_step(trajectories, keys, grid, rpms, lag_revolutions, atol)


def _pool_by_step(trajectories, keys, grid, rpms, lag_revolutions, atol):
    """``(pairs, via, counts)`` of runs keyed ``(from_rpm,)`` or ``(from_rpm, via_rpm,
    revolutions)``, summed per step."""
    r = check_schedule(rpms, "rpms")

    def identified(w, what, i):
        hit = np.flatnonzero(np.abs(r - w) <= atol)
        if not hit.size:
            raise ValidationError(f"step run {i}: {what} {w:g} rpm is not an identified speed "
                                  f"({', '.join(f'{x:g}' for x in r)} rpm)")
        return float(r[hit[0]])

    by_step: dict[tuple, np.ndarray] = {}
    for i, (traj, key) in enumerate(zip(trajectories, keys)):
        a, b = identified(key[0], "from", i), identified(float(traj.rpm[0]), "to", i)
        if a == b:
            raise ValidationError(f"step run {i} starts and runs at {a:g} rpm: not a step")
        via = (identified(key[1], "via", i), key[2]) if len(key) > 1 else ()
        lag = lag_in_samples(lag_revolutions, traj.samples_per_revolution)
        C = step_counts(_cells(traj, grid), lag, traj.samples_per_revolution,
                        n_cells=grid.n_cells)
        old = by_step.get((a, b) + via)
        if old is not None:
            J = max(old.shape[0], C.shape[0])
            C = _padded(old, J) + _padded(C, J)
        by_step[(a, b) + via] = C
    if not by_step:
        raise ValidationError("trajectories is empty; at least one step run is required")
    steps = sorted(by_step)
    J = max(c.shape[0] for c in by_step.values())
    return (np.array([k[:2] for k in steps], dtype=float),
            np.array([k[2:] if len(k) > 2 else (np.nan, 0) for k in steps], dtype=float),
            np.stack([_padded(by_step[k], J) for k in steps]))


def _padded(C: np.ndarray, J: int) -> np.ndarray:
    return np.concatenate([C, np.zeros((J - C.shape[0],) + C.shape[1:])]) if C.shape[0] < J \
        else C


def with_step_runs(model, trajectories, *, from_rpms=None, chain_runs=(), chains=()):
    """The surrogate with step responses identified from DEM runs of step changes.

    Parameters
    ----------
    model : SpeedScheduledModel
        A model that carries its cell grid.
    trajectories : sequence of Trajectory
        See :func:`pool_steps`.
    from_rpms : sequence of float, optional
        See :func:`pool_steps`.
    chain_runs, chains : sequence, optional
        Runs of chained steps and their ``(from_rpm, via_rpm, revolutions)``: see
        :func:`pool_chained_steps`.
    """
    if model.grid is None:
        raise ValidationError("step runs need a model that carries its cell grid")
    args = (model.grid, model.rpms, model.lag_revolutions)
    pairs, counts = pool_steps(trajectories, *args, from_rpms=from_rpms)
    via = np.tile([np.nan, 0.0], (pairs.shape[0], 1))
    if len(chain_runs) or len(chains):
        cp, cv, cc = pool_chained_steps(chain_runs, chains, *args)
        J = max(counts.shape[1], cc.shape[1])
        pairs, via = np.concatenate([pairs, cp]), np.concatenate([via, cv])
        counts = np.stack([_padded(c, J) for c in (*counts, *cc)])
    return model.with_steps(pairs, counts, via)


def with_startup_runs(model, trajectories):
    """The surrogate with the start-up operator identified from DEM runs out of a bed at rest.

    Parameters
    ----------
    model : SpeedScheduledModel
        A model that carries its cell grid.
    trajectories : sequence of Trajectory
        See :func:`pool_startups`; their first step, pooled by the speed of the run, makes the
        start-up operator, and their later revolutions its records of a bed getting under way
        (:meth:`~drumctl.surrogate.SpeedScheduledModel.with_startup`).
    """
    if model.grid is None:
        raise ValidationError("start-up runs need a model that carries its cell grid")
    return model.with_startup(*pool_startups(trajectories, model.grid, model.lag_revolutions))
