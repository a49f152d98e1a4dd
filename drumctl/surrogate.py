"""The speed-scheduled surrogate S(k+1) = P(w_k) S(k).

A :class:`SpeedScheduledModel` holds column-stochastic transition matrices ``P[to, from]``
identified at a few drum speeds on one cell grid, and evaluates P at any speed in between by one
of four interpolation rules:

``"linear"``
    Element-wise piecewise-linear in rpm. A convex combination of two column-stochastic
    matrices is column-stochastic, so nothing needs repairing.
``"count-weighted"``
    Column ``j`` is the mixture of the two neighbouring columns weighted by how many transitions
    *out of cell j* were observed at each speed, times the linear weight. A cell the bed never
    visited at one of the two speeds (a self-loop that carries no evidence) then takes the column
    of the speed where it was observed. Needs counts.
``"nearest"``
    The matrix of the nearest identified speed (ties go to the lower speed).
``"pchip"`` / ``"cubic"``
    Smooth element-wise PCHIP or natural cubic spline through all identified speeds, each column
    then projected (Euclidean) onto the probability simplex. Column sums of a spline are not 1,
    and a cubic spline can go negative; the projection is the nearest stochastic column with
    the sparsity of the two neighbouring identified matrices (entries zero at both stay zero;
    see ``_support``), so no transition appears that neither neighbouring speed has.

Speeds outside the identified range raise :class:`~drumctl.errors.ValidationError` unless the
caller passes ``clamp=True`` (then the end matrix is used and the derivative is zero).

One step is one revolution times the identification lag (``lag_revolutions``, 1 by default).

A bed at rest is not a bed in steady motion that happens to occupy the same cells: in its first
revolution it turns as a solid up to the angle of repose before it avalanches, and cells that the
moving bed never visits (a flat settled surface) are empty at steady state, so a steady-state P
freezes the particles there. A model can carry a *start-up operator* (``startup``, a constructor
argument; :meth:`SpeedScheduledModel.with_startup`), P identified from the first revolution of
runs started from a settled bed (:func:`drumctl.markov.startup_counts`), which
``simulate(..., from_rest=True)`` uses for the first step. The revolutions after it
(``startup_later``) are records of a bed still getting under way for the nearest-bed rule of
:mod:`drumctl.step_response`.

The model is frozen: it is built once from identified data. Identification (pooling transients
and start-ups by speed) lives in :mod:`drumctl.markov`; python-control export and reduction in
:mod:`drumctl.linear`; tagged regions of the bed in :mod:`drumctl.regions`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from drumctl.analysis import (
    SpeedAnalysis,
    propagate_schedule,
    speed_analysis,
    stationary_distribution,
    without_dead_ends,
)
from drumctl.cells import CellGrid
from drumctl.errors import StoreError, ValidationError, is_number
from drumctl.regimes import check_labels
from drumctl.regions import check_outputs
from drumctl.scene import read_scene
from drumctl.step_response import SETTLED_TV, StepResponses, filled_operator
from drumctl.stochastic import (
    check_distribution,
    check_stochastic,
    counts_to_P,
    project_columns_to_simplex,
    simplex_projection_tangent,
    tv_distance,
)
from drumctl.store import atomic_h5, attr_text, open_h5
from drumctl.units import check_schedule

KIND = "surrogate"
"""The ``drumctl_kind`` of a surrogate file."""

METHODS = ("linear", "count-weighted", "nearest", "pchip", "cubic")
"""Interpolation rules :meth:`SpeedScheduledModel.P` accepts."""

STEP_RULES = ("path", "nearest-bed")
"""How :meth:`SpeedScheduledModel.schedule_matrices` chooses recorded step operators (the rules
of :mod:`drumctl.step_response`)."""

BED_RECORDS = 2
"""How many recorded revolutions, those whose beds are nearest the predicted bed, the
nearest-bed rule blends by default (``bed_records``)."""


@dataclass(frozen=True, eq=False)
class SpeedScheduledModel:
    """Transition matrices identified at several drum speeds, interpolated in between.

    Build it with :meth:`from_matrices` (plain arrays), :meth:`from_counts` (counts) or
    :meth:`from_models` (``drumctl.markov.TransitionModel`` objects); read it with
    :meth:`read`. The constructor takes the same arguments as :meth:`from_matrices` and
    validates them; the model is immutable (derive changed models with
    :func:`dataclasses.replace`, which validates again).

    Attributes
    ----------
    rpms : ndarray, shape (K,)
        Identified speeds, sorted, distinct.
    P_stack : ndarray, shape (K, n, n)
        Column-stochastic ``P[to, from]`` per identified speed.
    counts : ndarray or None, shape (K, n, n)
        Transition counts ``C[to, from]`` per speed, when known.
    visited : ndarray of bool, shape (K, n)
        Cells with observed outgoing transitions, per speed.
    grid : CellGrid or None
    scene : Scene or None
    lag_revolutions : float
        Drum revolutions per step of P.
    method : str
        Default interpolation rule (one of :data:`METHODS`).
    regimes : tuple of str, shape (K,)
        The flow regime observed in the bed at each identified speed (``"unknown"`` where the
        data had no velocities); :meth:`regime` extends them to any speed.
    startup : SpeedScheduledModel or None
        The start-up operator: the first revolution out of a bed at rest, per speed (see
        :meth:`with_startup`).
    startup_later : ndarray or None, shape (K', J, n, n)
        Transition counts of revolutions 2 ... J + 1 out of a bed at rest, one start per
        particle at the beginning of each, per speed of ``startup`` (see :meth:`with_startup`).
    steps : StepResponses or None
        Operators of the revolutions after recorded step changes between identified speeds
        (see :meth:`with_steps` and :mod:`drumctl.step_response`).
    """

    rpms: np.ndarray
    P_stack: np.ndarray
    counts: np.ndarray | None = None
    visited: np.ndarray | None = None
    grid: object = None
    scene: object = None
    lag_revolutions: float = 1.0
    method: str = "linear"
    regimes: tuple | None = None
    startup: SpeedScheduledModel | None = None
    steps: StepResponses | None = None
    startup_later: np.ndarray | None = None

    def __post_init__(self):
        r = np.asarray(self.rpms, dtype=float)
        if r.ndim != 1 or r.size == 0 or not np.all(np.isfinite(r)):
            raise ValidationError(f"rpms = {self.rpms!r} is not allowed: a non-empty 1-D "
                                  "sequence of finite speeds is required")
        P = check_stochastic(self.P_stack, "P_stack")
        if P.ndim != 3 or P.shape[0] != r.size:
            raise ValidationError(f"P_stack has shape {P.shape}; ({r.size}, n, n) is required "
                                  f"(one matrix per speed in rpms)")
        order = np.argsort(r, kind="stable")
        r = r[order]
        if np.any(np.diff(r) == 0):
            dup = r[np.flatnonzero(np.diff(r) == 0)[0]]
            raise ValidationError(f"rpms = {self.rpms!r}: speed {dup} appears twice; identified "
                                  "speeds must be distinct (pool their counts first)")
        P = np.ascontiguousarray(P[order])
        n = P.shape[1]
        C = None
        if self.counts is not None:
            C = np.asarray(self.counts, dtype=float)
            if C.shape != (r.size, n, n):
                raise ValidationError(f"counts has shape {C.shape}; {(r.size, n, n)} is required "
                                      "(same as P_stack)")
            if not np.all(np.isfinite(C)) or C.min(initial=0.0) < 0:
                raise ValidationError("counts has negative or non-finite entries; counts must be "
                                      ">= 0")
            C = np.ascontiguousarray(C[order])
        if self.visited is not None:
            vis = np.asarray(self.visited, dtype=bool)
            if vis.shape != (r.size, n):
                raise ValidationError(f"visited has shape {vis.shape}; {(r.size, n)} is required")
            vis = vis[order].copy()
        elif C is not None:
            vis = C.sum(axis=1) > 0
        else:
            eye = np.eye(n, dtype=bool)
            vis = ~np.all((P == 1.0) == eye[None], axis=1)
        if self.method not in METHODS:
            raise ValidationError(f"method = {self.method!r} is not allowed: one of {METHODS}")
        if self.method == "count-weighted" and C is None:
            raise ValidationError("method = 'count-weighted' needs counts; pass counts=... or "
                                  "choose 'linear'")
        lag = float(self.lag_revolutions)
        if not np.isfinite(lag) or lag <= 0:
            raise ValidationError(f"lag_revolutions = {self.lag_revolutions!r} is not allowed: it "
                                  "must be a finite number > 0")
        if self.grid is not None and getattr(self.grid, "n_cells", n) != n:
            raise ValidationError(f"grid has {self.grid.n_cells} cells but P_stack is {n} x {n}")
        labels = check_labels(self.regimes, r.size)
        if self.startup is not None and (not isinstance(self.startup, SpeedScheduledModel)
                                         or self.startup.n_cells != n):
            raise ValidationError(f"startup is {self.startup!r}; a SpeedScheduledModel on the "
                                  f"same {n} cells is required")
        later = None
        if self.startup_later is not None:
            later = np.asarray(self.startup_later, dtype=float)
            k = 0 if self.startup is None else self.startup.n_speeds
            if self.startup is None or later.ndim != 4 or later.shape[0] != k \
                    or later.shape[2:] != (n, n):
                raise ValidationError(f"startup_later has shape {later.shape}; (K', J, {n}, {n}) "
                                      "is required, K' the speeds of the start-up operator "
                                      f"({k})")
            if not np.all(np.isfinite(later)) or later.min(initial=0.0) < 0:
                raise ValidationError("startup_later has negative or non-finite entries; counts "
                                      "must be >= 0")
            later.setflags(write=False)
        if self.steps is not None:
            if not isinstance(self.steps, StepResponses) or self.steps.n_cells != n:
                raise ValidationError(f"steps is {self.steps!r}; StepResponses on the same {n} "
                                      "cells are required")
            used = self.steps.pairs.ravel().tolist() + [
                float(v) for v, k in self.steps.via if k]
            strangers = sorted(set(used) - set(r.tolist()))
            if strangers:
                raise ValidationError(f"steps holds speeds {strangers} that are not identified "
                                      f"speeds of the model ({r.tolist()} rpm); record steps "
                                      "between identified speeds")
        for a in (r, P, C, vis):
            if a is not None:
                a.setflags(write=False)
        for name, value in (("rpms", r), ("P_stack", P), ("counts", C), ("visited", vis),
                            ("lag_revolutions", lag), ("startup_later", later),
                            ("regimes", tuple(labels[i] for i in order))):
            object.__setattr__(self, name, value)

    # -- construction -----------------------------------------------------------------------

    @classmethod
    def from_matrices(cls, rpms, P_stack, counts=None, *, grid=None, scene=None, visited=None,
                      lag_revolutions: float = 1.0, method: str = "linear", regimes=None,
                      startup=None) -> SpeedScheduledModel:
        """Build a model from plain arrays.

        Parameters
        ----------
        rpms : array_like, shape (K,)
            Identified drum speeds, rpm; distinct, any order (they are sorted together with P).
        P_stack : array_like, shape (K, n, n)
            Column-stochastic transition matrices ``P[to, from]``, one per speed.
        counts : array_like, shape (K, n, n), optional
            Transition counts ``C[to, from]`` behind each P (needed by ``"count-weighted"``).
        grid : CellGrid, optional
            The cell grid; needed for named tagged regions and stored in files.
        scene : Scene, optional
            The drum the data came from.
        visited : array_like of bool, shape (K, n), optional
            Cells with data per speed. Default: from the counts (column totals > 0), else every
            cell whose column is not a pure self-loop.
        lag_revolutions : float
            Revolutions per step of P (default 1).
        method : str
            Default interpolation rule, one of :data:`METHODS`.
        regimes : sequence of str, shape (K,), optional
            The regime observed in the bed at each speed (one of
            :data:`drumctl.regimes.REGIMES` or ``"unknown"``); default all ``"unknown"``.
        startup : SpeedScheduledModel, optional
            The start-up operator (see :meth:`with_startup`).

        Raises
        ------
        ValidationError
            On shapes, non-stochastic columns, repeated speeds, negative counts, unknown
            regime names.
        """
        return cls(rpms, P_stack, counts, visited, grid, scene, lag_revolutions, method, regimes,
                   startup)

    @classmethod
    def from_counts(cls, rpms, counts, **kwargs) -> SpeedScheduledModel:
        """Build a model from counts ``C[k, to, from]``: P is their column-normalisation.

        Parameters
        ----------
        rpms : array_like, shape (K,)
            Identified drum speeds, rpm.
        counts : array_like, shape (K, n, n)
            Transition counts per speed; a column without counts gets a self-loop
            (:func:`drumctl.stochastic.counts_to_P`).
        **kwargs
            As in :meth:`from_matrices` (grid, scene, visited, lag_revolutions, method,
            regimes, startup).
        """
        C = np.asarray(counts, dtype=float)
        return cls.from_matrices(rpms, counts_to_P(C), C, **kwargs)

    @classmethod
    def from_models(cls, models: Sequence, *, method: str = "linear") -> SpeedScheduledModel:
        """Build a model from ``TransitionModel`` objects identified at distinct speeds.

        The models must share the cell grid (or at least the number of cells when they carry no
        grid) and the lag measured in revolutions; the error says what differs and where.

        Parameters
        ----------
        models : sequence of TransitionModel
            One per speed (each with its ``rpm``).
        method : str
            Default interpolation rule, one of :data:`METHODS`.
        """
        models = list(models)
        if not models:
            raise ValidationError("models is empty; at least one TransitionModel is required")
        ref = models[0]

        def lag_rev(m):
            return float(m.lag) / float(m.samples_per_revolution)

        for i, m in enumerate(models):
            if getattr(m, "rpm", None) is None:
                raise ValidationError(f"models[{i}] has rpm = None; every model needs the drum "
                                      "speed it was identified at")
            if m.P.shape != ref.P.shape:
                raise ValidationError(f"models[{i}] (rpm {m.rpm}) has {m.P.shape[0]} cells, "
                                      f"models[0] (rpm {ref.rpm}) has {ref.P.shape[0]}; all "
                                      "models must use the same cell grid")
            if (ref.grid is None) != (m.grid is None) or (
                    ref.grid is not None and not (m.grid == ref.grid)):
                raise ValidationError(f"models[{i}] (rpm {m.rpm}) uses a different cell grid than "
                                      f"models[0] (rpm {ref.rpm}): {m.grid!r} vs {ref.grid!r}")
            if not np.isclose(lag_rev(m), lag_rev(ref), rtol=1e-9, atol=0):
                raise ValidationError(
                    f"models[{i}] (rpm {m.rpm}) has lag {m.lag} samples at "
                    f"{m.samples_per_revolution} samples/rev = {lag_rev(m):g} revolutions; "
                    f"models[0] (rpm {ref.rpm}) has {lag_rev(ref):g} revolutions; all models "
                    "must step the same number of revolutions")
        counts = None
        if all(getattr(m, "counts", None) is not None for m in models):
            counts = np.stack([np.asarray(m.counts, dtype=float) for m in models])
        visited = None
        if all(getattr(m, "visited", None) is not None for m in models):
            visited = np.stack([np.asarray(m.visited, dtype=bool) for m in models])
        return cls.from_matrices([float(m.rpm) for m in models],
                                 np.stack([np.asarray(m.P, dtype=float) for m in models]),
                                 counts, grid=ref.grid, scene=getattr(ref, "scene", None),
                                 visited=visited, lag_revolutions=lag_rev(ref), method=method,
                                 regimes=[getattr(m, "regime", None) or "unknown"
                                          for m in models])

    def with_startup(self, rpms, counts) -> SpeedScheduledModel:
        """A copy of the model that also knows the revolutions out of a bed at rest.

        Parameters
        ----------
        rpms : array_like, shape (K',)
            Speeds of the start-up runs (need not be the model's identified speeds).
        counts : array_like, shape (K', n, n) or (K', R, n, n)
            Transitions of the first step of each run started from a settled bed, per speed
            (:func:`drumctl.markov.startup_counts`), or of each of its first ``R`` revolutions
            (:func:`drumctl.markov.startup_revolution_counts`); several runs at one speed are
            summed; :func:`drumctl.markov.with_startup_runs` does it all from DEM runs. Cells
            that no particle left keep a self-loop, as in identification.

        Returns
        -------
        SpeedScheduledModel
            ``simulate(..., from_rest=True)`` then takes its first step with the start-up
            operator ``P_rest(w_0)``, interpolated linearly between the start-up speeds, and
            :meth:`rest_occupancy` gives the bed at rest. The later revolutions, if given, are
            ``startup_later``: interpolated between the start-up speeds in the same way while a
            schedule from rest holds its first speed, and records of the nearest-bed rule at the
            start-up speeds that are identified speeds, where the bed at their start had not
            settled (:mod:`drumctl.step_response`).
        """
        C = np.asarray(counts, dtype=float)
        n = self.n_cells
        if C.ndim not in (3, 4) or C.shape[-2:] != (n, n) or (C.ndim == 4 and C.shape[1] < 1):
            raise ValidationError(f"counts has shape {C.shape}; (K, {n}, {n}) or (K, R, {n}, {n})"
                                  " is required (start-up counts per speed, or per speed and "
                                  "revolution, on the model's grid)")
        first = C if C.ndim == 3 else C[:, 0]
        if np.any(first.sum(axis=(1, 2)) <= 0):
            raise ValidationError("counts holds a speed without any transition; every start-up "
                                  "speed needs the first step of at least one run")
        startup = SpeedScheduledModel.from_counts(rpms, first, grid=self.grid, scene=self.scene,
                                                  lag_revolutions=self.lag_revolutions)
        later = None
        if C.ndim == 4 and C.shape[1] > 1:
            later = C[np.argsort(np.asarray(rpms, dtype=float), kind="stable"), 1:]
        return dataclasses.replace(self, startup=startup, startup_later=later)

    def with_steps(self, pairs, counts, via=None) -> SpeedScheduledModel:
        """A copy of the model that also knows the revolutions after recorded speed steps.

        Parameters
        ----------
        pairs : array_like, shape (M, 2)
            ``(from_rpm, to_rpm)`` of each recorded step, both identified speeds.
        counts : array_like, shape (M, J, n, n)
            Transitions starting in each of the first ``J`` revolutions after each step
            (:func:`drumctl.markov.pool_steps` counts them from DEM runs).
        via : array_like, shape (M, 2), optional
            ``(via_rpm, revolutions)`` of the chained steps, ``(nan, 0)`` for the others
            (:class:`~drumctl.step_response.StepResponses`; default: no chained step).

        Returns
        -------
        SpeedScheduledModel
            :meth:`schedule_matrices` (and so :meth:`simulate`) then uses them by the rule of
            :mod:`drumctl.step_response`.
        """
        return dataclasses.replace(self, steps=StepResponses(pairs, counts, via))

    # -- basic properties -------------------------------------------------------------------

    @property
    def n_cells(self) -> int:
        """Number of cells (states)."""
        return self.P_stack.shape[1]

    @property
    def n_speeds(self) -> int:
        """Number of identified speeds."""
        return self.rpms.size

    @property
    def rpm_range(self) -> tuple[float, float]:
        """Lowest and highest identified speed, rpm."""
        return float(self.rpms[0]), float(self.rpms[-1])

    def regime(self, rpm) -> str:
        """The regime observed at the identified speed nearest ``rpm`` (the lower one on a
        tie); ``"unknown"`` outside the identified range or where it was not observed.

        Parameters
        ----------
        rpm : float
            Drum speed, rpm.
        """
        w, _ = self._check_rpm(rpm, clamp=True)
        if not self.rpm_range[0] <= float(rpm) <= self.rpm_range[1]:
            return "unknown"
        return self.regimes[int(np.argmin(np.abs(self.rpms - w)))]

    def __repr__(self) -> str:
        return (f"SpeedScheduledModel({self.n_speeds} speeds {self.rpms.tolist()} rpm, "
                f"{self.n_cells} cells, method={self.method!r}, "
                f"lag={self.lag_revolutions:g} rev)")

    # -- interpolation ----------------------------------------------------------------------

    def resolve_method(self, method: str | None) -> str:
        """The interpolation rule ``method`` names (None: the model's), checked against the
        model (counts for ``"count-weighted"``, two speeds for the splines).

        Parameters
        ----------
        method : str or None
            One of :data:`METHODS`.
        """
        method = self.method if method is None else method
        if method not in METHODS:
            raise ValidationError(f"method = {method!r} is not allowed: one of {METHODS}")
        if method == "count-weighted" and self.counts is None:
            raise ValidationError("method = 'count-weighted' needs counts, and this model has "
                                  "none; use 'linear'")
        if method in ("pchip", "cubic") and self.n_speeds < 2:
            raise ValidationError(f"method = {method!r} needs at least 2 identified speeds; this "
                                  f"model has {self.n_speeds}")
        return method

    def _check_rpm(self, rpm, clamp: bool) -> tuple[float, bool]:
        """Validated rpm; returns (rpm to evaluate at, whether it was clamped)."""
        if not is_number(rpm):
            raise ValidationError(f"rpm = {rpm!r} is not allowed: a number is required")
        w = float(rpm)
        if not np.isfinite(w):
            raise ValidationError(f"rpm = {rpm!r} is not allowed: a finite speed is required")
        lo, hi = self.rpm_range
        slack = 1e-9 * max(1.0, abs(lo), abs(hi))
        if lo - slack <= w <= hi + slack:
            return min(max(w, lo), hi), False
        if not clamp:
            raise ValidationError(f"rpm = {rpm!r} lies outside the identified range [{lo:g}, "
                                  f"{hi:g}] rpm; identify that speed or pass clamp=True to use "
                                  "the nearest end")
        return min(max(w, lo), hi), True

    def _locate(self, w: float) -> tuple[int, float]:
        """Interval index i (rpms[i] <= w <= rpms[i+1]) and fraction t in [0, 1]."""
        r = self.rpms
        i = int(np.clip(np.searchsorted(r, w, side="right") - 1, 0, r.size - 2))
        t = (w - r[i]) / (r[i + 1] - r[i])
        return i, min(max(t, 0.0), 1.0)

    def P(self, rpm, *, method: str | None = None, clamp: bool = False) -> np.ndarray:
        """The transition matrix at drum speed ``rpm``.

        Parameters
        ----------
        rpm : float
            Drum speed, rpm.
        method : str, optional
            Interpolation rule (default: the model's ``method``), one of :data:`METHODS`.
        clamp : bool
            Outside the identified range use the end matrix instead of raising.

        Returns
        -------
        ndarray, shape (n, n)
            Column-stochastic ``P[to, from]`` (a new array).
        """
        method = self.resolve_method(method)
        w, _ = self._check_rpm(rpm, clamp)
        return self._P_at(w, method)

    def _P_at(self, w: float, method: str) -> np.ndarray:
        r, Ps = self.rpms, self.P_stack
        if r.size == 1:
            return Ps[0].copy()
        if method == "nearest":
            i = int(np.argmin(np.abs(r - w)))  # argmin takes the first (lower) on a tie
            return Ps[i].copy()
        knot = np.flatnonzero(np.abs(r - w) <= 1e-12 * max(1.0, abs(w)))
        if knot.size:
            # Exactly the identified matrix: a spline rebuilt there carries rounding (1e-17)
            # that the projection can turn into tiny transitions where P has exact zeros, and
            # one such transition into a trap cell moves the whole stationary distribution.
            return Ps[int(knot[0])].copy()
        if method in ("pchip", "cubic"):
            return project_columns_to_simplex(self._spline(method)(w), self._support(w))
        i, t = self._locate(w)
        if method == "linear":
            return (1.0 - t) * Ps[i] + t * Ps[i + 1]
        # count-weighted
        a = (1.0 - t) * self._col_totals[i]
        b = t * self._col_totals[i + 1]
        tot = a + b
        safe = np.where(tot > 0, tot, 1.0)
        wa = np.where(tot > 0, a / safe, 1.0 - t)
        return Ps[i] * wa[None, :] + Ps[i + 1] * (1.0 - wa)[None, :]

    @cached_property
    def _col_totals(self) -> np.ndarray:
        return self.counts.sum(axis=1)

    def _support(self, w: float) -> np.ndarray:
        """Entries non-zero at either identified speed around ``w``.

        The smooth rules are projected onto this face of the simplex. Projecting onto the whole
        simplex would, for a column whose spline sums to less than one, raise every entry by the
        same amount: particles would jump to cells they never reach at either neighbouring
        speed, and cells the bed never visits (self-loops) would become traps.
        """
        i, _ = self._locate(w)
        return (self.P_stack[i] > 0) | (self.P_stack[i + 1] > 0)

    @cached_property
    def _splines(self) -> dict:
        return {}

    def _spline(self, method: str):
        # Built once per method: the model is immutable.
        if method not in self._splines:
            from scipy.interpolate import CubicSpline, PchipInterpolator

            if method == "pchip":
                spl = PchipInterpolator(self.rpms, self.P_stack, axis=0, extrapolate=False)
            else:
                spl = CubicSpline(self.rpms, self.P_stack, axis=0, bc_type="natural",
                                  extrapolate=False)
            self._splines[method] = spl
        return self._splines[method]

    def dP(self, rpm, *, method: str | None = None, clamp: bool = False) -> np.ndarray:
        """Derivative of :meth:`P` with respect to the speed, per rpm.

        Between identified speeds this is the exact derivative of the interpolation rule. At an
        interior identified speed the piecewise rules (``"linear"``, ``"count-weighted"``) have a
        kink; there the mean of the two one-sided derivatives is returned. ``"nearest"`` is
        piecewise constant: its derivative is zero. For the smooth rules the spline derivative
        is mapped through the simplex projection (zero on entries the projection clips). Clamped
        speeds outside the range give zero. Columns of the result sum to zero.

        Parameters
        ----------
        rpm : float
            Drum speed, rpm.
        method : str, optional
            Interpolation rule (default: the model's).
        clamp : bool
            Outside the identified range return zero instead of raising.

        Returns
        -------
        ndarray, shape (n, n)
        """
        method = self.resolve_method(method)
        w, clamped = self._check_rpm(rpm, clamp)
        n = self.n_cells
        if clamped or method == "nearest":
            return np.zeros((n, n))
        if self.n_speeds < 2:
            raise ValidationError("dP needs at least 2 identified speeds; this model has 1")
        if method in ("pchip", "cubic"):
            spl = self._spline(method)
            Pp = project_columns_to_simplex(spl(w), self._support(w))
            return simplex_projection_tangent(Pp, spl(w, 1))
        r = self.rpms
        k = np.flatnonzero(np.isclose(r, w, rtol=0, atol=1e-9 * max(1.0, abs(w))))
        if k.size and 0 < k[0] < r.size - 1:
            j = int(k[0])
            return 0.5 * (self._slope(j - 1, 1.0, method) + self._slope(j, 0.0, method))
        i, t = self._locate(w)
        return self._slope(i, t, method)

    def _slope(self, i: int, t: float, method: str) -> np.ndarray:
        Ps = self.P_stack
        h = self.rpms[i + 1] - self.rpms[i]
        if method == "linear":
            return (Ps[i + 1] - Ps[i]) / h
        Na, Nb = self._col_totals[i], self._col_totals[i + 1]
        den = (1.0 - t) * Na + t * Nb
        # d/dt [(1-t)Na Pa + t Nb Pb] / den = Na Nb (Pb - Pa) / den^2
        # A column seen at only one of the two speeds takes that speed's column: constant.
        both = (Na > 0) & (Nb > 0)
        g = np.where(both, Na * Nb / np.where(both, den, 1.0) ** 2, 0.0)
        return (Ps[i + 1] - Ps[i]) * g[None, :] / h

    # -- simulation -------------------------------------------------------------------------

    def schedule_matrices(self, rpm_schedule, *, method: str | None = None, clamp: bool = False,
                          from_rest: bool = False, steps: bool = True,
                          previous_rpm: float | None = None, step_memory: bool = True,
                          step_blend: bool = True, step_rule: str = "nearest-bed",
                          bed_records: int = BED_RECORDS,
                          startup_revolutions: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The operator of every step of a schedule: the distinct matrices and which one each
        step uses.

        This is where a step's kind of operator is chosen: the start-up operator for the first
        step out of a bed at rest, a recorded step response for the first revolutions after a
        change of speed (the rule of :mod:`drumctl.step_response`), the steady operator of the
        step's speed otherwise.

        Parameters
        ----------
        rpm_schedule : array_like, shape (K,)
            Drum speed during each step, rpm.
        method, clamp, from_rest, steps, previous_rpm, step_memory, step_blend, step_rule,
        bed_records, startup_revolutions
            As in :meth:`simulate`.

        Returns
        -------
        mats : ndarray, shape (u, n, n)
        index : ndarray of int, shape (K,)
        """
        sched = check_schedule(rpm_schedule)
        method = self.resolve_method(method)
        if step_rule not in STEP_RULES:
            raise ValidationError(f"step_rule = {step_rule!r} is not one of {STEP_RULES}")
        if steps and self.steps is not None and step_rule == "nearest-bed":
            mats, index, _ = self._nearest_bed_walk(sched, method, clamp, from_rest,
                                                    previous_rpm, _check_bed_records(bed_records),
                                                    startup_revolutions)
            return mats, index
        speeds, index = np.unique(sched, return_inverse=True)
        mats = np.empty((speeds.size, self.n_cells, self.n_cells))
        for q, w in enumerate(speeds):
            ww, _ = self._check_rpm(float(w), clamp)
            mats[q] = self._P_at(ww, method)
        index = index.reshape(-1).copy()
        extra = []
        if steps and self.steps is not None:
            for k, m, j in self._step_plan(sched, previous_rpm, step_memory)[0]:
                steady = mats[index[k]]
                op = self.steps.operator(m, j, steady)
                blend = self.steps.blend_partner(m, float(sched[k])) if step_blend else None
                if blend is not None:
                    t, row = blend
                    partner = self._P_at(float(self.steps.pairs[m, 0]), method) \
                        if row is None else self.steps.operator(row, j, steady)
                    op = (1.0 - t) * op + t * partner
                extra.append(op)
                index[k] = speeds.size + len(extra) - 1
        if from_rest and index.size:
            extra.append(self._require_startup().P(float(sched[0]), clamp=True))
            index[0] = speeds.size + len(extra) - 1
        if extra:
            mats = np.concatenate([mats, np.stack(extra)])
        return mats, index

    def _nearest_bed_walk(self, sched, method, clamp, from_rest, previous_rpm, bed_records,
                          startup_revolutions=True):
        # The nearest-bed rule of drumctl.step_response, chosen along the bed the schedule
        # starts from (so still linear in the distribution): the distinct operators, which one
        # each revolution uses, and per revolution the records chosen: [(identified rpm,
        # weight, record, TV of its bed from the predicted one)], None for the start-up one
        bed = (self.rest_occupancy() if from_rest else
               self._settling_bed(float(sched[0]) if previous_rpm is None else previous_rpm))
        records_op, mats, chosen = {}, {}, []  # mats: operator by what it is made of
        slot = {}  # key of mats -> its row in the result
        index = np.empty(sched.size, dtype=np.intp)
        starting = from_rest and startup_revolutions  # at rest, then at the first speed
        for k, w in enumerate(sched):
            ww, _ = self._check_rpm(float(w), clamp)
            here = None
            if starting and k:  # the start-up goes on while the speed holds and it is recorded
                here = self._startup_revolution(ww, k, bed) if w == sched[0] else None
                starting = here is not None
            if k == 0 and from_rest:
                key = ("start-up", ww)
                if key not in mats:
                    mats[key] = self._require_startup().P(ww, clamp=True)
                chosen.append(None)
            elif here is not None:
                key = ("start-up", ww, k)
                if key not in mats:
                    steady = self._P_at(ww, method)
                    mats[key] = sum(weight * self._record_operator(record, steady)
                                    for _, weight, record, _ in here)
                chosen.append(here)
            else:
                here = []
                for b, weight in self._brackets(ww):
                    beds, records = self._bed_library[b]
                    tv = tv_distance(beds, np.broadcast_to(bed, beds.shape), axis=1)
                    for q, share in _nearest(tv, bed_records):
                        if (b, q) not in records_op:
                            records_op[b, q] = self._record_operator(records[q],
                                                                     self._P_at(b, method))
                        here.append((b, weight * share, records[q], float(tv[q]), q))
                key = tuple((b, weight, q) for b, weight, _, _, q in here)
                if key not in mats:
                    mats[key] = sum(weight * records_op[b, q] for b, weight, q in key)
                chosen.append([entry[:4] for entry in here])
            index[k] = slot.setdefault(key, len(slot))
            bed = mats[key] @ bed
        return np.stack(list(mats.values())), index, chosen

    def nearest_bed_records(self, rpm_schedule, *, clamp: bool = False,
                            from_rest: bool = False, previous_rpm: float | None = None,
                            bed_records: int = BED_RECORDS) -> list[tuple]:
        """The recorded revolutions the nearest-bed rule uses for a schedule, and how far each
        one's bed was from the bed the surrogate predicts (its stated fallback: a revolution
        whose nearest record is far has no record of a bed like it).

        Parameters
        ----------
        rpm_schedule : array_like, shape (K,)
            Drum speed during each step, rpm.
        clamp, from_rest, previous_rpm, bed_records
            As in :meth:`simulate`.

        Returns
        -------
        list of (int, float, list)
            ``(step index, rpm, [(identified rpm, weight, record, TV), ...])`` per step after
            the first out of rest (the start-up operator's): ``record`` is ``"steady"``, the
            recorded step's path and
            revolution (``"210 -> 150 rpm, revolution 2"``) or the start-up's revolution
            (``"start-up at 150 rpm, revolution 2"``; while a schedule from rest holds its
            first speed, the start-ups around it, with the start-up's speed in place of the
            identified one), ``TV`` the distance of its bed at the start of that revolution
            from the predicted bed.
        """
        if self.steps is None:
            raise ValidationError("this surrogate has no step responses: the nearest-bed rule "
                                  "needs a sweep's step runs (`drumctl surrogate build "
                                  "SWEEP_DIR`)")
        sched = check_schedule(rpm_schedule)
        _, _, chosen = self._nearest_bed_walk(sched, self.method, clamp, from_rest,
                                              previous_rpm, _check_bed_records(bed_records))
        return [(k, float(sched[k]),
                 [(b, weight, self._record_label(record), tv) for b, weight, record, tv in here])
                for k, here in enumerate(chosen) if here is not None]

    def _brackets(self, w: float) -> list[tuple[float, float]]:
        # the identified speeds around w with their linear weights
        return [(float(self.rpms[i]), weight) for i, weight in _around(self.rpms, w)]

    @cached_property
    def _bed_library(self) -> dict:
        # per identified speed: the beds at the start of every recorded revolution there (the
        # steady bed first, then each revolution of every recorded step into that speed, then
        # the start-up's later revolutions there whose bed had not settled) and which record
        # each is: None for the steady operator, (step row, revolution) or ("start-up", start-up
        # speed row, revolution - 2)
        out = {}
        for b in self.rpms:
            steady = self._settling_bed(float(b))
            beds, records = [steady], [None]
            for m in np.flatnonzero(self.steps.pairs[:, 1] == b):
                for j in range(self.steps.revolutions):
                    departures = self.steps.counts[m, j].sum(axis=0)
                    if departures.sum() > 0:
                        beds.append(departures / departures.sum())
                        records.append((int(m), j))
            for i, j, bed in self._startup_beds(float(b)):
                # a settled one is the steady bed, whose operator has far more transitions
                if tv_distance(bed, steady) > SETTLED_TV:
                    beds.append(bed)
                    records.append(("start-up", i, j))
            out[float(b)] = (np.array(beds), records)
        return out

    def _startup_revolution(self, w: float, k: int, bed: np.ndarray):
        # revolution k + 1 of a start-up at w rpm, interpolated between the recorded start-ups
        # around w: [(start-up rpm, weight, ("start-up", row, k - 1), TV of its bed from bed)],
        # or None where none was recorded that long or the bed there had settled (the steady
        # bed then holds far more transitions)
        if self.startup_later is None or k > self.startup_later.shape[1]:
            return None
        rp = self.startup.rpms
        rows = _around(rp, w)
        beds = [self.startup_later[i, k - 1].sum(axis=0) for i, _ in rows]
        beds = [b / b.sum() for b in beds]
        start = sum(weight * b for (_, weight), b in zip(rows, beds))
        if tv_distance(start, self._settling_bed(w)) <= SETTLED_TV:
            return None
        return [(float(rp[i]), weight, ("start-up", i, k - 1), float(tv_distance(b, bed)))
                for (i, weight), b in zip(rows, beds)]

    def _startup_beds(self, rpm: float) -> list[tuple[int, int, np.ndarray]]:
        # (start-up speed row, revolution - 2, bed at its start) of the start-up's later
        # revolutions at rpm, where rpm is a start-up speed
        row = [] if self.startup_later is None else \
            np.flatnonzero(np.abs(self.startup.rpms - rpm) <= 1e-9)  # speeds are distinct
        out = []
        for i in row:
            for j, C in enumerate(self.startup_later[i]):
                departures = C.sum(axis=0)
                if departures.sum() > 0:
                    out.append((int(i), j, departures / departures.sum()))
        return out

    def _record_operator(self, record, steady: np.ndarray) -> np.ndarray:
        # the operator of a record of the bed library; columns without counts take steady's
        if record is None:
            return steady
        if record[0] == "start-up":
            return filled_operator(self.startup_later[record[1], record[2]], steady)
        return self.steps.operator(*record, steady)

    def _record_label(self, record) -> str:
        if record is None:
            return "steady"
        if record[0] == "start-up":
            return (f"start-up at {self.startup.rpms[record[1]]:g} rpm, revolution "
                    f"{record[2] + 2}")
        return f"{self.steps.label(record[0])}, revolution {record[1] + 1}"

    def _step_plan(self, sched: np.ndarray, previous_rpm: float | None = None,
                   memory: bool = True):
        """Which revolutions of ``sched`` use a step response, and the changes of speed that
        were not recorded: ``([(k, step row, revolutions since the step - 1)],
        [(k, from, to, stand-in or None)])``."""
        first = 1
        if previous_rpm is not None:
            sched = np.concatenate([[float(self._check_rpm(previous_rpm, clamp=True)[0])],
                                    sched])
            first = 0
        near = self.rpms[np.argmin(np.abs(sched[:, None] - self.rpms[None, :]), axis=1)]
        uses, missing = [], []
        row, since, origin = None, 0, None
        for i in range(1, sched.size):
            k = i - 1 + first
            if near[i] != near[i - 1]:
                a, b = float(near[i - 1]), float(near[i])
                # a bed that has not settled since the last step is not the steady bed at a:
                # it left `origin` (e.g. a ring not yet collapsed), and steps on from there
                chain, start = None, a
                if memory and row is not None and since < self.steps.revolutions \
                        and origin != b \
                        and since < self.steps.settled_after(row, self._settling_bed(a)):
                    chain = self.steps.chained(origin, a, since, b)
                    if self._nearer_origin(row, since, a, origin):
                        start = origin
                row = chain if chain is not None else (
                    None if self.steps is None else self.steps.index(start, b))
                if row is None:
                    row = None if self.steps is None else self.steps.stand_in(start, b)
                    missing.append((k, start, b, None if row is None
                                    else tuple(float(x) for x in self.steps.pairs[row])))
                origin, since = start, 0
            if row is not None and since < self.steps.revolutions:
                uses.append((k, row, since))
            since += 1
        return uses, missing

    def steady_bed(self, rpm: float, *, method: str | None = None,
                   clamp: bool = False) -> np.ndarray:
        """The bed turning steadily at ``rpm``: the share of particles per cell observed in the
        identification runs (:meth:`occupancy`), or the stationary distribution of ``P(rpm)``
        for a model without counts.

        What the bed did, not the long-run limit of the model: at a centrifuging speed P is
        nearly the identity on the ring, and its long-run limit drains the ring through the few
        particles that slip, far from the bed the DEM showed.

        Parameters
        ----------
        rpm : float
            Drum speed, rpm (within the identified range).
        method : str, optional
            Interpolation rule of the stationary distribution (models without counts).
        clamp : bool
            Outside the identified range use the nearest end instead of raising.
        """
        occupancy = self.occupancy(rpm, clamp=clamp)
        if occupancy is not None:
            return occupancy
        return self.stationary(rpm, method=method, clamp=clamp)

    def _nearer_origin(self, row: int, since: int, a: float, origin: float) -> bool:
        # a bed that has not settled at a, with no chained record of its path, steps on as the
        # steady bed it is nearer: the one at the speed it left (ties, rounding included) or
        # the one at a
        bed = self.steps.bed_after(row, since)
        return bool(tv_distance(bed, self._settling_bed(origin))
                    <= tv_distance(bed, self._settling_bed(a)) + 1e-12)

    def _settling_bed(self, rpm: float) -> np.ndarray:
        # the steady bed a recorded step settles into; a uniform bed where a model without
        # counts has no unique one (then no recorded step counts as settled unless it ends
        # uniform)
        try:
            return self.steady_bed(rpm, clamp=True)
        except ValidationError:
            return np.full(self.n_cells, 1.0 / self.n_cells)

    def unrecorded_steps(self, rpm_schedule, *, previous_rpm: float | None = None,
                         step_memory: bool = True) -> list[tuple]:
        """The changes of speed in a schedule that have no recorded step response of their own
        (the stated fallback of :mod:`drumctl.step_response`).

        Parameters
        ----------
        rpm_schedule : array_like, shape (K,)
            Drum speed during each step, rpm.
        previous_rpm, step_memory : optional
            As in :meth:`simulate`.

        Returns
        -------
        list of (int, float, float, tuple or None)
            ``(step index, from, to, stand-in)``: the speeds as the nearest identified ones
            (``from``: the speed the bed left, see ``step_memory``), and the recorded step
            ``(from, to)`` used instead, or None where the steady operator is.
        """
        return self._step_plan(check_schedule(rpm_schedule), previous_rpm, step_memory)[1]

    def simulate(self, S0, rpm_schedule, *, method: str | None = None, clamp: bool = False,
                 outputs=None, from_rest: bool = False, steps: bool = True,
                 previous_rpm: float | None = None, step_memory: bool = True,
                 step_blend: bool = True, step_rule: str = "nearest-bed",
                 bed_records: int = BED_RECORDS,
                 startup_revolutions: bool = True) -> np.ndarray:
        """Propagate distributions through a speed schedule: S(k+1) = P(w_k) S(k).

        Parameters
        ----------
        S0 : array_like, shape (n,) or (n, m)
            Initial distribution(s): fractions of (tagged) particles per cell, each column
            non-negative and summing to 1. ``m`` distributions are propagated at once.
        rpm_schedule : array_like, shape (K,)
            Drum speed during each step (one revolution at lag 1), rpm.
        method, clamp
            As in :meth:`P`.
        outputs : array_like, shape (p, n), optional
            Observe ``Y(k) = outputs @ S(k)`` instead of returning the states (e.g. indicator
            rows of cell groups). With many distributions (m > n + p) the products of the
            schedule's matrices are formed once and applied to all of S0 in one product,
            which is cheaper than propagating every distribution.
        from_rest : bool
            ``S0`` is (part of) a bed at rest: the first step uses the start-up operator at
            the first speed (see :meth:`with_startup`; speeds outside the start-up runs' range
            take the nearest end), the others the steady operators.
        steps : bool
            Use the recorded step responses after changes of speed (:meth:`with_steps`);
            False: steady operators only (the baseline they are compared with).
        previous_rpm : float, optional
            The speed the bed turned at before the schedule (``S0`` its steady bed): a first
            revolution at another speed is then a step change. Default: the first step is
            not a change of speed.
        step_memory : bool
            A change of speed before the bed of the last recorded step had settled counts as a
            step from the speed the bed left before that one (the rule of
            :mod:`drumctl.step_response`); False: every step starts from the steady bed of the
            speed before it.
        step_blend : bool
            A revolution in a recorded step at a speed between identified speeds blends the
            step's operator with the recorded step to the speed on the other side (the rule of
            :mod:`drumctl.step_response`); False: it uses the step to its nearest identified
            speed alone.
        step_rule : {"path", "nearest-bed"}
            ``"path"``: the operators after a change of speed follow the recorded step of the
            schedule's path (the rules of :mod:`drumctl.step_response`, with ``step_memory``
            and ``step_blend``). ``"nearest-bed"`` (default): every revolution uses the recorded
            revolution at its speed, steady or after a recorded step, whose bed at its start
            is nearest (in TV) the bed the surrogate predicts from the schedule's start;
            between identified speeds the two are blended in proportion to the distance
            (``step_memory`` and ``step_blend`` do not apply).
        bed_records : int
            The nearest-bed rule blends this many recorded revolutions whose beds are nearest
            the predicted one, weighted inversely to their distances (a record whose bed is the
            predicted one takes all the weight; default :data:`BED_RECORDS`).
        startup_revolutions : bool
            With ``from_rest`` and the nearest-bed rule: while the schedule holds its first
            speed, each revolution of the recorded start-ups (:meth:`with_startup`) after the
            first is interpolated linearly between the start-up speeds around that speed, as
            the first is, until the bed there has settled (within ``SETTLED_TV`` of the steady
            bed). False: only the first revolution is (the later ones are records of the
            nearest-bed rule at identified speeds).

        Returns
        -------
        ndarray, shape (K+1, n[, m]) or (K+1, p[, m])
            ``S(0) ... S(K)`` (or the outputs), row ``k`` after ``k`` steps.
        """
        n = self.n_cells
        S0 = check_distribution(S0, n, "S0")
        mats, index = self.schedule_matrices(rpm_schedule, method=method, clamp=clamp,
                                             from_rest=from_rest, steps=steps,
                                             previous_rpm=previous_rpm,
                                             step_memory=step_memory, step_blend=step_blend,
                                             step_rule=step_rule, bed_records=bed_records,
                                             startup_revolutions=startup_revolutions)
        C = None if outputs is None else check_outputs(outputs, n)
        return propagate_schedule(mats, index, S0, C)

    def stationary(self, rpm, *, method: str | None = None, clamp: bool = False,
                   S0=None) -> np.ndarray:
        """Stationary distribution S̄ of ``P(rpm)``.

        Unvisited cells (isolated self-loops) get zero weight, and so do cells that particles
        entered but never left in the identification runs (the last sample of a particle):
        their self-loop, kept only so that P stays stochastic, would otherwise be a trap that
        the long-run limit pours the whole bed into. If P has several closed classes (a
        centrifuging bed: particles stay in their cells) the stationary distribution is not
        unique; it is then the long-run limit from ``S0``, by default from the bed observed at
        that speed (:meth:`occupancy`; see :func:`drumctl.analysis.stationary_distribution`).

        Parameters
        ----------
        rpm : float
            Drum speed, rpm.
        method : str, optional
            Interpolation rule (default: the model's).
        clamp : bool
            Outside the identified range use the end matrix instead of raising.
        S0 : array_like, shape (n,), optional
            The start whose long-run limit is wanted, when P has several closed classes.
        """
        occupancy = self.occupancy(rpm, clamp=clamp)
        if S0 is None:
            S0 = occupancy
        P = self.P(rpm, method=method, clamp=clamp)
        if occupancy is not None:
            P = without_dead_ends(P, occupancy > 0)
        return stationary_distribution(P, S0)

    def occupancy(self, rpm, *, clamp: bool = False) -> np.ndarray | None:
        """Observed share of the bed per cell (transitions counted out of each cell).

        Linear in rpm between identified speeds; None when the model has no counts.

        Parameters
        ----------
        rpm : float
            Drum speed, rpm.
        clamp : bool
            Outside the identified range use the end speed instead of raising.
        """
        if self.counts is None:
            return None
        w, _ = self._check_rpm(rpm, clamp)
        totals = self._col_totals / self._col_totals.sum(axis=1, keepdims=True)
        if self.n_speeds == 1:
            return totals[0]
        i, t = self._locate(w)
        return (1.0 - t) * totals[i] + t * totals[i + 1]

    def rest_occupancy(self) -> np.ndarray:
        """The bed at rest: the share of particles per cell at the start of the start-up runs,
        over all of them."""
        tot = self._require_startup()._col_totals.sum(axis=0)
        return tot / tot.sum()

    def _require_startup(self) -> SpeedScheduledModel:
        if self.startup is None:
            raise ValidationError("this model has no start-up operator; add one with "
                                  "model.with_startup(rpms, startup_counts(...)) from DEM runs "
                                  "started from a settled bed (or `drumctl surrogate build "
                                  "--startup RUN.h5 ...`)")
        return self.startup

    # -- files ------------------------------------------------------------------------------

    def write(self, path):
        """Write the model to ``path`` (HDF5, kind ``"surrogate"``), atomically; returns the path.

        Layout: datasets ``rpms`` (K,), ``P`` (K, n, n), ``visited`` (K, n), optional ``counts``
        (K, n, n), ``regimes`` (K,); attributes ``lag_revolutions``, ``method``; group ``grid``
        when the model has one; group ``startup`` (``rpms``, ``counts``, and ``later_counts``
        (K', J, n, n) when it has ``startup_later``) when it has a start-up operator; group
        ``steps`` (``pairs``, ``counts``) when it has step responses; the scene as TOML (root
        attribute, see :mod:`drumctl.store`).

        Parameters
        ----------
        path : path-like
            The file.
        """
        import h5py

        with atomic_h5(path, KIND, scene=self.scene) as fh:
            fh.create_dataset("rpms", data=self.rpms)
            fh.create_dataset("P", data=self.P_stack, compression="gzip")
            fh.create_dataset("visited", data=self.visited)
            if self.counts is not None:
                fh.create_dataset("counts", data=self.counts, compression="gzip")
            fh.attrs["lag_revolutions"] = self.lag_revolutions
            fh.attrs["method"] = self.method
            fh.create_dataset("regimes", data=np.array(self.regimes, dtype=object),
                              dtype=h5py.string_dtype())
            if self.grid is not None:
                self.grid.to_h5(fh.create_group("grid"))
            if self.startup is not None:
                g = fh.create_group("startup")
                g.create_dataset("rpms", data=self.startup.rpms)
                g.create_dataset("counts", data=self.startup.counts, compression="gzip")
                if self.startup_later is not None:
                    g.create_dataset("later_counts", data=self.startup_later,
                                     compression="gzip")
            if self.steps is not None:
                g = fh.create_group("steps")
                g.create_dataset("pairs", data=self.steps.pairs)
                g.create_dataset("counts", data=self.steps.counts, compression="gzip")
                if np.any(self.steps.via[:, 1]):
                    g.create_dataset("via", data=self.steps.via)
        return path

    @classmethod
    def read(cls, path) -> SpeedScheduledModel:
        """Read a model written by :meth:`write`.

        Parameters
        ----------
        path : path-like
            A file of kind ``"surrogate"``.

        Raises
        ------
        StoreError
            If the file is missing, damaged or of another kind.
        """
        with open_h5(path, KIND) as fh:
            try:
                rpms = fh["rpms"][()]
                P = fh["P"][()]
                visited = fh["visited"][()]
                counts = fh["counts"][()] if "counts" in fh else None
                lag = float(fh.attrs["lag_revolutions"])
                method = attr_text(fh.attrs.get("method", "linear"))
                regimes = ([attr_text(v) for v in fh["regimes"][()]] if "regimes" in fh
                           else None)
                grid = CellGrid.from_h5(fh["grid"]) if "grid" in fh else None
                scene = read_scene(fh)
                startup = steps = None
                if "startup" in fh:
                    first = fh["startup/counts"][()]
                    if "startup/later_counts" in fh:
                        first = np.concatenate([first[:, None], fh["startup/later_counts"][()]],
                                               axis=1)
                    startup = (fh["startup/rpms"][()], first)
                if "steps" in fh:
                    steps = (fh["steps/pairs"][()], fh["steps/counts"][()],
                             fh["steps/via"][()] if "steps/via" in fh else None)
            except KeyError as exc:
                raise StoreError(f"{path}: damaged surrogate file: missing {exc}") from None
        try:
            model = cls.from_matrices(rpms, P, counts, grid=grid, scene=scene, visited=visited,
                                      lag_revolutions=lag, method=method, regimes=regimes)
            if startup is not None:
                model = model.with_startup(*startup)
            return model if steps is None else model.with_steps(*steps)
        except ValidationError as exc:
            raise StoreError(f"{path}: damaged surrogate file: {exc}") from None


def _check_bed_records(value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValidationError(f"bed_records = {value!r} is not allowed: an integer >= 1 (how many "
                              "recorded beds nearest the predicted one the rule blends)")
    return int(value)


def _around(speeds: np.ndarray, w: float) -> list[tuple[int, float]]:
    # the rows of the sorted speeds around w with their linear weights: the end beyond them,
    # one row where w is a speed or within rounding of it (a designed 209.99999 rpm is 210)
    if speeds.size == 1 or w <= speeds[0]:
        return [(0, 1.0)]
    if w >= speeds[-1]:
        return [(speeds.size - 1, 1.0)]
    i = int(np.searchsorted(speeds, w, side="right")) - 1
    t = float((w - speeds[i]) / (speeds[i + 1] - speeds[i]))
    if t <= 1e-9 or t >= 1.0 - 1e-9:
        return [(i + round(t), 1.0)]
    return [(i, 1.0 - t), (i + 1, t)]


def _nearest(tv: np.ndarray, k: int) -> list[tuple[int, float]]:
    """The ``k`` entries of ``tv`` nearest zero with weights inverse to their distances; those at
    distance zero share all the weight where there are any (ties go to the earlier entry)."""
    order = np.argsort(tv, kind="stable")[:k]
    d = tv[order]
    exact = d <= 1e-12
    w = exact.astype(float) if exact.any() else 1.0 / d
    return [(int(q), float(x)) for q, x in zip(order, w / w.sum()) if x > 0]


def along_speed(model: SpeedScheduledModel, rpms=None, *,
                method: str | None = None) -> SpeedAnalysis:
    """Eigen and spatial analysis of the interpolated model as functions of the speed.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    rpms : array_like, optional
        Speeds to evaluate at (default: 50 evenly spaced over the identified range).
    method : str, optional
        Interpolation rule.

    Returns
    -------
    SpeedAnalysis
        CDI (paper eq. 19), mode magnitudes and frequencies, the largest singular value of
        ``P - I`` and ``u_1`` (the dominant spatial pattern) at every speed.
    """
    method = model.resolve_method(method)
    if rpms is None:
        lo, hi = model.rpm_range
        rpms = np.linspace(lo, hi, 50) if hi > lo else np.array([lo])
    w = check_schedule(rpms, "rpms")
    return speed_analysis(w, np.stack([model.P(float(x), method=method) for x in w]), method)
