"""The schedule design problem and its result: constraints, the true cost on the surrogate,
feasibility, and the designed schedule with what the surrogate predicts for it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from drumctl.errors import (
    ScheduleInfeasibleError,
    ValidationError,
    check_finite,
    check_integer,
    is_integer,
)
from drumctl.schedule.targets import (
    Target,
    bed_regime,
    check_model,
    regime_label,
    speeds_avoiding,
    steady_bed,
)
from drumctl.stochastic import check_distribution, tv_distance
from drumctl.store import atomic_h5, atomic_write_text
from drumctl.surrogate import SpeedScheduledModel

KIND = "schedule"
"""The ``drumctl_kind`` of a predicted-schedule file."""

NORMS = ("sq", "l1")
"""Norms of the state error: squared 2-norm or 1-norm."""

DEFAULT_LAM = {"sq": 1e-6, "l1": 1e-4}
"""Default speed-change penalty per rpm^2 (``"sq"``) or per rpm (``"l1"``): small next to the
state error of a bed that is far from its target (order 1e-2 per revolution), so it breaks ties
and smooths, without holding the drum back."""

DEFAULT_BAND_WEIGHT = {"sq": 3e-5, "l1": 3e-3}
"""Default weight per rpm of a speed's distance from a regime target's band: 30 rpm outside it
costs about as much as a bed 0.05 (TV) from the target (squared norm: ~1e-3; l1: ~0.1)."""


@dataclass(frozen=True, eq=False)
class ScheduleProblem:
    """A validated speed-schedule design problem; build it with :func:`make_problem`.

    Attributes
    ----------
    end_in_band : bool
        Regime targets: require the last speed in ``final_band`` (the solvers clear it when no
        schedule can get there).
    model : SpeedScheduledModel
    target : Target
    X0 : ndarray, shape (n, m)
        Initial state: the bed (m=1), or tagged and whole bed (m=2, mixing).
    combine : ndarray, shape (m,)
        ``e_k = X_k @ combine - target.state``.
    from_rpm : float
    horizon : int
    bounds : (float, float)
    max_ramp : float
        ``inf`` for no ramp limit.
    dwell : int
    lam : float
    weights : ndarray, shape (horizon,)
        Weight of the error after revolutions 1..K.
    norm : {"sq", "l1"}
    interpolation : str
        Surrogate interpolation rule used between identified speeds.
    final_band : (float, float) or None
        Regime targets: the speed of the last revolution must lie in the regime's identified
        speed band (``target.rpm_band`` clipped to the bounds), so that the drum ends in the
        regime and not only its bed near the regime's (``end_in_band``). The solvers drop that
        constraint (with the target then reported unreached) when no schedule can get there;
        the band penalty stays.
    band_weight : float
        Regime targets: weight of the speed's distance (rpm) to the band in every revolution
        (not squared, in both norms), times the revolution's weight. It makes
        the drum enter the regime early instead of creeping up to its edge at the end (the
        bed distributions of neighbouring regimes can be close).
    """

    model: SpeedScheduledModel
    target: Target
    X0: np.ndarray
    combine: np.ndarray
    from_rpm: float
    horizon: int
    bounds: tuple
    max_ramp: float
    dwell: int
    lam: float
    weights: np.ndarray
    norm: str
    interpolation: str
    final_band: tuple | None = None
    band_weight: float = 0.0
    end_in_band: bool = True

    # -- evaluation on the true (nonlinear) surrogate ------------------------------------------

    def simulate(self, rpm) -> np.ndarray:
        """States ``X_0 .. X_K`` (K+1, n, m) under a schedule (model.simulate), from the bed
        turning at ``from_rpm`` (a first revolution at another speed is a step change).

        Parameters
        ----------
        rpm : array_like, shape (K,)
            The schedule, rpm per revolution.
        """
        return self.model.simulate(self.X0, rpm, method=self.interpolation,
                                   previous_rpm=self.from_rpm)

    def errors(self, X: np.ndarray) -> np.ndarray:
        """``e_k`` (K+1, n) from states (K+1, n, m).

        Parameters
        ----------
        X : ndarray, shape (K+1, n, m)
            States, as :meth:`simulate` returns them.
        """
        return X @ self.combine - self.target.state[None, :]

    def cost(self, rpm, X: np.ndarray | None = None) -> float:
        """True objective of a schedule (see :mod:`drumctl.schedule`).

        Parameters
        ----------
        rpm : array_like, shape (K,)
            The schedule, rpm per revolution.
        X : ndarray, shape (K+1, n, m), optional
            Its states, when already simulated.
        """
        rpm = np.asarray(rpm, dtype=float)
        X = self.simulate(rpm) if X is None else X
        e = self.errors(X)[1:]
        d = np.diff(np.concatenate([[self.from_rpm], rpm]))
        out = self.band_distance(rpm)
        if self.norm == "sq":
            return float(self.weights @ (np.sum(e * e, axis=1) + self.band_weight * out)
                         + self.lam * d @ d)
        return float(self.weights @ (np.abs(e).sum(axis=1) + self.band_weight * out)
                     + self.lam * np.abs(d).sum())

    def band_distance(self, rpm) -> np.ndarray:
        """Distance (rpm) of each speed from the regime band (zeros without one).

        Parameters
        ----------
        rpm : array_like
            Speeds, rpm.
        """
        rpm = np.asarray(rpm, dtype=float)
        if self.final_band is None or self.band_weight == 0.0:
            return np.zeros(rpm.shape)
        lo, hi = self.final_band
        return np.maximum(lo - rpm, 0.0) + np.maximum(rpm - hi, 0.0)

    def distance(self, X: np.ndarray) -> np.ndarray:
        """Total-variation distance to the target after each revolution (K+1,).

        Parameters
        ----------
        X : ndarray, shape (K+1, n, m)
            States, as :meth:`simulate` returns them.
        """
        y = X @ self.combine
        return tv_distance(y, np.broadcast_to(self.target.state, y.shape))

    def violations(self, rpm, atol: float = 1e-6) -> list[str]:
        """Constraints a schedule breaks (empty list: feasible).

        Parameters
        ----------
        rpm : array_like, shape (K,)
            The schedule, rpm per revolution.
        atol : float
            Tolerance, rpm.
        """
        rpm = np.asarray(rpm, dtype=float)
        out = []
        if rpm.shape != (self.horizon,):
            return [f"schedule has shape {rpm.shape}; ({self.horizon},) required"]
        lo, hi = self.bounds
        if rpm.min() < lo - atol or rpm.max() > hi + atol:
            out.append(f"bounds: speeds span {rpm.min():g}-{rpm.max():g}, allowed {lo:g}-{hi:g}")
        d = np.diff(np.concatenate([[self.from_rpm], rpm]))
        if np.abs(d).max() > self.max_ramp + atol:
            out.append(f"ramp: a step of {np.abs(d).max():g} rpm > {self.max_ramp:g}")
        if self.dwell > 1:
            runs = _run_lengths(rpm, atol)
            if abs(rpm[0] - self.from_rpm) <= atol:
                runs = runs[1:]  # holding the current speed is no change (as in _level_bnb)
            if len(runs) > 1 and min(runs[:-1]) < self.dwell:
                out.append(f"dwell: a speed held {min(runs[:-1])} revolution(s) < {self.dwell}")
        return out

    def regime_ok(self, rpm) -> np.ndarray:
        """Per state k (K+1,): whether the speed of the revolution before it is in the regime.

        Parameters
        ----------
        rpm : array_like, shape (K,)
            The schedule, rpm per revolution.
        """
        speeds = np.concatenate([[self.from_rpm], np.asarray(rpm, dtype=float)])
        if self.target.kind != "regime":
            return np.ones(speeds.size, bool)
        cache = {}
        out = np.zeros(speeds.size, bool)
        lo, hi = self.model.rpm_range
        for k, w in enumerate(speeds):
            if w not in cache:
                if lo <= w <= hi:
                    cache[w] = regime_label(self.model, float(w), self.target.classifier,
                                            self.interpolation) == self.target.regime
                else:
                    cache[w] = False
            out[k] = cache[w]
        return out

    def relaxed(self, **changes) -> ScheduleProblem:
        """A copy with some constraints changed (horizon changes resize the weights).

        Parameters
        ----------
        **changes
            Fields of the problem and their new values (``max_ramp``, ``bounds``, ``dwell``,
            ``horizon``, ...).
        """
        if "horizon" in changes and changes["horizon"] != self.horizon:
            K = changes["horizon"]
            w = self.weights
            changes["weights"] = np.concatenate([w, np.full(max(K - w.size, 0), w[-1])])[:K]
        return replace(self, **changes)


def make_problem(model: SpeedScheduledModel, target: Target, *, from_rpm, horizon: int,
                 max_ramp=None, S0=None, bounds=None, dwell: int = 1, lam=None, weights=None,
                 norm: str = "sq", interpolation: str | None = None,
                 band_weight=None, avoid=()) -> ScheduleProblem:
    """Validate and assemble a :class:`ScheduleProblem`.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    target : Target
        From :func:`regime_target`, :func:`distribution_target` or :func:`mixing_target`.
    from_rpm : float
        The drum's current speed, rpm (the first step's ramp is measured from it).
    horizon : int
        Revolutions K to plan (1..10000).
    max_ramp : float, optional
        Largest speed change per revolution, rpm (> 0); None: no ramp limit.
    S0 : array_like, shape (n,), optional
        Initial distribution (tagged subset for mixing); default: the bed observed at
        ``from_rpm`` (:func:`steady_bed`; regime and distribution targets; mixing needs it).
    bounds : (float, float), optional
        Allowed speeds, rpm; default and largest: the identified range.
    dwell : int
        Minimum revolutions a speed must be held once changed (1: none).
    lam : float, optional
        Speed-change penalty (>= 0); default :data:`DEFAULT_LAM` [norm].
    weights : array_like, shape (horizon,), optional
        Weight of the error after each revolution (>= 0, not all zero); default all ones.
    norm : {"sq", "l1"}
    interpolation : str, optional
        Surrogate interpolation rule (default the model's); not ``"nearest"`` (no derivative).
    band_weight : float, optional
        Regime targets: weight of the speed's distance from the regime's band (>= 0); default
        :data:`DEFAULT_BAND_WEIGHT` [norm]. See :class:`ScheduleProblem`.
    avoid : sequence of str, optional
        Regimes no revolution may be in, e.g. ``("centrifuging",)`` to reach cataracting
        without passing through centrifuging: the bounds shrink to the speeds around
        ``from_rpm`` labelled otherwise (:func:`speeds_avoiding`).

    Raises
    ------
    ValidationError
        On any bad argument, naming it.
    ScheduleInfeasibleError
        If no first speed satisfies both the bounds and the ramp limit.
    """
    check_model(model)
    if not isinstance(target, Target):
        raise ValidationError(f"target is a {type(target).__name__}; build one with "
                              "regime_target, distribution_target or mixing_target")
    if target.state.shape != (model.n_cells,):
        raise ValidationError(f"target has {target.state.size} cells; the model has "
                              f"{model.n_cells}")
    w0 = check_finite("from_rpm", from_rpm)
    if w0 < 0:
        raise ValidationError(f"from_rpm = {from_rpm!r} is not allowed: a speed >= 0 rpm")
    K = check_integer("horizon", horizon, 1, 10000, what="an integer number of revolutions")
    if max_ramp is None:
        ramp = math.inf
    else:
        ramp = check_finite("max_ramp", max_ramp)
        if not ramp > 0:
            raise ValidationError(f"max_ramp = {max_ramp!r} is not allowed: rpm per revolution "
                                  "> 0 (or None for no limit)")
    rlo, rhi = (float(x) for x in model.rpm_range)
    if bounds is None:
        lo, hi = rlo, rhi
    else:
        try:
            lo, hi = (float(b) for b in bounds)
        except (TypeError, ValueError):
            raise ValidationError(f"bounds = {bounds!r} is not allowed: (lowest, highest) rpm"
                                  ) from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValidationError(f"bounds = {bounds!r} is not allowed: finite lowest <= highest")
        if lo < rlo - 1e-9 or hi > rhi + 1e-9:
            raise ValidationError(f"bounds = {bounds!r} is not allowed: the surrogate is "
                                  f"identified on [{rlo:g}, {rhi:g}] rpm only")
        lo, hi = max(lo, rlo), min(hi, rhi)
    if avoid:
        alo, ahi = speeds_avoiding(model, avoid, w0, classifier=target.classifier)
        if alo > hi or ahi < lo:
            raise ScheduleInfeasibleError(
                f"no speed within the bounds [{lo:g}, {hi:g}] rpm avoids "
                f"{', '.join(avoid)} (allowed around from_rpm: [{alo:g}, {ahi:g}])",
                closest=None, binding="bounds")
        lo, hi = max(lo, alo), min(hi, ahi)
    if not is_integer(dwell) or not 1 <= dwell <= K:
        raise ValidationError(f"dwell = {dwell!r} is not allowed: an integer in [1, horizon="
                              f"{K}]")
    if norm not in NORMS:
        raise ValidationError(f"norm = {norm!r} is not allowed: one of {NORMS}")
    lam = DEFAULT_LAM[norm] if lam is None else check_finite("lam", lam)
    bw = (DEFAULT_BAND_WEIGHT[norm] if band_weight is None
          else check_finite("band_weight", band_weight))
    if bw < 0:
        raise ValidationError(f"band_weight = {band_weight!r} is not allowed: a weight >= 0")
    if lam < 0:
        raise ValidationError(f"lam = {lam!r} is not allowed: a penalty >= 0")
    if weights is None:
        wts = np.ones(K)
    else:
        wts = np.asarray(weights, dtype=float)
        if wts.shape != (K,) or not np.all(np.isfinite(wts)) or wts.min() < 0 or wts.max() <= 0:
            raise ValidationError(f"weights has shape {wts.shape}; ({K},) finite weights >= 0, "
                                  "not all zero, are required")
    interp = model.method if interpolation is None else interpolation
    if interp == "nearest":
        raise ValidationError("interpolation = 'nearest' is not allowed: P is piecewise constant "
                              "in speed, so there is no derivative to design with; use 'linear'")
    model.resolve_method(interp)  # validates the name
    gap = max(lo - w0, w0 - hi, 0.0)
    if gap > ramp:
        raise ScheduleInfeasibleError(
            f"from_rpm = {w0:g} lies {gap:g} rpm outside the bounds [{lo:g}, {hi:g}] but "
            f"max_ramp = {ramp:g} rpm per revolution: no first speed is allowed",
            closest=None, binding="ramp+bounds")
    n = model.n_cells
    if S0 is None:
        if target.kind == "mixing":
            raise ValidationError("S0 is required for a mixing target: the tagged subset's "
                                  "distribution (e.g. drumctl.regions.tag(model, 'left-half', "
                                  "rpm=...))")
        if not rlo <= w0 <= rhi:
            raise ValidationError(f"from_rpm = {w0:g} lies outside the identified range "
                                  f"[{rlo:g}, {rhi:g}]; pass S0 (the bed's distribution)")
        S0 = steady_bed(model, w0, interp)
    S0 = check_distribution(S0, n, "S0")
    if S0.ndim != 1:
        raise ValidationError(f"S0 has shape {S0.shape}; one distribution ({n},) is required")
    if target.kind == "mixing":
        bed = target.bed
        if bed is None:
            if not rlo <= w0 <= rhi:
                raise ValidationError(f"from_rpm = {w0:g} lies outside the identified range; "
                                      "give the mixing target a bed distribution")
            bed = steady_bed(model, w0, interp)
        X0 = np.column_stack([S0, bed])
        comb = np.array([1.0, -1.0])
    else:
        X0 = S0[:, None].copy()
        comb = np.array([1.0])
    band = None
    if target.kind == "regime":
        blo, bhi = max(target.rpm_band[0], lo), min(target.rpm_band[1], hi)
        if blo > bhi:
            raise ScheduleInfeasibleError(
                f"the {target.regime} regime is identified at {target.rpm_band[0]:g}-"
                f"{target.rpm_band[1]:g} rpm, outside the bounds [{lo:g}, {hi:g}]",
                closest=None, binding="bounds")
        band = (blo, bhi)
    return ScheduleProblem(model, target, X0, comb, w0, K, (lo, hi), ramp, int(dwell), lam,
                           wts, norm, interp, band, bw if band is not None else 0.0)


def check_problem(problem) -> ScheduleProblem:
    """``problem`` if it is a :class:`ScheduleProblem`, else a ValidationError.

    Parameters
    ----------
    problem : object
        What the caller gave.
    """
    if not isinstance(problem, ScheduleProblem):
        raise ValidationError(f"problem is a {type(problem).__name__}; build a ScheduleProblem "
                              "with make_problem")
    return problem


def _run_lengths(rpm: np.ndarray, atol: float) -> list[int]:
    runs, count = [], 1
    for a, b in zip(rpm[:-1], rpm[1:]):
        if abs(b - a) <= atol:
            count += 1
        else:
            runs.append(count)
            count = 1
    runs.append(count)
    return runs


@dataclass(frozen=True, eq=False)
class ScheduleResult:
    """A designed schedule and what the surrogate predicts for it.

    Attributes
    ----------
    rpm : ndarray, shape (K,)
        Speed during each revolution.
    states : ndarray, shape (K+1, n, m)
        Predicted states ``X_0 .. X_K`` (column 0: the bed or tagged subset).
    distance : ndarray, shape (K+1,)
        Total-variation distance to the target after each revolution.
    cost : float
        True objective.
    reached_at : int or None
        First revolution count k with ``distance[k] <= tolerance`` (and, for a regime, the last
        revolution's speed labelled that regime).
    held_from : int or None
        First k from which that holds up to the horizon; None: not reached at the horizon.
    method : str
    iterations : int
    seconds : float
        Wall time of the solve.
    converged : bool
        SCP: stopped on the tolerance (not the iteration limit). MILP: solver proved optimality.
    bound : float or None
        MILP: the solver's lower bound on the optimum.
    history : tuple of float
        SCP: the true cost after each accepted step.
    problem : ScheduleProblem
    """

    rpm: np.ndarray
    states: np.ndarray
    distance: np.ndarray
    cost: float
    reached_at: int | None
    held_from: int | None
    method: str
    iterations: int
    seconds: float
    converged: bool
    problem: ScheduleProblem = field(repr=False)
    bound: float | None = None
    history: tuple = ()

    @property
    def reached(self) -> bool:
        """Whether the target is reached and held up to the horizon."""
        return self.held_from is not None

    def summary(self) -> str:
        """One line: method, target, where it is reached, cost, iterations and time."""
        t = self.problem.target
        where = (f"reached at revolution {self.reached_at}, held from {self.held_from}"
                 if self.reached else f"not reached (closest {self.distance.min():.3g} at "
                 f"revolution {int(np.argmin(self.distance))})")
        return (f"{self.method}: {t.description}; {where}; TV tolerance {t.tolerance:g}; cost "
                f"{self.cost:.6g}; {self.iterations} iterations in {self.seconds:.2f} s")

    def bed_regimes(self) -> list[str]:
        """The regime the predicted bed looks like after each revolution
        (:func:`~drumctl.schedule.targets.bed_regime`): the whole bed from the one turning at
        ``from_rpm``, whatever subset the states follow."""
        p = self.problem
        bed = p.model.simulate(p.model.steady_bed(p.from_rpm, clamp=True), self.rpm,
                               method=p.interpolation, previous_rpm=p.from_rpm)
        return [bed_regime(p.model, S) for S in bed[1:]]

    def write_csv(self, path) -> None:
        """Schedule table: revolution, rpm, distance after it, regime label of its speed, and
        the regime the predicted bed looks like after it (:meth:`bed_regimes`).

        Parameters
        ----------
        path : path-like
            The CSV file (written atomically).
        """
        labels = _labels_of(self.problem, self.rpm)
        beds = self.bed_regimes()
        lines = ["revolution,rpm,tv_distance_after,regime,bed_regime"]
        for k, w in enumerate(self.rpm):
            lines.append(f"{k},{w:.6g},{self.distance[k + 1]:.6g},{labels[k]},{beds[k]}")
        atomic_write_text(path, "\n".join(lines) + "\n")

    def write_h5(self, path) -> None:
        """Schedule and predicted states (HDF5, kind ``"schedule"``, atomically).

        Parameters
        ----------
        path : path-like
            The file.
        """
        p = self.problem
        with atomic_h5(path, KIND, scene=p.model.scene) as fh:
            fh.create_dataset("rpm", data=self.rpm)
            fh.create_dataset("states", data=self.states, compression="gzip")
            fh.create_dataset("distance", data=self.distance)
            fh.create_dataset("target", data=p.target.state)
            fh.attrs["target_kind"] = p.target.kind
            fh.attrs["target_description"] = p.target.description
            fh.attrs["tolerance"] = p.target.tolerance
            fh.attrs["from_rpm"] = p.from_rpm
            fh.attrs["max_ramp"] = p.max_ramp
            fh.attrs["bounds"] = np.asarray(p.bounds)
            fh.attrs["dwell"] = p.dwell
            fh.attrs["norm"] = p.norm
            fh.attrs["lam"] = p.lam
            fh.attrs["method"] = self.method
            fh.attrs["cost"] = self.cost
            fh.attrs["reached_at"] = -1 if self.reached_at is None else self.reached_at
            fh.attrs["held_from"] = -1 if self.held_from is None else self.held_from

    def plot(self, axes=None):
        """Speed per revolution and distance to the target (:func:`drumctl.plots.schedule`).

        Parameters
        ----------
        axes : pair of Axes, optional
            Where to draw (default: a new figure).
        """
        from drumctl import plots

        return plots.schedule(self, axes)


def _labels_of(problem: ScheduleProblem, rpm) -> list[str]:
    cache: dict[float, str] = {}
    out = []
    for w in np.asarray(rpm, dtype=float):
        if w not in cache:
            cache[w] = regime_label(problem.model, float(w), problem.target.classifier,
                                    problem.interpolation)
        out.append(cache[w])
    return out


def evaluate(problem: ScheduleProblem, rpm, *, method: str = "given", iterations: int = 0,
             seconds: float = 0.0, converged: bool = True, bound=None,
             history=()) -> ScheduleResult:
    """Predict, cost and score any schedule on the problem (no optimisation).

    Parameters
    ----------
    problem : ScheduleProblem
        The problem.
    rpm : array_like, shape (K,)
        The schedule, rpm per revolution.
    method : str
        Recorded as the result's method.
    iterations : int
        Recorded (solver iterations).
    seconds : float
        Recorded (solver wall time).
    converged : bool
        Recorded (whether the solver converged).
    bound : float, optional
        Recorded (a lower bound on the optimum).
    history : sequence of float
        Recorded (costs after accepted steps).
    """
    rpm = np.asarray(rpm, dtype=float).copy()
    if rpm.shape != (problem.horizon,):
        raise ValidationError(f"rpm has shape {rpm.shape}; ({problem.horizon},) is required")
    X = problem.simulate(rpm)
    dist = problem.distance(X)
    ok = (dist <= problem.target.tolerance) & problem.regime_ok(rpm)
    reached = int(np.argmax(ok)) if ok.any() else None
    held = None
    if ok[-1]:
        bad = np.flatnonzero(~ok)
        held = int(bad[-1] + 1) if bad.size else 0
    return ScheduleResult(rpm, X, dist, problem.cost(rpm, X), reached, held, method,
                          iterations, seconds, converged, problem, bound, tuple(history))
