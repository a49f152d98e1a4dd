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
freezes the particles there. :meth:`SpeedScheduledModel.with_startup` adds a *start-up operator*,
P identified from the first revolution of runs started from a settled bed
(:func:`startup_counts`), which ``simulate(..., from_rest=True)`` uses for the first step.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drumctl.analysis import check_distribution, stationary_distribution
from drumctl.errors import ValidationError
from drumctl.markov import check_stochastic

KIND = "surrogate"

METHODS = ("linear", "count-weighted", "nearest", "pchip", "cubic")
"""Interpolation rules :meth:`SpeedScheduledModel.P` accepts."""

TAG_REGIONS = ("all", "left-half", "right-half", "top", "bottom")
"""Named tagged subsets: halves of the bed about its (stationary) centre of mass."""



# ----------------------------------------------------------------------------------------------
# the functional layer: bare arrays
# ----------------------------------------------------------------------------------------------

def project_columns_to_simplex(X: np.ndarray, support=None) -> np.ndarray:
    """Euclidean projection of every column of ``X`` onto the probability simplex.

    Parameters
    ----------
    X : ndarray, shape (n, m)
    support : ndarray of bool, shape (n, m), optional
        Entries allowed to be non-zero: each column is projected onto the face of the simplex
        they span (entries outside stay exactly zero). Every column needs one allowed entry.

    Returns
    -------
    ndarray, shape (n, m)
        Non-negative columns summing to one, each the nearest such column to the input.

    Notes
    -----
    The sort-based algorithm (Held, Wolfe & Crowder 1974; Duchi et al. 2008): the projection of
    ``v`` is ``max(v - theta, 0)`` with ``theta`` chosen so the result sums to one. Since
    ``theta >= max(v) - 1``, entries set to ``max(v) - 2`` end at zero without changing theta,
    which is how ``support`` is applied.
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or not np.all(np.isfinite(X)):
        raise ValidationError(f"X has shape {X.shape} or non-finite entries; a finite 2-D array "
                              "is required")
    if support is not None:
        support = np.asarray(support, dtype=bool)
        if support.shape != X.shape or not support.any(axis=0).all():
            raise ValidationError(f"support has shape {support.shape} or an empty column; a "
                                  f"bool array of shape {X.shape} with an allowed entry in "
                                  "every column is required")
        top = np.where(support, X, -np.inf).max(axis=0)
        X = np.where(support, X, top[None, :] - 2.0)
    n = X.shape[0]
    U = -np.sort(-X, axis=0)  # each column in descending order
    css = np.cumsum(U, axis=0) - 1.0
    j = np.arange(1, n + 1, dtype=float)[:, None]
    cond = U - css / j > 0
    # rho = last index where cond holds (cond is true on a prefix)
    rho = n - 1 - np.argmax(cond[::-1], axis=0)
    theta = css[rho, np.arange(X.shape[1])] / (rho + 1.0)
    return np.maximum(X - theta[None, :], 0.0)


def _simplex_projection_tangent(Pproj: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Derivative of the simplex projection applied to a direction ``G``.

    Where the set of positive entries of a projected column is locally constant, the projection
    is affine on it: the derivative keeps ``G`` on the positive entries minus its mean there, and
    is zero elsewhere. Columns keep summing to zero.
    """
    support = Pproj > 0
    k = support.sum(axis=0)
    mean = np.where(support, G, 0.0).sum(axis=0) / np.maximum(k, 1)
    return np.where(support, G - mean[None, :], 0.0)


# ----------------------------------------------------------------------------------------------
# the model
# ----------------------------------------------------------------------------------------------

class SpeedScheduledModel:
    """Transition matrices identified at several drum speeds, interpolated in between.

    Build it with :meth:`from_matrices` (plain arrays) or :meth:`from_models`
    (``drumctl.markov.TransitionModel`` objects); read it with :meth:`read`.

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
    startup : SpeedScheduledModel or None
        The start-up operator: the first revolution out of a bed at rest, per speed (see
        :meth:`with_startup`).
    regimes : tuple of str, shape (K,)
        The flow regime observed in the bed at each identified speed (``"unknown"`` where the
        data had no velocities); :meth:`regime` extends them to any speed.
    """

    def __init__(self, rpms, P_stack, counts, visited, grid, scene, lag_revolutions, method,
                 regimes):
        # Private: use from_matrices(), which validates.
        self.rpms = rpms
        self.P_stack = P_stack
        self.counts = counts
        self.visited = visited
        self.grid = grid
        self.scene = scene
        self.lag_revolutions = lag_revolutions
        self.method = method
        self.regimes = regimes
        self.startup = None  # see with_startup
        for a in (rpms, P_stack, counts, visited):
            if a is not None:
                a.setflags(write=False)

    # -- construction -----------------------------------------------------------------------

    @classmethod
    def from_matrices(cls, rpms, P_stack, counts=None, *, grid=None, scene=None, visited=None,
                      lag_revolutions: float = 1.0, method: str = "linear", regimes=None
                      ) -> SpeedScheduledModel:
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
        visited : array_like of bool, shape (K, n), optional
            Cells with data per speed. Default: from the counts (column totals > 0), else every
            cell whose column is not a pure self-loop.
        lag_revolutions : float
            Revolutions per step of P (default 1).
        method : str
            Default interpolation rule, one of :data:`METHODS`.
        regimes : sequence of str, shape (K,), optional
            The regime observed in the bed at each speed (one of
            :data:`drumctl.analysis.REGIMES` or ``"unknown"``); default all ``"unknown"``.

        Raises
        ------
        ValidationError
            On shapes, non-stochastic columns, repeated speeds, negative counts, unknown
            regime names.
        """
        r = np.asarray(rpms, dtype=float)
        if r.ndim != 1 or r.size == 0 or not np.all(np.isfinite(r)):
            raise ValidationError(f"rpms = {rpms!r} is not allowed: a non-empty 1-D sequence of "
                                  "finite speeds is required")
        P = check_stochastic(P_stack, "P_stack")
        if P.ndim != 3 or P.shape[0] != r.size:
            raise ValidationError(f"P_stack has shape {P.shape}; ({r.size}, n, n) is required "
                                  f"(one matrix per speed in rpms)")
        order = np.argsort(r, kind="stable")
        r = r[order]
        if np.any(np.diff(r) == 0):
            dup = r[np.flatnonzero(np.diff(r) == 0)[0]]
            raise ValidationError(f"rpms = {rpms!r}: speed {dup} appears twice; identified speeds "
                                  "must be distinct (pool their counts first)")
        P = np.ascontiguousarray(P[order])
        n = P.shape[1]
        C = None
        if counts is not None:
            C = np.asarray(counts, dtype=float)
            if C.shape != (r.size, n, n):
                raise ValidationError(f"counts has shape {C.shape}; {(r.size, n, n)} is required "
                                      "(same as P_stack)")
            if not np.all(np.isfinite(C)) or C.min(initial=0.0) < 0:
                raise ValidationError("counts has negative or non-finite entries; counts must be "
                                      ">= 0")
            C = np.ascontiguousarray(C[order])
        if visited is not None:
            vis = np.asarray(visited, dtype=bool)
            if vis.shape != (r.size, n):
                raise ValidationError(f"visited has shape {vis.shape}; {(r.size, n)} is required")
            vis = vis[order].copy()
        elif C is not None:
            vis = C.sum(axis=1) > 0
        else:
            eye = np.eye(n, dtype=bool)
            vis = ~np.all((P == 1.0) == eye[None], axis=1)
        if method not in METHODS:
            raise ValidationError(f"method = {method!r} is not allowed: one of {METHODS}")
        if method == "count-weighted" and C is None:
            raise ValidationError("method = 'count-weighted' needs counts; pass counts=... or "
                                  "choose 'linear'")
        lag = float(lag_revolutions)
        if not np.isfinite(lag) or lag <= 0:
            raise ValidationError(f"lag_revolutions = {lag_revolutions!r} is not allowed: it must "
                                  "be a finite number > 0")
        if grid is not None and getattr(grid, "n_cells", n) != n:
            raise ValidationError(f"grid has {grid.n_cells} cells but P_stack is {n} x {n}")
        labels = _check_regimes(regimes, r.size)
        labels = tuple(labels[i] for i in order)
        return cls(r, P, C, vis, grid, scene, lag, method, labels)

    @classmethod
    def from_models(cls, models: Sequence, *, method: str = "linear") -> SpeedScheduledModel:
        """Build a model from ``TransitionModel`` objects identified at distinct speeds.

        The models must share the cell grid (or at least the number of cells when they carry no
        grid) and the lag measured in revolutions; the error says what differs and where.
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

    # -- basic properties -------------------------------------------------------------------

    @property
    def n_cells(self) -> int:
        return self.P_stack.shape[1]

    @property
    def n_speeds(self) -> int:
        return self.rpms.size

    @property
    def rpm_range(self) -> tuple[float, float]:
        return float(self.rpms[0]), float(self.rpms[-1])

    def regime(self, rpm) -> str:
        """The regime observed at the identified speed nearest ``rpm`` (the lower one on a
        tie); ``"unknown"`` outside the identified range or where it was not observed."""
        w, _ = self._check_rpm(rpm, clamp=True)
        if not self.rpm_range[0] <= float(rpm) <= self.rpm_range[1]:
            return "unknown"
        return self.regimes[int(np.argmin(np.abs(self.rpms - w)))]

    def __repr__(self) -> str:
        return (f"SpeedScheduledModel({self.n_speeds} speeds {self.rpms.tolist()} rpm, "
                f"{self.n_cells} cells, method={self.method!r}, "
                f"lag={self.lag_revolutions:g} rev)")

    # -- interpolation ----------------------------------------------------------------------

    def _method(self, method):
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
        if isinstance(rpm, bool) or not isinstance(rpm, (int, float, np.integer, np.floating)):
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
        method = self._method(method)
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

    @functools.cached_property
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

    @functools.cached_property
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

        Returns
        -------
        ndarray, shape (n, n)
        """
        method = self._method(method)
        w, clamped = self._check_rpm(rpm, clamp)
        n = self.n_cells
        if clamped or method == "nearest":
            return np.zeros((n, n))
        if self.n_speeds < 2:
            raise ValidationError("dP needs at least 2 identified speeds; this model has 1")
        if method in ("pchip", "cubic"):
            spl = self._spline(method)
            Pp = project_columns_to_simplex(spl(w), self._support(w))
            return _simplex_projection_tangent(Pp, spl(w, 1))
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

    def schedule_matrices(self, rpm_schedule, *, method: str | None = None,
                          clamp: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Distinct matrices used by a schedule and, per step, which one.

        Returns
        -------
        mats : ndarray, shape (u, n, n)
        index : ndarray of int, shape (K,)
        """
        sched = _check_schedule(rpm_schedule)
        method = self._method(method)
        speeds, index = np.unique(sched, return_inverse=True)
        mats = np.empty((speeds.size, self.n_cells, self.n_cells))
        for q, w in enumerate(speeds):
            ww, _ = self._check_rpm(float(w), clamp)
            mats[q] = self._P_at(ww, method)
        return mats, index.reshape(-1)

    def simulate(self, S0, rpm_schedule, *, method: str | None = None, clamp: bool = False,
                 outputs=None, from_rest: bool = False) -> np.ndarray:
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

        Returns
        -------
        ndarray, shape (K+1, n[, m]) or (K+1, p[, m])
            ``S(0) ... S(K)`` (or the outputs), row ``k`` after ``k`` steps.
        """
        n = self.n_cells
        S0 = check_distribution(S0, n, "S0")
        mats, index = self.schedule_matrices(rpm_schedule, method=method, clamp=clamp)
        if from_rest:
            startup = self._require_startup()
            if index.size:
                w0 = float(_check_schedule(rpm_schedule)[0])
                mats = np.concatenate([startup.P(w0, clamp=True)[None], mats])
                index = index + 1
                index[0] = 0
        C = None if outputs is None else _check_outputs(outputs, n)
        return _propagate(mats, index, S0, C)

    # -- tagged subsets ---------------------------------------------------------------------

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
        """
        occupancy = self.occupancy(rpm, clamp=clamp)
        if S0 is None:
            S0 = occupancy
        P = self.P(rpm, method=method, clamp=clamp)
        if occupancy is not None:
            P = _without_dead_ends(P, occupancy > 0)
        return stationary_distribution(P, S0)

    def occupancy(self, rpm, *, clamp: bool = False) -> np.ndarray | None:
        """Observed share of the bed per cell (transitions counted out of each cell).

        Linear in rpm between identified speeds; None when the model has no counts.
        """
        if self.counts is None:
            return None
        w, _ = self._check_rpm(rpm, clamp)
        totals = self._col_totals / self._col_totals.sum(axis=1, keepdims=True)
        if self.n_speeds == 1:
            return totals[0]
        i, t = self._locate(w)
        return (1.0 - t) * totals[i] + t * totals[i + 1]

    def tag(self, cells, *, rpm=None, weights: str | None = None,
            method: str | None = None, S0=None) -> np.ndarray:
        """Initial distribution of a tagged subset of particles.

        Parameters
        ----------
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
            steady bed (see :meth:`stationary`).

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
        sbar = self.stationary(rpm, method=method, S0=S0) if rpm is not None else None
        mask = self.region(cells, rpm=rpm, method=method, _sbar=sbar)
        wts = sbar * mask if weights == "stationary" else mask.astype(float)
        total = wts.sum()
        if total <= 0:
            raise ValidationError(f"cells = {cells!r} selects no particles at rpm {rpm}: the "
                                  "stationary bed has no weight in those cells")
        return wts / total

    def region(self, cells, *, rpm=None, method: str | None = None, S0=None,
               _sbar=None) -> np.ndarray:
        """Boolean mask (n,) of a named region, a list of cell indices or a mask."""
        n = self.n_cells
        if isinstance(cells, str):
            if cells not in TAG_REGIONS:
                raise ValidationError(f"cells = {cells!r} is not allowed: one of {TAG_REGIONS}, "
                                      "a list of cell indices or a boolean mask")
            if cells == "all":
                return np.ones(n, bool)
            if self.grid is None or getattr(self.grid, "centres", None) is None:
                raise ValidationError(f"cells = {cells!r} needs a model with a cell grid (cell "
                                      "centres); pass explicit cell indices instead")
            if rpm is None:
                raise ValidationError(f"cells = {cells!r} needs rpm: regions are halves of the "
                                      "bed at that speed")
            xy = np.asarray(self.grid.centres, dtype=float)[:, :2]
            sbar = self.stationary(rpm, method=method, S0=S0) if _sbar is None else _sbar
            cx, cy = sbar @ xy
            return {"left-half": xy[:, 0] < cx, "right-half": xy[:, 0] >= cx,
                    "top": xy[:, 1] >= cy, "bottom": xy[:, 1] < cy}[cells]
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

    # -- python-control ---------------------------------------------------------------------

    def statespace(self, rpm, outputs=None, *, method: str | None = None,
                   deviation: bool = False, S0=None):
        """Linearisation about steady operation at ``rpm`` as a discrete-time ``StateSpace``.

        ``x(k+1) = A x(k) + B u(k)``, ``y = C x``, with ``A = P(rpm)`` and
        ``B = dP/dw(rpm) @ S̄`` (S̄ the stationary distribution at rpm): the input ``u`` is a small
        speed change in rpm about the operating point, the state the deviation of the cell
        fractions from S̄.

        Parameters
        ----------
        rpm : float
        outputs : array_like, shape (p, n), optional
            Output matrix C (e.g. indicator rows of cell groups); default: every cell.
        deviation : bool
            Return the system in deviation coordinates on the sum-zero subspace instead (see
            :func:`drumctl.reduce.deviation_system`): the eigenvalue 1 of P, and the isolated
            self-loops of unvisited cells, are removed, so the system is asymptotically stable
            for an ergodic bed and gramians, ``dlqr`` and balanced truncation apply.
        S0 : array_like, shape (n,), optional
            Only when P(rpm) has several closed classes: the start whose long-run limit is the
            operating point S̄.

        Returns
        -------
        control.StateSpace
            With ``dt=1`` (one step = ``lag_revolutions`` revolutions).
        """
        import control

        method = self._method(method)
        A = self.P(rpm, method=method)
        sbar = self.stationary(rpm, method=method, S0=S0)
        B = (self.dP(rpm, method=method) @ sbar)[:, None]
        n = self.n_cells
        C = np.eye(n) if outputs is None else _check_outputs(outputs, n)
        if deviation:
            from drumctl.reduce import deviation_system

            dev = deviation_system(A, B, C)
            return control.StateSpace(dev.A, dev.B, dev.C, np.zeros((C.shape[0], 1)), dt=1)
        return control.StateSpace(A, B, C, np.zeros((C.shape[0], 1)), dt=1)

    def reduced(self, rpm, r: int, outputs=None, *, method: str | None = None, S0=None):
        """Balanced truncation of the deviation model at ``rpm`` to ``r`` states.

        Returns
        -------
        drumctl.reduce.ReducedSystem
            ``.statespace()`` gives the ``control.StateSpace``; ``.error_bound`` bounds the
            H-infinity error against :meth:`statespace` with ``deviation=True`` (the same transfer
            function as the full model).
        """
        from drumctl.reduce import balanced_truncation

        full = self.statespace(rpm, outputs, method=method, deviation=True, S0=S0)
        return balanced_truncation(full.A, full.B, full.C, full.D, r=r)

    def groups(self, regions, *, rpm=None, method: str | None = None) -> np.ndarray:
        """Output matrix (p, n) whose rows are indicators of cell groups.

        ``regions`` is a sequence of regions as :meth:`region` takes them (names, cell index
        lists, masks); row ``i`` of ``groups(...) @ S`` is the fraction of particles in group i.
        """
        if isinstance(regions, str):
            regions = [regions]
        rows = [self.region(g, rpm=rpm, method=method).astype(float) for g in regions]
        if not rows:
            raise ValidationError("regions is empty; give at least one group of cells")
        return np.stack(rows)

    # -- analysis along the speed -----------------------------------------------------------

    def along_speed(self, rpms=None, *, method: str | None = None) -> SpeedAnalysis:
        """Eigen and spatial analysis of the interpolated model as functions of the speed.

        Parameters
        ----------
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
        from drumctl import analysis

        method = self._method(method)
        if rpms is None:
            lo, hi = self.rpm_range
            rpms = np.linspace(lo, hi, 50) if hi > lo else np.array([lo])
        w = _check_schedule(rpms)
        Ps = np.stack([self.P(float(x), method=method) for x in w])
        r = np.empty((w.size, self.n_cells))
        om = np.empty_like(r)
        u1 = np.empty_like(r)
        sigma1 = np.empty(w.size)
        for q, P in enumerate(Ps):
            r[q], om[q] = analysis.modes(P)
            sig, U = analysis.spatial_modes(P)
            sigma1[q], u1[q] = sig[0], U[:, 0]
        return SpeedAnalysis(rpm=w, cdi=analysis.cdi_many(Ps), r=r, omega=om, sigma1=sigma1,
                             u1=u1, method=method)

    # -- transient identification -----------------------------------------------------------

    def with_counts(self, extra_counts, *, fill_traps: bool = True) -> SpeedScheduledModel:
        """A new model with ``extra_counts`` (K, n, n) added to the counts of each speed.

        P is re-estimated column by column from the summed counts (the paper's eq. 8, the
        maximum-likelihood estimate of the pooled data). Used to combine steady-state counts
        with the transitions of scheduled runs pooled by :func:`pool_counts_by_speed`.

        Parameters
        ----------
        extra_counts : array_like, shape (K, n, n)
        fill_traps : bool
            Pooling by start speed makes traps: a particle enters cell j in a revolution at
            speed w, the speed then changes, so its way out of j is counted at the next speed.
            Cell j then has inflow at w but no observed exit, and the self-loop that
            identification gives unobserved cells would hold every particle that enters it.
            With ``fill_traps`` (default) such columns borrow the observed column of the
            nearest identified speed (see :func:`fill_trap_columns`).
        """
        if self.counts is None:
            raise ValidationError("this model has no counts to combine with; build it with "
                                  "counts=... (or from TransitionModels)")
        E = np.asarray(extra_counts, dtype=float)
        if E.shape != self.counts.shape:
            raise ValidationError(f"extra_counts has shape {E.shape}; {self.counts.shape} is "
                                  "required (one count matrix per identified speed)")
        if not np.all(np.isfinite(E)) or E.min(initial=0.0) < 0:
            raise ValidationError("extra_counts has negative or non-finite entries")
        C = self.counts + E
        P = counts_to_P(C)
        if fill_traps:
            P = fill_trap_columns(P, C, self.rpms)
        out = SpeedScheduledModel.from_matrices(
            self.rpms, P, C, grid=self.grid, scene=self.scene,
            visited=self.visited | (E.sum(axis=1) > 0),
            lag_revolutions=self.lag_revolutions, method=self.method, regimes=self.regimes)
        out.startup = self.startup
        return out

    def with_startup(self, rpms, counts) -> SpeedScheduledModel:
        """A copy of the model that also knows the first revolution out of a bed at rest.

        Parameters
        ----------
        rpms : array_like, shape (K',)
            Speeds of the start-up runs (need not be the model's identified speeds).
        counts : array_like, shape (K', n, n)
            Transitions of the first step of each run started from a settled bed, per speed
            (:func:`startup_counts`; several runs at one speed are summed). Cells that no particle
            left keep a self-loop, as in identification.

        Returns
        -------
        SpeedScheduledModel
            ``simulate(..., from_rest=True)`` then takes its first step with the start-up
            operator ``P_rest(w_0)``, interpolated linearly between the start-up speeds, and
            :meth:`rest_occupancy` gives the bed at rest.
        """
        C = np.asarray(counts, dtype=float)
        n = self.n_cells
        if C.ndim != 3 or C.shape[1:] != (n, n):
            raise ValidationError(f"counts has shape {C.shape}; (K, {n}, {n}) is required (one "
                                  "start-up count matrix per speed on the model's grid)")
        if not np.all(np.isfinite(C)) or C.min(initial=0.0) < 0:
            raise ValidationError("counts has negative or non-finite entries; counts must be "
                                  ">= 0")
        if np.any(C.sum(axis=(1, 2)) <= 0):
            raise ValidationError("counts holds a speed without any transition; every start-up "
                                  "speed needs the first step of at least one run")
        startup = SpeedScheduledModel.from_matrices(
            rpms, counts_to_P(C), C, grid=self.grid, scene=self.scene,
            lag_revolutions=self.lag_revolutions, method="linear")
        out = copy.copy(self)
        out.startup = startup
        return out

    def lag_in_samples(self, samples_per_revolution: int) -> int:
        """The model's step in samples of a trajectory; an error unless it is a whole number."""
        lag = samples_per_revolution * self.lag_revolutions
        if abs(lag - round(lag)) > 1e-9:
            raise ValidationError(f"a trajectory with {samples_per_revolution} samples per "
                                  f"revolution has no whole lag of {self.lag_revolutions:g} "
                                  "revolutions")
        return int(round(lag))

    def with_startup_runs(self, trajectories) -> SpeedScheduledModel:
        """:meth:`with_startup` from DEM runs that start from a settled bed.

        Parameters
        ----------
        trajectories : sequence of Trajectory
            Runs whose first sample is the bed at rest (``drumctl.dem.run(...,
            warmup_revolutions=0)``, or the ``startup_<rpm>rpm.h5`` files of a sweep); their
            first step, pooled by the speed of the run, makes the start-up operator.
        """
        if self.grid is None:
            raise ValidationError("start-up runs need a model that carries its cell grid")
        by_speed: dict[float, np.ndarray] = {}
        for traj in trajectories:
            cells = self.grid.assign(traj.cross_section, drop_outside=True)
            w = round(float(traj.rpm[0]), 6)
            by_speed[w] = by_speed.get(w, 0.0) + startup_counts(
                cells, self.lag_in_samples(traj.samples_per_revolution), n_cells=self.n_cells)
        if not by_speed:
            raise ValidationError("trajectories is empty; at least one start-up run is required")
        speeds = sorted(by_speed)
        return self.with_startup(speeds, np.stack([by_speed[w] for w in speeds]))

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
        """Write the model to an HDF5 file of kind ``"surrogate"`` (atomically)."""
        return write_model(self, path)

    @classmethod
    def read(cls, path) -> SpeedScheduledModel:
        """Read a model written by :meth:`write`."""
        return read_model(path)


@dataclass(frozen=True, eq=False)
class SpeedAnalysis:
    """The result of :meth:`SpeedScheduledModel.along_speed`; arrays indexed by speed first.

    Attributes
    ----------
    rpm : ndarray, shape (q,)
    cdi : ndarray, shape (q,)
        Collective dynamics index ``sum_i r_i |omega_i|``.
    r, omega : ndarray, shape (q, n)
        Mode magnitudes and normalised frequencies, sorted as :func:`drumctl.analysis.modes`.
    sigma1 : ndarray, shape (q,)
        Largest singular value of ``P - I``.
    u1 : ndarray, shape (q, n)
        Its left singular vector (sign: largest entry positive).
    method : str
    """

    rpm: np.ndarray
    cdi: np.ndarray
    r: np.ndarray
    omega: np.ndarray
    sigma1: np.ndarray
    u1: np.ndarray
    method: str


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------

def counts_to_P(C) -> np.ndarray:
    """Column-normalise counts (K, n, n) or (n, n) into P; empty columns get a self-loop."""
    C = np.asarray(C, dtype=float)
    if C.ndim not in (2, 3) or C.shape[-1] != C.shape[-2]:
        raise ValidationError(f"counts has shape {C.shape}; (n, n) or (K, n, n) C[to, from] is "
                              "required")
    if not np.all(np.isfinite(C)) or C.min(initial=0.0) < 0:
        raise ValidationError("counts has negative or non-finite entries; counts must be >= 0")
    tot = C.sum(axis=-2, keepdims=True)
    P = C / np.where(tot > 0, tot, 1.0)
    n = C.shape[-1]
    empty = np.broadcast_to(tot == 0, C.shape) & np.eye(n, dtype=bool)
    P[empty] = 1.0
    return P


def fill_trap_columns(P, C, rpms) -> np.ndarray:
    """Replace self-loop columns of reachable but never-left cells by a neighbour speed's column.

    For each speed k and cell j with no counted exit (``C[k, :, j] = 0``) but counted entries
    from other cells (``C[k, j, i] > 0`` for some ``i != j``), column j of ``P[k]`` becomes
    column j of ``P[q]`` for the identified speed q nearest to speed k (ties: the lower) that
    has counted exits from j. Cells without such a speed keep the self-loop.

    Parameters
    ----------
    P, C : ndarray, shape (K, n, n)
    rpms : ndarray, shape (K,)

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

    Returns
    -------
    ndarray, shape (n, n)
        ``C[to, from]``: one transition per particle (those inside the grid at both samples).
    """
    from drumctl.markov import count_transitions

    traj = np.asarray(cell_traj)
    if traj.ndim != 2 or traj.shape[0] <= lag:
        raise ValidationError(f"cell_traj has shape {traj.shape}; (n_samples, n_particles) with "
                              f"more than lag = {lag} samples is required")
    first = np.zeros(traj.shape[0], bool)
    first[0] = True
    return count_transitions(traj, lag, start_mask=first, n_cells=n_cells)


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
    mode, n_cells
        See :func:`drumctl.markov.count_transitions`.
    atol : float
        Tolerance in rpm for matching a sample's speed to an identified speed.

    Returns
    -------
    counts : ndarray, shape (K, n, n)
        ``C[k, to, from]`` for each identified speed.
    n_unmatched : int
        Start samples (times particles) whose speed matched no identified speed.
    """
    from drumctl.markov import count_transitions, start_samples

    speed = np.asarray(rpm_per_sample, dtype=float)
    traj = np.asarray(cell_traj)
    if traj.ndim != 2 or speed.shape != (traj.shape[0],):
        raise ValidationError(f"cell_traj has shape {traj.shape} and rpm_per_sample "
                              f"{speed.shape}; (n_samples, n_particles) and (n_samples,) are "
                              "required")
    r = _check_schedule(rpms)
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

def _check_regimes(regimes, k: int) -> tuple:
    from drumctl.analysis import REGIMES

    if regimes is None:
        return ("unknown",) * k
    labels = tuple(str(x) for x in regimes)
    if len(labels) != k:
        raise ValidationError(f"regimes has {len(labels)} labels; one per speed ({k}) is "
                              "required")
    bad = [x for x in labels if x not in REGIMES + ("unknown",)]
    if bad:
        raise ValidationError(f"regimes: {bad[0]!r} is not allowed: one of "
                              f"{', '.join(REGIMES)} or 'unknown'")
    return labels


def _check_outputs(outputs, n: int) -> np.ndarray:
    """An output matrix (p, n) of cell groups; a single row may be given as (n,)."""
    C = np.asarray(outputs, dtype=float)
    if C.ndim == 1:
        C = C[None, :]
    if C.ndim != 2 or C.shape[1] != n or not np.all(np.isfinite(C)):
        raise ValidationError(f"outputs has shape {C.shape}; a finite (p, {n}) matrix is "
                              "required")
    return C


def _check_schedule(rpm_schedule) -> np.ndarray:
    try:
        s = np.asarray(rpm_schedule, dtype=float)
    except (TypeError, ValueError):
        raise ValidationError(f"rpm_schedule = {rpm_schedule!r} is not allowed: a 1-D sequence "
                              "of speeds (rpm per revolution) is required") from None
    if s.ndim == 0:
        s = s[None]
    if s.ndim != 1 or not np.all(np.isfinite(s)):
        raise ValidationError(f"rpm_schedule has shape {s.shape} or non-finite entries; a 1-D "
                              "sequence of finite speeds is required")
    return s


def _propagate(mats: np.ndarray, index: np.ndarray, S0: np.ndarray,
              C: np.ndarray | None = None) -> np.ndarray:
    """S(k+1) = mats[index[k]] @ S(k) for k < K; returns S(0..K) or C @ S(0..K).

    Parameters
    ----------
    mats : ndarray, shape (u, n, n)
    index : ndarray of int, shape (K,)
    S0 : ndarray, shape (n,) or (n, m)
    C : ndarray, shape (p, n), optional
    """
    K = index.size
    n = mats.shape[1]
    squeeze = S0.ndim == 1
    X = S0[:, None] if squeeze else S0
    m = X.shape[1]
    if C is not None and m > n + C.shape[0]:
        # Propagator path: G(k) = C P(k-1)...P(0) costs K(n^3 + p n^2) instead of K n^2 m, then
        # one matrix product applies all G(k) to all of S0.
        p = C.shape[0]
        G = np.empty((K + 1, p, n))
        G[0] = C
        Phi = np.eye(n)
        nxt = np.empty((n, n))
        for k in range(K):
            np.matmul(mats[index[k]], Phi, out=nxt)
            Phi, nxt = nxt, Phi
            np.matmul(C, Phi, out=G[k + 1])
        Y = (G.reshape(-1, n) @ X).reshape(K + 1, p, m)
        return Y[:, :, 0] if squeeze else Y
    out = np.empty((K + 1, n, m))
    out[0] = X
    for k in range(K):
        np.matmul(mats[index[k]], out[k], out=out[k + 1])
    if C is not None:
        out = np.matmul(C[None], out)
    return out[:, :, 0] if squeeze else out


def tv_distance(a, b) -> np.ndarray:
    """Total-variation distance ``0.5 * sum |a - b|`` over cells (axis -2 for (…, n, m), else -1).

    For arrays of shape (K, n) the distance per row; for (K, n, m) per row and column.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValidationError(f"a has shape {a.shape} and b {b.shape}; equal shapes are required")
    axis = -2 if a.ndim == 3 else -1
    return 0.5 * np.abs(a - b).sum(axis=axis)


def parse_schedule(text: str) -> np.ndarray:
    """Parse ``"40x5,150x10,210"`` into one rpm per revolution (``RPMxCOUNT``, count 1 if absent).

    Raises
    ------
    ValidationError
        On an empty or malformed item, a non-finite speed or a count < 1.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValidationError(f"schedule = {text!r} is not allowed: e.g. '40x5,150x10,210x5' "
                              "(rpm x revolutions, comma separated)")
    out: list[float] = []
    for item in text.split(","):
        item = item.strip()
        rpm_s, _, count_s = item.partition("x")
        try:
            rpm = float(rpm_s)
            count = int(count_s) if count_s else 1
        except ValueError:
            raise ValidationError(f"schedule item {item!r} is not allowed: 'RPMxREVOLUTIONS' "
                                  "like '150x10' is required") from None
        if not np.isfinite(rpm) or count < 1:
            raise ValidationError(f"schedule item {item!r} is not allowed: a finite rpm and a "
                                  "revolution count >= 1 are required")
        out.extend([rpm] * count)
    return np.asarray(out)


# ----------------------------------------------------------------------------------------------
# files
# ----------------------------------------------------------------------------------------------

def write_model(model: SpeedScheduledModel, path):
    """Write ``model`` to ``path`` (HDF5, kind ``"surrogate"``), atomically; returns the path.

    Layout: datasets ``rpms`` (K,), ``P`` (K, n, n), ``visited`` (K, n), optional ``counts``
    (K, n, n); attributes ``lag_revolutions``, ``method``; group ``grid`` when the model has one;
    group ``startup`` (``rpms``, ``counts``) when it has a start-up operator; the scene as TOML
    (root attribute, see :mod:`drumctl.store`).
    """
    import h5py

    from drumctl.store import atomic_h5

    with atomic_h5(path, KIND, scene=model.scene) as fh:
        fh.create_dataset("rpms", data=model.rpms)
        fh.create_dataset("P", data=model.P_stack, compression="gzip")
        fh.create_dataset("visited", data=model.visited)
        if model.counts is not None:
            fh.create_dataset("counts", data=model.counts, compression="gzip")
        fh.attrs["lag_revolutions"] = model.lag_revolutions
        fh.attrs["method"] = model.method
        fh.create_dataset("regimes", data=np.array(model.regimes, dtype=object),
                          dtype=h5py.string_dtype())
        if model.grid is not None:
            model.grid.to_h5(fh.create_group("grid"))
        if model.startup is not None:
            g = fh.create_group("startup")
            g.create_dataset("rpms", data=model.startup.rpms)
            g.create_dataset("counts", data=model.startup.counts, compression="gzip")
    return path


def read_model(path) -> SpeedScheduledModel:
    """Read a model written by :func:`write_model`.

    Raises
    ------
    StoreError
        If the file is missing, damaged or of another kind.
    """
    from drumctl.errors import StoreError
    from drumctl.store import attr_text, open_h5, read_scene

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
            grid = None
            if "grid" in fh:
                from drumctl.cells import CellGrid

                grid = CellGrid.from_h5(fh["grid"])
            scene = read_scene(fh)
            startup = None
            if "startup" in fh:
                startup = (fh["startup/rpms"][()], fh["startup/counts"][()])
        except KeyError as exc:
            raise StoreError(f"{path}: damaged surrogate file: missing {exc}") from None
    try:
        model = SpeedScheduledModel.from_matrices(rpms, P, counts, grid=grid, scene=scene,
                                                  visited=visited, lag_revolutions=lag,
                                                  method=method, regimes=regimes)
        return model if startup is None else model.with_startup(*startup)
    except ValidationError as exc:
        raise StoreError(f"{path}: damaged surrogate file: {exc}") from None


def _without_dead_ends(P: np.ndarray, left: np.ndarray) -> np.ndarray:
    """P without the moves into cells no particle was seen to leave (``~left``).

    The columns of the cells that were left are renormalised (a column that only led into such
    cells keeps a self-loop); the other cells keep their self-loop and become isolated.
    """
    if left.all():
        return P
    out = np.array(P, dtype=float, copy=True)
    out[np.ix_(~left, left)] = 0.0
    total = out[:, left].sum(axis=0)
    cols = np.flatnonzero(left)
    empty = total <= 0.0
    out[cols[empty], cols[empty]] = 1.0
    total[empty] = 1.0
    out[:, cols] /= total
    return out

