"""Drum-speed schedules that steer the bed to a target, designed on the surrogate.

The bed's cell distribution evolves by ``S(k+1) = P(w_k) S(k)`` (one step per revolution) under
a :class:`~drumctl.surrogate.SpeedScheduledModel`. A :class:`ScheduleProblem` asks for speeds
``w_0 .. w_{K-1}`` (rpm, one per revolution) that::

    minimise   sum_k a_k (||e_k||^2 + mu b_k)    +  lam sum_k (r_k - r_{k-1})^2     (norm="sq")
    or         sum_k a_k (||e_k||_1 + mu b_k)    +  lam sum_k |r_k - r_{k-1}|        (norm="l1")

for speeds ``r_0 .. r_{K-1}`` subject to ``lo <= r_k <= hi``, ``|r_k - r_{k-1}| <= max_ramp``
(``r_{-1}`` = the current speed) and, optionally, a minimum dwell. ``e_k = X_k c - s*`` is the
error of the state after ``k + 1`` revolutions: ``S - S*`` for a distribution or a regime,
``S_tag - S_bed`` for mixing (see the targets below); ``a_k`` are per-revolution weights (1 by
default). For a regime target ``b_k`` is the distance (rpm) of ``r_k`` from the regime's
identified speed band (linear, not squared, in both norms: an exact penalty that drives the
speed into the band instead of leaving it a fraction of an rpm short), and the last speed must
lie in the band. Penalising every revolution,
not only the last, makes early arrival cheaper than late arrival.

Targets
-------
:func:`regime_target`
    The stationary distribution at a representative identified speed of the regime, and the
    regime's CDI band as identified; reached when the state is within ``tolerance`` (total
    variation) of it *and* the speed of the last revolution is labelled that regime.
:func:`distribution_target`
    A given distribution ``S*``.
:func:`mixing_target`
    A tagged subset is mixed when the tagged fraction is the same in every occupied cell, i.e.
    when ``S_tag = S_bed`` (the whole bed's distribution, which also moves when the speed
    changes). The distance is ``0.5 * sum_i |S_tag,i - S_bed,i|``: the bed-weighted distance of
    the tagged concentration from uniform over the occupied cells. The difference obeys the same
    linear dynamics, so it is steered like a distribution with target 0.

Methods
-------
:func:`solve_scp`
    Sequential convex programming: linearise ``X(k+1) = P(w_k) X(k)`` about the current
    schedule (``dP/dw`` from the surrogate, ``dX(k+1)/dX(k) = P``), solve the convex
    subproblem with cvxpy inside a box trust region on the speed step, accept or reject the step
    by the true cost (:meth:`SpeedScheduledModel.simulate`), stop when the predicted decrease is
    below ``tol`` times the cost. Local: a global optimum is not guaranteed.
:func:`solve_milp`
    The exact optimum over piecewise-constant schedules whose speeds are identified speeds
    ("levels", where P is data, not interpolation), for either norm. Two engines:

    ``engine="bnb"`` (default)
        Breadth-first branch and bound over the level tree with exact pruning by cost and by
        dominance (see :func:`_level_bnb`). Chosen as the default because it is exact for the
        squared norm too and takes well under a second where the MILP below takes minutes.
    ``engine="cvxpy"``
        The mixed-integer program: one-hot binaries ``z[k, l]``; the bilinear ``P_l X_k``
        products disaggregated as ``V[k, l] >= 0`` with column sums at most ``z[k, l]`` and
        ``sum_l V[k, l] = X_k``, so ``V[k, l] = z[k, l] X_k`` exactly for binary ``z`` (big-M
        with the valid bound ``sum X = 1`` of a distribution), and
        ``X_{k+1} = sum_l P_l V[k, l]``. With ``norm="l1"`` a MILP for HiGHS (installed with
        cvxpy); ``norm="sq"`` makes it an MIQP, which none of cvxpy's installed solvers
        (CLARABEL, OSQP, SCS, SCIPY, HIGHS) solves. Its LP relaxation lets a fractional speed
        choice split the bed over several speeds, which is weak; it is the independent check of
        the tree search on short horizons.

Infeasible targets raise :class:`~drumctl.errors.ScheduleInfeasibleError` with the closest
schedule found (``closest``) and the constraint that binds (``binding``: ``"ramp"``,
``"bounds"``, ``"dwell"`` or ``"horizon"``; a comma-separated list when relaxing any one of
them alone reaches the target, a ``+``-joined one when only relaxing them together does, and
``"target"`` when no relaxation within the identified range reaches it; see :func:`diagnose`).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from drumctl.analysis import check_distribution
from drumctl.errors import ScheduleInfeasibleError, ValidationError
from drumctl.surrogate import SpeedScheduledModel, tv_distance

KIND = "schedule"
NORMS = ("sq", "l1")
METHODS = ("scp", "milp")
TARGET_KINDS = ("regime", "distribution", "mixing")

DEFAULT_LAM = {"sq": 1e-6, "l1": 1e-4}
DEFAULT_BAND_WEIGHT = {"sq": 3e-5, "l1": 3e-3}
"""Default weight per rpm of a speed's distance from a regime target's band: 30 rpm outside it
costs about as much as a bed 0.05 (TV) from the target (squared norm: ~1e-3; l1: ~0.1)."""
"""Default speed-change penalty per rpm^2 (``"sq"``) or per rpm (``"l1"``): small next to the
state error of a bed that is far from its target (order 1e-2 per revolution), so it breaks ties
and smooths, without holding the drum back."""

_MILP_GRID = 1e-6

MIQP_SOLVERS = ("SCIP", "GUROBI", "MOSEK", "CPLEX", "XPRESS", "COPT")


# ----------------------------------------------------------------------------------------------
# targets
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Target:
    """What a schedule steers to.

    Attributes
    ----------
    kind : {"regime", "distribution", "mixing"}
    state : ndarray, shape (n,)
        ``S*`` (zero for mixing: the target of ``S_tag - S_bed``).
    tolerance : float
        Total-variation distance at which the target counts as reached.
    regime : str or None
        The regime name (regime targets).
    rpm : float or None
        Representative identified speed (regime targets).
    rpm_band : (float, float) or None
        Identified speeds labelled with the regime (lowest, highest).
    cdi_band : (float, float) or None
        CDI range of P at those identified speeds.
    labels : tuple of (float, str)
        The regime label of every identified speed (regime targets).
    bed : ndarray or None
        Whole-bed distribution at the start (mixing); default: stationary at the current speed.
    classifier : object or None
        A :class:`~drumctl.regimes.RegimeClassifier` used for the labels, or None for the
        regimes observed at the identified speeds (:meth:`SpeedScheduledModel.regime`).
    """

    kind: str
    state: np.ndarray
    tolerance: float
    regime: str | None = None
    rpm: float | None = None
    rpm_band: tuple | None = None
    cdi_band: tuple | None = None
    labels: tuple = ()
    bed: np.ndarray | None = None
    classifier: object = None

    @property
    def description(self) -> str:
        if self.kind == "regime":
            return (f"regime {self.regime} (stationary bed at {self.rpm:g} rpm; identified at "
                    f"{self.rpm_band[0]:g}-{self.rpm_band[1]:g} rpm, CDI "
                    f"{self.cdi_band[0]:.3g}-{self.cdi_band[1]:.3g})")
        if self.kind == "mixing":
            return "mixed tagged subset (tagged fraction uniform over the occupied cells)"
        return "given distribution"


def _check_tolerance(tolerance) -> float:
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float, np.floating)):
        raise ValidationError(f"tolerance = {tolerance!r} is not allowed: a number in (0, 1)")
    t = float(tolerance)
    if not (0.0 < t < 1.0):
        raise ValidationError(f"tolerance = {tolerance!r} is not allowed: a total-variation "
                              "distance in (0, 1) is required")
    return t


def _label(model: SpeedScheduledModel, rpm: float, classifier, method=None) -> str:
    """The regime at ``rpm``: observed in the bed at the nearest identified speed
    (:meth:`SpeedScheduledModel.regime`), or from a calibrated classifier when given."""
    from drumctl.analysis import cdi

    if classifier is None:
        return model.regime(rpm)
    c = cdi(model.P(float(rpm), method=method, clamp=True))
    return classifier.classify(rpm, c, scene=model.scene).label


def speed_labels(model: SpeedScheduledModel, *, classifier=None) -> list[tuple[float, str, float]]:
    """``(rpm, regime, CDI)`` of every identified speed of ``model``."""
    from drumctl.analysis import cdi

    return [(float(r), _label(model, float(r), classifier), float(cdi(P)))
            for r, P in zip(model.rpms, model.P_stack)]


def regime_target(model: SpeedScheduledModel, regime: str, *, classifier=None,
                  tolerance: float = 0.05) -> Target:
    """Target a flow regime as identified in ``model``.

    The identified speeds are labelled by the regime observed in the bed there
    (``model.regimes``; ``classifier.classify(rpm, cdi)`` instead when a calibrated
    :class:`~drumctl.regimes.RegimeClassifier` is given); the representative speed is the
    labelled speed nearest the middle of the labelled ones (the lower on a tie), and the target
    state is its stationary distribution.

    Raises
    ------
    ValidationError
        If ``regime`` is not a regime name, or no identified speed carries that label.
    """
    from drumctl.analysis import REGIMES

    _check_model(model)
    if regime not in REGIMES:
        raise ValidationError(f"regime = {regime!r} is not allowed: one of {', '.join(REGIMES)}")
    tol = _check_tolerance(tolerance)
    labels = speed_labels(model, classifier=classifier)
    mine = [(r, c) for r, lab, c in labels if lab == regime]
    if not mine:
        seen = ", ".join(f"{r:g} rpm: {lab}" for r, lab, _ in labels)
        hint = ("the surrogate's speeds carry no observed regime: build it from models "
                "identified with velocities (drumctl sweep records them by default)"
                if classifier is None and all(lab == "unknown" for _, lab, _ in labels)
                else "identify speeds in that regime")
        raise ValidationError(f"regime = {regime!r}: no identified speed of the surrogate is "
                              f"labelled {regime} ({seen}); {hint}")
    rs = np.array([r for r, _ in mine])
    cs = np.array([c for _, c in mine])
    mid = 0.5 * (rs.min() + rs.max())
    rep = float(rs[np.argmin(np.abs(rs - mid))])
    return Target("regime", model.stationary(rep), tol, regime=regime, rpm=rep,
                  rpm_band=(float(rs.min()), float(rs.max())),
                  cdi_band=(float(cs.min()), float(cs.max())),
                  labels=tuple((r, lab) for r, lab, _ in labels), classifier=classifier)


def distribution_target(model: SpeedScheduledModel, S, *, tolerance: float = 0.05) -> Target:
    """Target a given distribution ``S`` (n,) of the bed over the cells."""
    _check_model(model)
    S = check_distribution(S, model.n_cells, "target")
    if S.ndim != 1:
        raise ValidationError(f"target has shape {S.shape}; one distribution ({model.n_cells},) "
                              "is required")
    return Target("distribution", S.copy(), _check_tolerance(tolerance))


def mixing_target(model: SpeedScheduledModel, *, bed=None, tolerance: float = 0.05) -> Target:
    """Target a well-mixed tagged subset (the problem's ``S0`` is the tagged distribution).

    Parameters
    ----------
    bed : array_like, shape (n,), optional
        The whole bed's distribution at the start; default: stationary at the current speed.
    """
    _check_model(model)
    if bed is not None:
        bed = check_distribution(bed, model.n_cells, "bed")
        if bed.ndim != 1:
            raise ValidationError(f"bed has shape {bed.shape}; ({model.n_cells},) is required")
    return Target("mixing", np.zeros(model.n_cells), _check_tolerance(tolerance), bed=bed)


def _check_model(model) -> None:
    if not isinstance(model, SpeedScheduledModel):
        raise ValidationError(f"model is a {type(model).__name__}; a SpeedScheduledModel is "
                              "required")


# ----------------------------------------------------------------------------------------------
# the problem
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ScheduleProblem:
    """A validated speed-schedule design problem; build it with :func:`make_problem`.

    Attributes
    ----------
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
        """States ``X_0 .. X_K`` (K+1, n, m) under a schedule (model.simulate)."""
        return self.model.simulate(self.X0, rpm, method=self.interpolation)

    def errors(self, X: np.ndarray) -> np.ndarray:
        """``e_k`` (K+1, n) from states (K+1, n, m)."""
        return X @ self.combine - self.target.state[None, :]

    def cost(self, rpm, X: np.ndarray | None = None) -> float:
        """True objective of a schedule (see the module docstring)."""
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
        """Distance (rpm) of each speed from the regime band (zeros without one)."""
        rpm = np.asarray(rpm, dtype=float)
        if self.final_band is None or self.band_weight == 0.0:
            return np.zeros(rpm.shape)
        lo, hi = self.final_band
        return np.maximum(lo - rpm, 0.0) + np.maximum(rpm - hi, 0.0)

    def distance(self, X: np.ndarray) -> np.ndarray:
        """Total-variation distance to the target after each revolution (K+1,)."""
        return 0.5 * np.abs(self.errors(X)).sum(axis=1)

    def violations(self, rpm, atol: float = 1e-6) -> list[str]:
        """Constraints a schedule breaks (empty list: feasible)."""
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
        """Per state k (K+1,): whether the speed of the revolution before it is in the regime."""
        speeds = np.concatenate([[self.from_rpm], np.asarray(rpm, dtype=float)])
        if self.target.kind != "regime":
            return np.ones(speeds.size, bool)
        cache = {}
        out = np.zeros(speeds.size, bool)
        lo, hi = self.model.rpm_range
        for k, w in enumerate(speeds):
            if w not in cache:
                if lo <= w <= hi:
                    cache[w] = _label(self.model, float(w), self.target.classifier,
                                      self.interpolation) == self.target.regime
                else:
                    cache[w] = False
            out[k] = cache[w]
        return out

    def relaxed(self, **changes) -> ScheduleProblem:
        """A copy with some constraints changed (horizon changes resize the weights)."""
        if "horizon" in changes and changes["horizon"] != self.horizon:
            K = changes["horizon"]
            w = self.weights
            changes["weights"] = np.concatenate([w, np.full(max(K - w.size, 0), w[-1])])[:K]
        return replace(self, **changes)


def make_problem(model: SpeedScheduledModel, target: Target, *, from_rpm, horizon: int,
                 max_ramp=None, S0=None, bounds=None, dwell: int = 1, lam=None, weights=None,
                 norm: str = "sq", interpolation: str | None = None,
                 band_weight=None) -> ScheduleProblem:
    """Validate and assemble a :class:`ScheduleProblem`.

    Parameters
    ----------
    model : SpeedScheduledModel
    target : Target
        From :func:`regime_target`, :func:`distribution_target` or :func:`mixing_target`.
    from_rpm : float
        The drum's current speed, rpm (the first step's ramp is measured from it).
    horizon : int
        Revolutions K to plan (1..10000).
    max_ramp : float, optional
        Largest speed change per revolution, rpm (> 0); None: no ramp limit.
    S0 : array_like, shape (n,), optional
        Initial distribution (tagged subset for mixing); default: stationary at ``from_rpm``
        (regime and distribution targets; mixing needs it).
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

    Raises
    ------
    ValidationError
        On any bad argument, naming it.
    ScheduleInfeasibleError
        If no first speed satisfies both the bounds and the ramp limit.
    """
    _check_model(model)
    if not isinstance(target, Target):
        raise ValidationError(f"target is a {type(target).__name__}; build one with "
                              "regime_target, distribution_target or mixing_target")
    if target.state.shape != (model.n_cells,):
        raise ValidationError(f"target has {target.state.size} cells; the model has "
                              f"{model.n_cells}")
    w0 = _number("from_rpm", from_rpm)
    if w0 < 0:
        raise ValidationError(f"from_rpm = {from_rpm!r} is not allowed: a speed >= 0 rpm")
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or not (
            1 <= horizon <= 10000):
        raise ValidationError(f"horizon = {horizon!r} is not allowed: an integer number of "
                              "revolutions in [1, 10000]")
    K = int(horizon)
    if max_ramp is None:
        ramp = math.inf
    else:
        ramp = _number("max_ramp", max_ramp)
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
    if isinstance(dwell, bool) or not isinstance(dwell, (int, np.integer)) or not (
            1 <= dwell <= K):
        raise ValidationError(f"dwell = {dwell!r} is not allowed: an integer in [1, horizon="
                              f"{K}]")
    if norm not in NORMS:
        raise ValidationError(f"norm = {norm!r} is not allowed: one of {NORMS}")
    lam = DEFAULT_LAM[norm] if lam is None else _number("lam", lam)
    bw = DEFAULT_BAND_WEIGHT[norm] if band_weight is None else _number("band_weight",
                                                                        band_weight)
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
    model._method(interp)  # validates the name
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
                                  "distribution (e.g. model.tag('left-half', rpm=...))")
        if not rlo <= w0 <= rhi:
            raise ValidationError(f"from_rpm = {w0:g} lies outside the identified range "
                                  f"[{rlo:g}, {rhi:g}]; pass S0 (the bed's distribution)")
        S0 = model.stationary(w0, method=interp)
    S0 = check_distribution(S0, n, "S0")
    if S0.ndim != 1:
        raise ValidationError(f"S0 has shape {S0.shape}; one distribution ({n},) is required")
    if target.kind == "mixing":
        bed = target.bed
        if bed is None:
            if not rlo <= w0 <= rhi:
                raise ValidationError(f"from_rpm = {w0:g} lies outside the identified range; "
                                      "give the mixing target a bed distribution")
            bed = model.stationary(w0, method=interp)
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


def _number(name, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValidationError(f"{name} = {value!r} is not allowed: a number is required")
    v = float(value)
    if not math.isfinite(v):
        raise ValidationError(f"{name} = {value!r} is not allowed: a finite number is required")
    return v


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


# ----------------------------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------------------------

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
        return self.held_from is not None

    def summary(self) -> str:
        t = self.problem.target
        where = (f"reached at revolution {self.reached_at}, held from {self.held_from}"
                 if self.reached else f"not reached (closest {self.distance.min():.3g} at "
                 f"revolution {int(np.argmin(self.distance))})")
        return (f"{self.method}: {t.description}; {where}; TV tolerance {t.tolerance:g}; cost "
                f"{self.cost:.6g}; {self.iterations} iterations in {self.seconds:.2f} s")

    def write_csv(self, path) -> None:
        """Schedule table: revolution, rpm, distance after it, regime label of its speed."""
        from drumctl.store import atomic_write_text

        labels = _labels_of(self.problem, self.rpm)
        lines = ["revolution,rpm,tv_distance_after,regime"]
        for k, w in enumerate(self.rpm):
            lines.append(f"{k},{w:.6g},{self.distance[k + 1]:.6g},{labels[k]}")
        atomic_write_text(path, "\n".join(lines) + "\n")

    def write_h5(self, path) -> None:
        """Schedule and predicted states (HDF5, kind ``"schedule"``, atomically)."""
        from drumctl.store import atomic_h5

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
        """Two panels: speed per revolution, distance to the target with the tolerance."""
        import matplotlib.pyplot as plt

        if axes is None:
            _, axes = plt.subplots(2, 1, sharex=True, figsize=(6.5, 5.0))
        a0, a1 = axes
        K = self.rpm.size
        a0.step(np.arange(K + 1), np.concatenate([self.rpm, self.rpm[-1:]]), where="post")
        a0.axhline(self.problem.from_rpm, color="0.6", lw=0.8, ls=":")
        a0.set_ylabel("drum speed (rpm)")
        a0.set_title(self.problem.target.description, fontsize=8)
        a1.plot(np.arange(K + 1), self.distance, marker=".")
        a1.axhline(self.problem.target.tolerance, color="C3", ls="--", lw=0.8, label="tolerance")
        if self.reached_at is not None:
            a1.axvline(self.reached_at, color="C2", lw=0.8, label="reached")
        a1.set_xlabel("revolution")
        a1.set_ylabel("TV distance to target")
        a1.legend(fontsize=8)
        return axes


def _labels_of(problem: ScheduleProblem, rpm) -> list[str]:
    cache: dict[float, str] = {}
    out = []
    for w in np.asarray(rpm, dtype=float):
        if w not in cache:
            cache[w] = _label(problem.model, float(w), problem.target.classifier,
                              problem.interpolation)
        out.append(cache[w])
    return out


def evaluate(problem: ScheduleProblem, rpm, *, method: str = "given", iterations: int = 0,
             seconds: float = 0.0, converged: bool = True, bound=None,
             history=()) -> ScheduleResult:
    """Predict, cost and score any schedule on the problem (no optimisation)."""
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


# ----------------------------------------------------------------------------------------------
# method 1: sequential convex programming
# ----------------------------------------------------------------------------------------------

def _blocks(K: int, dwell: int) -> np.ndarray:
    """(K, nb) 0/1 matrix mapping block speeds to revolutions (blocks of ``dwell``)."""
    nb = -(-K // dwell)
    B = np.zeros((K, nb))
    B[np.arange(K), np.arange(K) // dwell] = 1.0
    return B


def initial_schedule(problem: ScheduleProblem) -> np.ndarray:
    """A feasible start: ramp at ``max_ramp`` toward a goal speed, then hold it.

    The goal is the target regime's representative speed, else the identified speed whose
    stationary bed is closest to the target (distribution) or the highest allowed speed
    (mixing, which faster drums do faster in the usual regimes).
    """
    p = problem
    lo, hi = p.bounds
    t = p.target
    if t.kind == "regime":
        goal = t.rpm
    elif t.kind == "distribution":
        cands = [r for r in p.model.rpms if lo <= r <= hi] or [0.5 * (lo + hi)]
        d = [float(tv_distance(p.model.stationary(float(r), method=p.interpolation), t.state))
             for r in cands]
        goal = float(cands[int(np.argmin(d))])
    else:
        goal = hi
    goal = min(max(goal, lo), hi)
    nb = -(-p.horizon // p.dwell)
    theta = np.empty(nb)
    w = p.from_rpm
    for b in range(nb):
        step = np.clip(goal - w, -p.max_ramp, p.max_ramp)
        w = min(max(w + step, lo), hi)  # make_problem checked that the first step exists
        theta[b] = w
    return _blocks(p.horizon, p.dwell) @ theta


def _sensitivity(p: ScheduleProblem, rpm: np.ndarray, X: np.ndarray, B: np.ndarray):
    """d e_k / d theta, stacked (K*n, nb), for e_1..e_K (block speeds theta, rpm = B theta).

    Forward recursion of the linearisation: G(k+1) = P_k G(k) + (dP_k y_k) B[k]^T with
    y_k = X_k c, G(0) = 0. Distinct speeds are evaluated once.
    """
    K, nb = B.shape
    n = X.shape[1]
    y = X @ p.combine  # (K+1, n)
    speeds, inv = np.unique(rpm, return_inverse=True)
    Pm = np.stack([p.model.P(float(w), method=p.interpolation) for w in speeds])
    dPm = np.stack([p.model.dP(float(w), method=p.interpolation) for w in speeds])
    G = np.zeros((n, nb))
    out = np.empty((K, n, nb))
    for k in range(K):
        q = inv[k]
        G = Pm[q] @ G
        G += np.outer(dPm[q] @ y[k], B[k])
        out[k] = G
    return out


class _SCPSubproblem:
    """The convex subproblem, built once with cvxpy Parameters and re-solved each iteration."""

    def __init__(self, p: ScheduleProblem, B: np.ndarray, solver, scale: float, band):
        import cvxpy as cp

        K, nb = B.shape
        self.p, self.B, self.solver = p, B, solver
        self.d = cp.Variable(nb)
        self.theta = cp.Parameter(nb)
        self.delta = cp.Parameter(nonneg=True)
        # A fixed scale (1 / the starting cost) keeps the objective near 1 for the solver's
        # tolerances; a Parameter there would make the problem non-DPP (re-canonicalised).
        self.scale = scale
        w = B @ (self.theta + self.d)
        D = np.eye(K) - np.eye(K, k=-1)
        e0 = np.zeros(K)
        e0[0] = p.from_rpm
        dw = D @ w - e0
        lo, hi = p.bounds
        cons = [cp.abs(self.d) <= self.delta, w >= lo, w <= hi]
        bandpen = 0.0
        if band is not None:
            cons += [w[K - 1] >= band[0], w[K - 1] <= band[1]]
        if p.final_band is not None and p.band_weight > 0:
            blo, bhi = p.final_band
            outside = cp.pos(blo - w) + cp.pos(w - bhi)
            bandpen = p.band_weight * (p.weights @ outside)
        if math.isfinite(p.max_ramp):
            cons.append(cp.abs(dw) <= p.max_ramp)
        if p.norm == "sq":
            # Least squares compressed to nb rows (see solve()).
            self.R = cp.Parameter((nb, nb))
            self.r = cp.Parameter(nb)
            state = cp.sum_squares(self.R @ self.d + self.r)
            pen = p.lam * cp.sum_squares(dw) + bandpen
            self.prob = cp.Problem(cp.Minimize(self.scale * (state + pen)), cons)
        else:
            # The l1 residual cannot be compressed; a (K n x nb) Parameter would make every
            # re-solve map a large parameter tensor, slower than building the LP afresh.
            self.prob = None
            self.pen = p.lam * cp.norm1(dw) + bandpen
            self.cons = cons
        self.const = 0.0

    def solve(self, theta, Gs, e, delta):
        import cvxpy as cp

        p = self.p
        sw = np.sqrt(p.weights) if p.norm == "sq" else p.weights
        A = (Gs * sw[:, None, None]).reshape(-1, Gs.shape[2])
        b = (e * sw[:, None]).reshape(-1)
        self.theta.value = theta
        self.delta.value = delta
        if p.norm == "sq":
            # ||A d + b||^2 = ||R d + r||^2 + const from the normal equations H = A^T A =
            # U diag(s) U^T: R = diag(sqrt s) U^T, r = diag(1/sqrt s) U^T A^T b (directions with
            # s ~ 0 carry no cost). A thin QR of A would do the same, but LAPACK's QR of this
            # tall matrix was ~30x slower than the product on the shared machines.
            H = A.T @ A
            g = A.T @ b
            sv, U = np.linalg.eigh(H)
            good = sv > 1e-12 * max(sv.max(), 1e-300)
            root = np.sqrt(np.where(good, sv, 0.0))
            R = root[:, None] * U.T
            r = np.where(good, (U.T @ g) / np.where(good, root, 1.0), 0.0)
            self.R.value, self.r.value = R, r
            self.const = float(b @ b - r @ r)
        else:
            self.prob = cp.Problem(cp.Minimize(self.scale * (cp.norm1(A @ self.d + b)
                                                             + self.pen)), self.cons)
            self.const = 0.0
        try:
            with warnings.catch_warnings():
                # cvxpy's interval arithmetic multiplies 0 by inf on unbounded expressions;
                # the NaN it warns about is not used by the solve.
                warnings.filterwarnings("ignore", category=RuntimeWarning,
                                        module="cvxpy.utilities.bounds")
                self.prob.solve(solver=self.solver)
        except cp.error.SolverError as exc:
            raise ScheduleInfeasibleError(f"the SCP subproblem failed in {self.solver}: {exc}",
                                          binding="solver") from None
        if self.d.value is None or self.prob.status not in ("optimal", "optimal_inaccurate"):
            raise ScheduleInfeasibleError(f"the SCP subproblem is {self.prob.status} in "
                                          f"{self.solver}", binding="solver")
        model_cost = float(self.prob.value) / self.scale + self.const
        return np.asarray(self.d.value, dtype=float), model_cost


def _default_solver(norm: str) -> str:
    import cvxpy as cp

    have = cp.installed_solvers()
    # CLARABEL for both norms: for the l1 LPs it is as quick as HIGHS here, and HiGHS prints a
    # banner on every solve.
    prefs = ("CLARABEL", "OSQP", "ECOS", "SCS") if norm == "sq" else ("CLARABEL", "HIGHS",
                                                                        "ECOS", "SCS")
    for s in prefs:
        if s in have:
            return s
    raise ValidationError(f"no convex solver found among cvxpy's installed solvers {have}")


def solve_scp(problem: ScheduleProblem, *, start=None, solver: str | None = None,
              tol: float = 1e-6, max_iter: int = 100, trust: float | None = None,
              raise_infeasible: bool = True) -> ScheduleResult:
    """Design a schedule by sequential convex programming (see the module docstring).

    Parameters
    ----------
    problem : ScheduleProblem
    start : array_like or {"auto", "ramp", "levels"}, optional
        Feasible starting schedule (with ``dwell > 1`` averaged onto blocks of ``dwell``
        revolutions), or how to make one: ``"ramp"``, :func:`initial_schedule`; ``"levels"``,
        the exact level optimum (:func:`solve_milp`, only without a dwell); ``"auto"``
        (default, also for None), the cheaper of the two by the true cost. Accepted steps
        never raise the true cost, so SCP then ends no worse than the level optimum.
    solver : str, optional
        cvxpy solver for the subproblems; default CLARABEL.
    tol : float
        Stop when the subproblem predicts a decrease below ``tol * cost`` (relative), or the
        trust region shrinks below 1e-4 rpm.
    max_iter : int
        Subproblem solves at most.
    trust : float, optional
        Initial trust-region half-width, rpm; default a quarter of the allowed speed span.
    raise_infeasible : bool
        Raise :class:`ScheduleInfeasibleError` (with ``closest`` and ``binding``) when the
        target is not reached at the horizon.

    Notes
    -----
    With ``dwell > 1`` the speed may change only at multiples of ``dwell`` revolutions (blocks),
    a restriction of the minimum-dwell set that keeps the subproblem convex; the MILP imposes the
    exact minimum dwell.
    """
    p = _check_problem(problem)
    tol = _number("tol", tol)
    if not tol > 0:
        raise ValidationError(f"tol = {tol!r} is not allowed: a relative tolerance > 0")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ValidationError(f"max_iter = {max_iter!r} is not allowed: an integer >= 1")
    solver = solver or _default_solver(p.norm)
    t0 = time.perf_counter()
    lo, hi = p.bounds
    span = hi - lo
    B = _blocks(p.horizon, p.dwell)
    counts = B.sum(axis=0)
    if start is None or isinstance(start, str):
        mode = "auto" if start is None else start
        if mode not in ("auto", "ramp", "levels"):
            raise ValidationError(f"start = {start!r} is not allowed: 'auto', 'ramp', "
                                  "'levels' or a schedule")
        if mode == "levels" and p.dwell > 1:
            raise ValidationError("start = 'levels' needs dwell = 1: the level optimum's "
                                  "switching times need not fit the SCP's dwell blocks")
        cands = [] if mode == "levels" else [initial_schedule(p)]
        if mode != "ramp" and p.dwell == 1:
            inside = [r for r in p.model.rpms if lo - 1e-9 <= r <= hi + 1e-9]
            if inside:
                try:
                    cands.append(solve_milp(p, raise_infeasible=False, time_limit=0.5).rpm)
                except ScheduleInfeasibleError:
                    if mode == "levels":
                        raise
            elif mode == "levels":
                raise ValidationError(f"start = 'levels': no identified speed lies inside "
                                      f"bounds {p.bounds}")
        s0 = min(cands, key=p.cost)
        theta = (B.T @ s0) / counts
    else:
        s = np.asarray(start, dtype=float)
        if s.shape != (p.horizon,):
            raise ValidationError(f"start has shape {s.shape}; ({p.horizon},) is required")
        theta = (B.T @ s) / counts
        bad = p.violations(B @ theta)
        if bad:
            raise ValidationError(f"start is not a feasible schedule: {'; '.join(bad)}")
    delta = 0.25 * span if trust is None else _number("trust", trust)
    if span == 0:
        rpm = B @ theta
        res = evaluate(p, rpm, method="scp", seconds=time.perf_counter() - t0)
        return _finish(res, raise_infeasible)
    rpm = B @ theta
    X = p.simulate(rpm)
    J = p.cost(rpm, X)
    band = p.final_band if p.end_in_band else None
    if band is not None and not band[0] - 1e-9 <= rpm[-1] <= band[1] + 1e-9:
        band = None  # the start cannot get there: design without it, report unreached
    sub = _SCPSubproblem(p, B, solver, 1.0 / max(J, 1e-300), band)
    history = [J]
    converged = False
    it = 0
    while it < max_iter:
        it += 1
        Gs = _sensitivity(p, rpm, X, B)
        e = p.errors(X)[1:]
        d, Jmodel = sub.solve(theta, Gs, e, delta)
        pred = J - Jmodel
        if pred <= tol * J:
            converged = True
            break
        theta_new = np.clip(theta + d, lo, hi)
        rpm_new = B @ theta_new
        X_new = p.simulate(rpm_new)
        J_new = p.cost(rpm_new, X_new)
        rho = (J - J_new) / pred
        step = float(np.abs(d).max())
        if rho > 1e-2 and J_new < J:
            theta, rpm, X, J = theta_new, rpm_new, X_new, J_new
            history.append(J)
            if rho > 0.75 and step > 0.9 * delta:
                delta = min(2.0 * delta, span)
            elif rho < 0.25:
                delta = 0.5 * delta
        else:
            delta = 0.25 * min(delta, step)
        if delta < 1e-4:
            converged = True
            break
    res = evaluate(p, rpm, method="scp", iterations=it, seconds=time.perf_counter() - t0,
                   converged=converged, history=history)
    return _finish(res, raise_infeasible)


def _check_problem(problem) -> ScheduleProblem:
    if not isinstance(problem, ScheduleProblem):
        raise ValidationError(f"problem is a {type(problem).__name__}; build a ScheduleProblem "
                              "with make_problem")
    return problem


# ----------------------------------------------------------------------------------------------
# method 2: mixed-integer program over the identified levels
# ----------------------------------------------------------------------------------------------

def solve_milp(problem: ScheduleProblem, *, levels=None, engine: str = "bnb",
               solver: str | None = None, time_limit: float = 120.0,
               raise_infeasible: bool = True) -> ScheduleResult:
    """Globally optimal piecewise-constant schedule over identified speed levels.

    Parameters
    ----------
    problem : ScheduleProblem
    levels : array_like, optional
        Speeds to choose from; each must be an identified speed of the model (P there is data,
        which is what makes the program exact). Default: the identified speeds inside the
        bounds.
    engine : {"bnb", "cvxpy"}
        ``"bnb"`` (default): exact branch and bound over the level tree (:func:`_level_bnb`),
        any norm. ``"cvxpy"``: the mixed-integer program of the module docstring through
        cvxpy (HIGHS for ``norm="l1"``; ``norm="sq"`` needs one of :data:`MIQP_SOLVERS`). Both
        are exact; the MILP's LP relaxation is weak (a fractional speed choice may split the bed
        over several speeds), so HiGHS needs minutes where the tree search needs seconds, and it
        serves as the independent check of the tree search on short horizons.
    solver : str, optional
        cvxpy solver for ``engine="cvxpy"``; default HIGHS (``norm="l1"``).
    time_limit : float
        Seconds the search may take; past it the best schedule found is returned with
        ``converged=False`` and a lower bound (``bound``).
    raise_infeasible : bool
        As in :func:`solve_scp`.

    Raises
    ------
    ValidationError
        Bad levels or engine, or ``norm="sq"`` with ``engine="cvxpy"`` and no MIQP solver.
    ScheduleInfeasibleError
        No level schedule satisfies the constraints (``binding="ramp"`` etc.), or the target is
        not reached (with ``raise_infeasible``).
    """
    if engine not in ("bnb", "cvxpy"):
        raise ValidationError(f"engine = {engine!r} is not allowed: 'bnb' or 'cvxpy'")
    tl = _number("time_limit", time_limit)
    if not tl > 0:
        raise ValidationError(f"time_limit = {time_limit!r} is not allowed: seconds > 0")
    if engine == "bnb":
        p = _check_problem(problem)
        lv = _levels(p, levels)
        t0 = time.perf_counter()
        rpm, bound, done, nodes = _level_bnb(p, lv, tl)
        res = evaluate(p, rpm, method="milp", iterations=nodes,
                       seconds=time.perf_counter() - t0, converged=done, bound=bound)
        return _finish(res, raise_infeasible)
    return _solve_milp_cvxpy(problem, levels, solver, tl, raise_infeasible)


def _solve_milp_cvxpy(problem, levels, solver, time_limit, raise_infeasible):
    import cvxpy as cp

    p = _check_problem(problem)
    lv = _levels(p, levels)
    have = cp.installed_solvers()
    if solver is None:
        if p.norm == "sq":
            cand = [s for s in MIQP_SOLVERS if s in have]
            if not cand:
                raise ValidationError("norm = 'sq' makes the level program a mixed-integer QP, "
                                      f"and none of cvxpy's installed solvers {have} solves one; "
                                      "use norm='l1' (an exact MILP with HIGHS) or install one "
                                      f"of {MIQP_SOLVERS}")
            solver = cand[0]
        else:
            solver = "HIGHS" if "HIGHS" in have else "SCIPY"
    if solver not in have:
        raise ValidationError(f"solver = {solver!r} is not installed; cvxpy has {have}")
    t0 = time.perf_counter()
    K, L = p.horizon, lv.size
    n, m = p.X0.shape
    Pl = np.stack([p.model.P(float(r), method=p.interpolation) for r in lv])
    # HiGHS mistreats tiny data: with entries of S0 below its 1e-7 feasibility tolerance it
    # declared even the LP relaxation of a plainly feasible program infeasible (seen with
    # scipy.optimize.linprog and cvxpy, HiGHS 1.16), and it drops matrix entries below 1e-9.
    # So entries of P below 1e-6 are zeroed (columns renormalised) and S0 is rounded to
    # multiples of 1e-6 (the rounding moved onto its largest entry): each a change below
    # n * 1e-6 / 2 (4.4e-5 for 88 cells) in total variation. The returned schedule is costed
    # on the exact model.
    Pl = np.where(Pl < _MILP_GRID, 0.0, Pl)
    Pl /= Pl.sum(axis=1, keepdims=True)
    X0 = np.round(p.X0 / _MILP_GRID) * _MILP_GRID
    top = np.argmax(X0, axis=0)
    X0[top, np.arange(m)] += 1.0 - X0.sum(axis=0)
    lo, hi = p.bounds
    # The first speed must be within ramp of the current one.
    if not np.any(np.abs(lv - p.from_rpm) <= p.max_ramp + 1e-9):
        raise ScheduleInfeasibleError(
            f"no level {list(lv)} rpm lies within max_ramp = {p.max_ramp:g} of from_rpm = "
            f"{p.from_rpm:g}", closest=None, binding="ramp")
    z = cp.Variable((K, L), boolean=True)
    V = [[cp.Variable((n, m), nonneg=True) for _ in range(L)] for _ in range(K)]
    cons = [cp.sum(z, axis=1) == 1]
    X = [X0]
    for k in range(K):
        for l in range(L):
            # Column sums at most z[k, l]: V = 0 unless level l is on, and then the sum below
            # makes it a copy of X_k. An inequality (with a 1e-6 slack), not an equality: with
            # sum_l z = 1 an equality repeats sum(X_k) = 1, which rounding leaves off by
            # ~1e-16, and HiGHS then called plainly feasible programs infeasible.
            cons.append(cp.sum(V[k][l], axis=0) <= (1.0 + 1e-6) * z[k, l] * np.ones(m))
        cons.append(sum(V[k]) == X[k])
        X.append(sum(Pl[l] @ V[k][l] for l in range(L)))
    w = z @ lv
    dw = cp.hstack([w[0] - p.from_rpm, w[1:] - w[:-1]]) if K > 1 else w - p.from_rpm
    if math.isfinite(p.max_ramp):
        cons.append(cp.abs(dw) <= p.max_ramp)
    if p.dwell > 1:
        prev = np.isclose(lv, p.from_rpm, atol=1e-9).astype(float)
        s = cp.Variable((K, L), nonneg=True)  # switch-on of level l at revolution k
        for k in range(K):
            before = prev if k == 0 else z[k - 1]
            cons.append(s[k] >= z[k] - before)
            end = min(k + p.dwell, K)
            cons.append(cp.sum(z[k:end], axis=0) >= (end - k) * s[k])
    terms = []
    for k in range(K):
        e = X[k + 1] @ p.combine - p.target.state
        terms.append(p.weights[k] * (cp.sum_squares(e) if p.norm == "sq" else cp.norm1(e)))
    pen = p.lam * (cp.sum_squares(dw) if p.norm == "sq" else cp.norm1(dw))
    if p.final_band is not None and p.end_in_band:
        cons += [w[K - 1] >= p.final_band[0] - 1e-9, w[K - 1] <= p.final_band[1] + 1e-9]
    if p.band_weight > 0:
        # Per level, a constant: the term is linear in z.
        out_l = p.band_distance(lv)
        step_band = p.band_weight * out_l
        pen = pen + p.weights @ (z @ step_band)
    prob = cp.Problem(cp.Minimize(sum(terms) + pen), cons)
    opts = {}
    if solver == "HIGHS":
        opts = {"time_limit": float(time_limit), "mip_rel_gap": 1e-6}
    elif solver == "SCIPY":
        opts = {"scipy_options": {"time_limit": float(time_limit), "mip_rel_gap": 1e-6}}
    try:
        prob.solve(solver=solver, **opts)
    except cp.error.SolverError as exc:
        raise ScheduleInfeasibleError(f"the level program failed in {solver}: {exc}",
                                      binding="solver") from None
    if (prob.status in ("infeasible", "infeasible_inaccurate") and p.final_band is not None
            and p.end_in_band):
        # No level schedule ends in the regime's band: as the tree search, design without it
        # and report the target unreached.
        return _solve_milp_cvxpy(replace(p, end_in_band=False), levels, solver, time_limit,
                                 raise_infeasible)
    if prob.status in ("infeasible", "infeasible_inaccurate"):
        raise ScheduleInfeasibleError(
            f"no schedule over the levels {list(lv)} rpm satisfies ramp {p.max_ramp:g}, bounds "
            f"{p.bounds} and dwell {p.dwell} over {K} revolutions", closest=None,
            binding="ramp" if p.dwell == 1 else "ramp+dwell")
    if z.value is None:
        raise ScheduleInfeasibleError(f"the level program ended {prob.status} in {solver} "
                                      "without a schedule", binding="solver")
    rpm = lv[np.argmax(z.value, axis=1)]
    bound = None
    stats = getattr(prob, "solver_stats", None)
    extra = getattr(stats, "extra_stats", None)
    if extra is not None:
        for attr in ("mip_dual_bound",):
            v = getattr(extra, attr, None)
            if v is None and isinstance(extra, dict):
                v = extra.get(attr)
            if v is not None:
                bound = float(v)
    converged = prob.status == "optimal"
    res = evaluate(p, rpm, method="milp-cvxpy", iterations=1,
                   seconds=time.perf_counter() - t0, converged=converged, bound=bound)
    return _finish(res, raise_infeasible)


def _level_bnb(p: ScheduleProblem, lv: np.ndarray, time_limit: float):
    """Exact branch and bound over level schedules; returns (rpm, lower bound, proved, nodes).

    The tree is searched breadth-first, one revolution per layer, with every open node's
    state propagated by one batched product per level. Two exact prunings:

    * by cost: costs are non-negative, so a node whose cost so far reaches the incumbent's
      cannot lead to a better schedule (incumbents come from holding the best node of each
      level to the horizon, every layer);
    * by dominance: the future cost depends on a node only through ``y = X c``, its level and
      its dwell count, and ``||P v||_1 <= ||v||_1`` for column-stochastic P and any v. Hence
      for the same level and dwell count and any continuation, the future costs of two nodes
      differ by at most ``C_k ||y_a - y_b||_1`` with ``C_k = sum_{j>k} w_j`` (``"l1"``) or
      ``2 sqrt(2) sum_{j>k} w_j`` (``"sq"``: ``|a^2 - b^2| <= |a - b| |a + b|`` and
      ``||e||_2 <= sqrt(2)`` for a difference of two distributions). Node b is dropped when
      ``cost_a + C_k ||y_a - y_b||_1 <= cost_b``.

    Past ``time_limit`` the incumbent is returned, with the smallest cost of an open node as
    the lower bound.
    """
    t0 = time.perf_counter()
    K, L = p.horizon, lv.size
    Pl = np.stack([p.model.P(float(r), method=p.interpolation) for r in lv])
    y0 = p.X0 @ p.combine
    s_star = p.target.state
    sq = p.norm == "sq"
    tail = np.concatenate([np.cumsum(p.weights[::-1])[::-1][1:], [0.0]])  # sum_{j>k} w_j
    C = tail * (2.0 * math.sqrt(2.0) if sq else 1.0)
    d = p.dwell
    allowed = np.abs(lv[:, None] - lv[None, :]) <= p.max_ramp + 1e-9  # [from, to]
    first_ok = np.abs(lv - p.from_rpm) <= p.max_ramp + 1e-9
    start_level = np.flatnonzero(np.isclose(lv, p.from_rpm, rtol=0, atol=1e-9))
    if not first_ok.any():
        raise ScheduleInfeasibleError(
            f"no level {list(lv)} rpm lies within max_ramp = {p.max_ramp:g} of from_rpm = "
            f"{p.from_rpm:g}", closest=None, binding="ramp")

    def err(Y):  # per-node error norm, Y (N, n)
        E = Y - s_star
        return (E * E).sum(axis=1) if sq else np.abs(E).sum(axis=1)

    def pen(dw):
        return p.lam * (dw * dw if sq else np.abs(dw))

    out_l = p.band_distance(lv)
    step_band = p.band_weight * out_l  # per level, per revolution

    def hold_cost(y, lev, k):  # cost of holding level lev from layer k (k revolutions done)
        total, yy = 0.0, y
        for j in range(k, K):
            yy = Pl[lev] @ yy
            total += p.weights[j] * (float(err(yy[None])[0]) + step_band[lev])
        return total

    band_ok = np.ones(L, bool)
    if p.final_band is not None and p.end_in_band:
        band_ok = (lv >= p.final_band[0] - 1e-9) & (lv <= p.final_band[1] + 1e-9)
    # layer 0: the children of the root
    best_cost, best_path = math.inf, None
    lev = np.flatnonzero(first_ok)
    Y = np.stack([Pl[l] @ y0 for l in lev])
    run = np.where(np.isin(lev, start_level), d, 1)
    cost = p.weights[0] * (err(Y) + step_band[lev]) + pen(lv[lev] - p.from_rpm)
    parents = [np.full(lev.size, -1)]
    levels_of = [lev]
    nodes = lev.size
    k = 1
    lower = 0.0
    proved = True
    while True:
        # incumbents: hold the cheapest node of each level to the horizon
        for l in np.unique(lev):
            if not band_ok[l]:
                continue  # a schedule must end in the regime's band
            idx = np.flatnonzero(lev == l)
            i = idx[np.argmin(cost[idx])]
            c = cost[i] + hold_cost(Y[i], l, k)
            if c < best_cost:
                best_cost = c
                best_path = (k - 1, i)
        keep = cost < best_cost
        if k < K:
            keep &= _undominated(Y, cost, lev, run, C[k - 1], keep)
        idx = np.flatnonzero(keep)
        if k == K or idx.size == 0:
            break
        if time.perf_counter() - t0 > time_limit:
            lower = float(cost[idx].min()) if idx.size else best_cost
            proved = False
            break
        Y, cost, lev, run = Y[idx], cost[idx], lev[idx], run[idx]
        kept_index = idx
        newY, newc, newl, newr, newp = [], [], [], [], []
        for l2 in range(L):
            ok = allowed[lev, l2] & ((lev == l2) | (run >= d))
            sel = np.flatnonzero(ok)
            if sel.size == 0:
                continue
            Yc = Y[sel] @ Pl[l2].T
            c = (cost[sel] + p.weights[k] * (err(Yc) + step_band[l2])
                 + pen(lv[l2] - lv[lev[sel]]))
            newY.append(Yc)
            newc.append(c)
            newl.append(np.full(sel.size, l2))
            newr.append(np.where(lev[sel] == l2, np.minimum(run[sel] + 1, d), 1))
            newp.append(kept_index[sel])
        Y = np.concatenate(newY)
        cost = np.concatenate(newc)
        lev = np.concatenate(newl)
        run = np.concatenate(newr)
        parents.append(np.concatenate(newp))
        levels_of.append(lev)
        nodes += lev.size
        k += 1
    if best_path is None:
        if p.final_band is None or not p.end_in_band:  # pragma: no cover - never empty
            raise ScheduleInfeasibleError("no level schedule found", binding="ramp")
        # No schedule ends in the regime's band: search without it, report unreached.
        return _level_bnb(replace(p, end_in_band=False), lv, time_limit)
    # rebuild: path to the incumbent's node, then hold its level
    layer, i = best_path
    seq = []
    while layer >= 0:
        seq.append(levels_of[layer][i])
        i = parents[layer][i]
        layer -= 1
    seq = seq[::-1]
    seq += [seq[-1]] * (K - len(seq))
    if proved:
        lower = best_cost
    return lv[np.asarray(seq)], min(lower, best_cost), proved, nodes


def _undominated(Y, cost, lev, run, Ck, mask) -> np.ndarray:
    """Nodes not dominated by a cheaper node of the same level and dwell count."""
    out = mask.copy()
    keys = lev * 100003 + run
    for key in np.unique(keys[mask]):
        idx = np.flatnonzero((keys == key) & mask)
        if idx.size < 2:
            continue
        idx = idx[np.argsort(cost[idx], kind="stable")]
        kept = [idx[0]]
        for b in idx[1:]:
            KY = Y[kept]
            dist = np.abs(KY - Y[b]).sum(axis=1)
            if np.any(cost[kept] + Ck * dist <= cost[b]):
                out[b] = False
            else:
                kept.append(b)
    return out


def _levels(p: ScheduleProblem, levels) -> np.ndarray:
    ident = np.asarray(p.model.rpms, dtype=float)
    lo, hi = p.bounds
    if levels is None:
        lv = ident[(ident >= lo - 1e-9) & (ident <= hi + 1e-9)]
    else:
        lv = np.unique(np.asarray(levels, dtype=float).ravel())
        for r in lv:
            if not np.any(np.isclose(ident, r, rtol=0, atol=1e-9)):
                raise ValidationError(f"levels: {r:g} rpm is not an identified speed "
                                      f"({list(ident)}); the level program is exact only on "
                                      "identified speeds")
            if not lo - 1e-9 <= r <= hi + 1e-9:
                raise ValidationError(f"levels: {r:g} rpm lies outside bounds {p.bounds}")
    if lv.size == 0:
        raise ValidationError(f"no identified speed lies inside bounds {p.bounds}")
    return lv


# ----------------------------------------------------------------------------------------------
# reaching the target: diagnosis of infeasible targets
# ----------------------------------------------------------------------------------------------

def _finish(res: ScheduleResult, raise_infeasible: bool) -> ScheduleResult:
    if res.reached or not raise_infeasible:
        return res
    p = res.problem
    binding, note = diagnose(p, "milp" if res.method.startswith("milp") else "scp")
    k = int(np.argmin(res.distance))
    raise ScheduleInfeasibleError(
        f"{p.target.description} is not reached within {p.horizon} revolutions "
        f"(method {res.method}): the closest predicted state is {res.distance[k]:.3g} from it "
        f"(TV) after revolution {k}, tolerance {p.target.tolerance:g}; binding constraint: "
        f"{binding} ({note})", closest=res, binding=binding)


def diagnose(problem: ScheduleProblem, method: str = "scp", levels=None) -> tuple[str, str]:
    """Which constraint keeps the target out of reach, by relaxing each one in turn.

    Re-solves with ``method`` (SCP, or the exact level search for ``"milp"``) with, one at a
    time: no ramp limit, the full identified speed range, no minimum dwell, and three times
    the horizon. ``binding`` lists, comma-separated, each constraint whose relaxation alone
    reaches the target. If none does alone, all are relaxed together: ``binding`` is then their
    names joined by ``+`` if that reaches it, else ``"target"`` (no schedule within the
    identified range reaches it: e.g. a distribution that no identified speed holds).

    Returns
    -------
    (binding, note) : (str, str)
    """
    p = problem
    rlo, rhi = (float(x) for x in p.model.rpm_range)
    relax = {}
    if math.isfinite(p.max_ramp):
        relax["ramp"] = {"max_ramp": math.inf}
    if p.bounds != (rlo, rhi):
        relax["bounds"] = {"bounds": (rlo, rhi)}
    if p.dwell > 1:
        relax["dwell"] = {"dwell": 1}
    relax["horizon"] = {"horizon": min(3 * p.horizon, 10000)}

    def attempt(q):
        try:
            if method == "milp":
                lv = None if levels is None or "bounds" in relax else levels
                return solve_milp(q, levels=lv, raise_infeasible=False, time_limit=30.0)
            return solve_scp(q, raise_infeasible=False, max_iter=30)
        except ScheduleInfeasibleError:
            return None

    found, names = [], []
    for name, ch in relax.items():
        r = attempt(p.relaxed(**ch))
        if r is not None and r.reached:
            names.append(name)
            found.append(f"relaxing {name} alone reaches it at revolution {r.reached_at}")
    if found:
        return ",".join(names), "; ".join(found)
    allch = {}
    for ch in relax.values():
        allch.update(ch)
    r = attempt(p.relaxed(**allch))
    if r is not None and r.reached:
        return ("+".join(relax), f"only relaxing {', '.join(relax)} together reaches it, at "
                f"revolution {r.reached_at}")
    closest = "none found" if r is None else f"{r.distance.min():.3g}"
    return "target", (f"even with {', '.join(relax)} relaxed the closest state is {closest} "
                      "away: no schedule in the identified range holds it")


# ----------------------------------------------------------------------------------------------
# one call
# ----------------------------------------------------------------------------------------------

def design_schedule(model: SpeedScheduledModel, target: Target, *, from_rpm, horizon: int,
                    max_ramp=None, method: str = "scp", **kwargs) -> ScheduleResult:
    """Build the problem and solve it: ``make_problem`` + ``solve_scp`` / ``solve_milp``.

    Keyword arguments go to :func:`make_problem` (S0, bounds, dwell, lam, weights, norm,
    interpolation, band_weight) or to the solver (everything else).
    """
    if method not in METHODS:
        raise ValidationError(f"method = {method!r} is not allowed: one of {METHODS}")
    pk = {k: kwargs.pop(k) for k in ("S0", "bounds", "dwell", "lam", "weights", "norm",
                                     "interpolation", "band_weight") if k in kwargs}
    p = make_problem(model, target, from_rpm=from_rpm, horizon=horizon, max_ramp=max_ramp,
                     **pk)
    return solve_scp(p, **kwargs) if method == "scp" else solve_milp(p, **kwargs)


# ----------------------------------------------------------------------------------------------
# a synthetic surrogate for tests, demos and benchmarks
# ----------------------------------------------------------------------------------------------

def synthetic_surrogate(rpms=(40.0, 80.0, 120.0, 160.0, 200.0, 240.0), *, seed: int = 0,
                        diameter: float = 0.1) -> SpeedScheduledModel:
    """A drum-like surrogate on the paper's 88-cell grid, for tests and benchmarks only.

    Not physics: per revolution, particles circulate about the centroid of a bed whose free
    surface tilts up with speed (angle 25 deg at rest to 60 deg at 230 rpm) and whose edge
    blurs with speed (particles thrown into the free space), by an angle per revolution that
    grows with speed, then spread by a Gaussian (narrower at speed: the circulation dominates),
    plus a fixed 2 % random component; the CDI then rises with speed, as in the paper. At 230
    rpm and above the bed turns with the drum (centrifuging: P close to the identity). The matrices
    drift smoothly with speed, are rotation-like (complex eigenvalues, CDI > 0) and ergodic on
    the bed.
    """
    from drumctl.cells import CellGrid

    grid = CellGrid.paper(diameter)
    xy = np.asarray(grid.centres, dtype=float)[:, :2] / (0.5 * diameter)
    n = xy.shape[0]
    rng = np.random.default_rng(seed)
    noise = rng.random((n, n))
    Ps = []
    for rpm in rpms:
        s = min(float(rpm) / 230.0, 1.0)
        beta = math.radians(25.0 + 35.0 * s)
        normal = np.array([-math.sin(beta), math.cos(beta)])
        width = 0.06 + 0.25 * s * s
        depth = -(xy @ normal) - 0.27
        bed = 1.0 / (1.0 + np.exp(-depth / width))
        c = (bed @ xy) / bed.sum()
        phi = 2.0 * math.pi * (0.05 + 0.4 * s)
        rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        q = c + (xy - c) @ rot.T
        sig = 0.35 - 0.15 * s
        d2 = ((xy[:, None, :] - q[None, :, :]) ** 2).sum(axis=2)  # [to, from]
        K = np.exp(-0.5 * d2 / sig**2) * bed[:, None]
        K /= K.sum(axis=0, keepdims=True)
        N = noise * bed[:, None]
        N /= N.sum(axis=0, keepdims=True)
        P = 0.98 * K + 0.02 * N
        if rpm >= 230.0:
            P = 0.995 * np.eye(n) + 0.005 * P
        Ps.append(P / P.sum(axis=0, keepdims=True))
    # the synthetic bed is built to change regime at the paper's speeds, so it is labelled so
    from drumctl.analysis import PAPER_REGIME_RPM

    labels = [next(name for name, lo, hi in PAPER_REGIME_RPM if lo <= r < hi) for r in rpms]
    return SpeedScheduledModel.from_matrices(np.asarray(rpms, dtype=float), np.stack(Ps),
                                             grid=grid, regimes=labels)
