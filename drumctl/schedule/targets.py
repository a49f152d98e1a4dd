"""What a schedule steers to: a flow regime, a distribution, or a mixed tagged subset."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drumctl.analysis import cdi
from drumctl.errors import ValidationError, is_number
from drumctl.regimes import REGIMES
from drumctl.stochastic import check_distribution, tv_distance
from drumctl.surrogate import SpeedScheduledModel

TARGET_KINDS = ("regime", "distribution", "mixing")
"""The kinds of :class:`Target`."""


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
        Whole-bed distribution at the start (mixing); default: the bed observed at the current
        speed (:func:`steady_bed`).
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
        """One line saying what the target is."""
        if self.kind == "regime":
            return (f"regime {self.regime} (the bed observed at {self.rpm:g} rpm; identified at "
                    f"{self.rpm_band[0]:g}-{self.rpm_band[1]:g} rpm, CDI "
                    f"{self.cdi_band[0]:.3g}-{self.cdi_band[1]:.3g})")
        if self.kind == "mixing":
            return "mixed tagged subset (tagged fraction uniform over the occupied cells)"
        return "given distribution"


def _check_tolerance(tolerance) -> float:
    if not is_number(tolerance):
        raise ValidationError(f"tolerance = {tolerance!r} is not allowed: a number in (0, 1)")
    t = float(tolerance)
    if not (0.0 < t < 1.0):
        raise ValidationError(f"tolerance = {tolerance!r} is not allowed: a total-variation "
                              "distance in (0, 1) is required")
    return t


def regime_label(model: SpeedScheduledModel, rpm: float, classifier=None, method=None) -> str:
    """The regime at ``rpm``: observed in the bed at the nearest identified speed
    (:meth:`SpeedScheduledModel.regime`), or from a calibrated classifier when given.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    rpm : float
        Drum speed, rpm.
    classifier : RegimeClassifier, optional
        Labels from the speed and the CDI of ``P(rpm)`` instead of the observed regimes.
    method : str, optional
        Interpolation rule for the CDI (default: the model's).
    """
    if classifier is None:
        return model.regime(rpm)
    c = cdi(model.P(float(rpm), method=method, clamp=True))
    return classifier.classify(rpm, c, scene=model.scene).label


def bed_regime(model: SpeedScheduledModel, S) -> str:
    """The regime a bed looks like: the one observed at the identified speed whose steady bed
    is nearest ``S`` (TV over the cells).

    What the surrogate can say of the bed itself, not of its speed: a bed being lifted into
    the ring at a centrifuging speed still looks like a cataracting one, and is labelled so.
    The surrogate's state is where the particles are, not how they move, so a ring that has
    formed but still slips reads as the ring.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    S : array_like, shape (n,)
        The whole bed's distribution over the cells.
    """
    S = check_distribution(S, model.n_cells, "S")
    beds = np.stack([model.steady_bed(float(w)) for w in model.rpms])
    return model.regimes[int(np.argmin(tv_distance(beds, np.broadcast_to(S, beds.shape), axis=1)))]


def speed_labels(model: SpeedScheduledModel, *, classifier=None) -> list[tuple[float, str, float]]:
    """``(rpm, regime, CDI)`` of every identified speed of ``model``.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    classifier : RegimeClassifier, optional
        See :func:`regime_label`.
    """
    return [(float(r), regime_label(model, float(r), classifier), float(cdi(P)))
            for r, P in zip(model.rpms, model.P_stack)]


def regime_target(model: SpeedScheduledModel, regime: str, *, classifier=None,
                  tolerance: float = 0.05) -> Target:
    """Target a flow regime as identified in ``model``.

    The identified speeds are labelled by the regime observed in the bed there
    (``model.regimes``; ``classifier.classify(rpm, cdi)`` instead when a calibrated
    :class:`~drumctl.regimes.RegimeClassifier` is given); the representative speed is the
    labelled speed nearest the middle of the labelled ones (the lower on a tie), and the target
    state is the bed observed there (:func:`steady_bed`).

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    regime : str
        One of :data:`drumctl.regimes.REGIMES`.
    classifier : RegimeClassifier, optional
        See :func:`regime_label`.
    tolerance : float
        Total-variation distance that counts as reached, in (0, 1).

    Raises
    ------
    ValidationError
        If ``regime`` is not a regime name, or no identified speed carries that label.
    """
    check_model(model)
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
    return Target("regime", steady_bed(model, rep), tol, regime=regime, rpm=rep,
                  rpm_band=(float(rs.min()), float(rs.max())),
                  cdi_band=(float(cs.min()), float(cs.max())),
                  labels=tuple((r, lab) for r, lab, _ in labels), classifier=classifier)


def speeds_avoiding(model: SpeedScheduledModel, regimes, from_rpm: float, *,
                    classifier=None) -> tuple[float, float]:
    """The widest speed interval around ``from_rpm`` whose every speed is labelled outside
    ``regimes``: the path constraint of a schedule that must not pass through them.

    A speed carries the label of its nearest identified speed (ties: the lower,
    :func:`regime_label`), so the interval runs between the midpoints of the identified speeds
    where the label changes to an avoided one.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    regimes : sequence of str
        Regime names to keep out of (:data:`drumctl.regimes.REGIMES`).
    from_rpm : float
        The drum's current speed, rpm.
    classifier : RegimeClassifier, optional
        See :func:`regime_label`.

    Raises
    ------
    ValidationError
        On an unknown regime name, or when ``from_rpm`` itself is labelled an avoided regime.
    """
    avoid = tuple(regimes)
    for name in avoid:
        if name not in REGIMES:
            raise ValidationError(f"avoid = {name!r} is not allowed: one of {', '.join(REGIMES)}")
    r = model.rpms
    ok = np.array([regime_label(model, float(w), classifier) not in avoid for w in r])
    start = int(np.argmin(np.abs(r - float(from_rpm))))
    if not ok[start]:
        raise ValidationError(f"from_rpm = {from_rpm:g} is labelled "
                              f"{regime_label(model, float(r[start]), classifier)}, a regime the "
                              f"schedule must avoid ({', '.join(avoid)})")
    i = j = start
    while i > 0 and ok[i - 1]:
        i -= 1
    while j < r.size - 1 and ok[j + 1]:
        j += 1
    # the midpoint below belongs to the lower (avoided) speed, the one above to the allowed one
    lo = float(r[0]) if i == 0 else float(np.nextafter(0.5 * (r[i - 1] + r[i]), np.inf))
    hi = float(r[-1]) if j == r.size - 1 else float(0.5 * (r[j] + r[j + 1]))
    return lo, hi


def steady_bed(model: SpeedScheduledModel, rpm: float, method: str | None = None, *,
               clamp: bool = False) -> np.ndarray:
    """The bed turning steadily at ``rpm`` (:meth:`SpeedScheduledModel.steady_bed`): the
    share of particles per cell observed in the identification runs, or the stationary
    distribution of ``P(rpm)`` for a model without counts.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    rpm : float
        Drum speed, rpm (within the identified range).
    method : str, optional
        Interpolation rule of the stationary distribution (models without counts).
    clamp : bool
        Outside the identified range use the nearest end instead of raising.
    """
    return model.steady_bed(rpm, method=method, clamp=clamp)


def distribution_target(model: SpeedScheduledModel, S, *, tolerance: float = 0.05) -> Target:
    """Target a given distribution ``S`` (n,) of the bed over the cells.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    S : array_like, shape (n,)
        The distribution.
    tolerance : float
        Total-variation distance that counts as reached, in (0, 1).
    """
    check_model(model)
    S = check_distribution(S, model.n_cells, "target")
    if S.ndim != 1:
        raise ValidationError(f"target has shape {S.shape}; one distribution ({model.n_cells},) "
                              "is required")
    return Target("distribution", S.copy(), _check_tolerance(tolerance))


def mixing_target(model: SpeedScheduledModel, *, bed=None, tolerance: float = 0.05) -> Target:
    """Target a well-mixed tagged subset (the problem's ``S0`` is the tagged distribution).

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    bed : array_like, shape (n,), optional
        The whole bed's distribution at the start; default: the bed observed at the current
        speed (:func:`steady_bed`).
    tolerance : float
        Total-variation distance that counts as reached, in (0, 1).
    """
    check_model(model)
    if bed is not None:
        bed = check_distribution(bed, model.n_cells, "bed")
        if bed.ndim != 1:
            raise ValidationError(f"bed has shape {bed.shape}; ({model.n_cells},) is required")
    return Target("mixing", np.zeros(model.n_cells), _check_tolerance(tolerance), bed=bed)


def check_model(model) -> None:
    """Raise a ValidationError unless ``model`` is a SpeedScheduledModel.

    Parameters
    ----------
    model : object
        What the caller gave.
    """
    if not isinstance(model, SpeedScheduledModel):
        raise ValidationError(f"model is a {type(model).__name__}; a SpeedScheduledModel is "
                              "required")
