"""Flow regimes: their names, the paper's speed table, the rule that labels a bed, and a
classifier calibrated on a speed sweep.

Regime labels are read from the bed wherever the DEM was run: :mod:`drumctl.kinematics`
measures it, and :func:`classify` turns the measures into a label (thresholds are ours, stated
in :data:`THRESHOLDS`; the regime names are the paper's):

1. centrifuging: co-rotating fraction >= 0.85 (the bed is a ring turning with the wall);
2. cataracting: free-flight fraction >= 0.03 (a visible curtain of airborne particles);
3. cascading: surface curvature >= 0.5 particle diameters RMS off a straight line;
4. rolling: otherwise (a flat, inclined surface avalanching continuously).

The paper's regime table (:data:`PAPER_REGIME_RPM`, :func:`regime_bands`) is a reference for
figures, never a label of data.

For speeds nobody ran, :class:`RegimeClassifier` predicts labels: it takes a sweep of operating
points ``(rpm, CDI, label)`` whose labels were observed (the kinematic labels of a sweep), and
learns

* the Froude-number edges between consecutive regimes (a one-dimensional decision stump per pair
  of neighbouring regimes, so a mislabelled point costs one error instead of moving an edge to
  it), and
* the CDI band seen in each regime.

A point is labelled by its Froude number; its CDI then confirms the label or, when it lies in
the band of the neighbouring regime across the nearest edge and not in its own, moves the point
across that edge (the CDI collapse at the onset of centrifuging is such a case).

Where the classifier is trusted
-------------------------------
Only inside the Froude range the sweep covered and for drums like the sweep's (fill level,
particle size and friction move the edges, and the Froude number accounts only for drum radius
and speed). An edge is known to within half the gap between the two sweep points that bracket
it (``edge_uncertainty_rpm``). Outside the calibrated range the classifier answers ``"unknown"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drumctl.errors import ValidationError
from drumctl.scene import GRAVITY, Scene
from drumctl.units import rpm_to_rad_s

REGIMES = ("rolling", "cascading", "cataracting", "centrifuging")
"""The flow regimes in order of increasing drum speed."""

PAPER_REGIME_RPM = (("rolling", 0.0, 120.0), ("cascading", 120.0, 180.0),
                    ("cataracting", 180.0, 230.0), ("centrifuging", 230.0, math.inf))
"""The paper's regime table for its drum (D = 100 mm, 2000 particles of 3 mm, 35 % fill), rpm."""

THRESHOLDS = {"co_rotating": 0.85, "free_flight": 0.03, "curvature_diameters": 0.5,
              "co_rotation_tolerance": 0.1, "contact_factor": 1.05}
"""Thresholds of the kinematic labeller (see the module docstring and :mod:`drumctl.kinematics`:
a particle co-rotates within ``co_rotation_tolerance`` of the wall speed, and touches a
neighbour closer than ``contact_factor`` times the sum of their radii)."""


def classify(co_rotating: float, free_flight: float, curvature: float) -> str:
    """The regime from the three kinematic measures (rules in the module docstring).

    Parameters
    ----------
    co_rotating : float
        Fraction of particles turning with the drum as a rigid body.
    free_flight : float
        Fraction of particles touching nothing.
    curvature : float
        RMS deviation of the free surface from a straight line, in particle diameters (NaN
        where no surface was found).
    """
    if co_rotating >= THRESHOLDS["co_rotating"]:
        return "centrifuging"
    if free_flight >= THRESHOLDS["free_flight"]:
        return "cataracting"
    if np.isfinite(curvature) and curvature >= THRESHOLDS["curvature_diameters"]:
        return "cascading"
    return "rolling"


def regime_bands(scene=None) -> list[tuple[str, float, float]]:
    """The paper's regime table in rpm, scaled to a drum by its critical speed.

    The paper gives rolling < 120 <= cascading < 180 <= cataracting < 230 <= centrifuging rpm
    for its drum. Other drums get the same bands at the same Froude numbers
    (rpm scaled by ``scene.critical_rpm / paper.critical_rpm``, i.e. by ``1/sqrt(D)``). This
    ignores fill level, particle size and friction, which also move the boundaries.

    Parameters
    ----------
    scene : Scene, optional
        The drum (default: the paper's).
    """
    scale = 1.0 if scene is None else scene.critical_rpm / Scene.paper().critical_rpm
    return [(name, lo * scale, hi * scale) for name, lo, hi in PAPER_REGIME_RPM]


def paper_regime(rpm: float) -> str:
    """The regime the paper's table gives for its drum at ``rpm`` (a reference, not a label
    of data).

    Parameters
    ----------
    rpm : float
        Drum speed, rpm (>= 0).
    """
    return next(name for name, lo, hi in PAPER_REGIME_RPM if lo <= rpm < hi)


def observed_bands(rpm, labels) -> list[tuple[str, float, float]]:
    """Speed bands of observed regime labels: each speed's label holds from midway to its lower
    neighbour to midway to its upper one (runs of one label merge; ``"unknown"`` is left out).

    Parameters
    ----------
    rpm : array_like, shape (m,)
        Speeds, any order.
    labels : sequence of str, shape (m,)
        The regime observed at each speed.
    """
    x = np.asarray(rpm, dtype=float)
    order = np.argsort(x)
    x = x[order]
    labs = [str(labels[i]) for i in order]
    mids = 0.5 * (x[1:] + x[:-1])
    edges = np.concatenate([[x[0] - (mids[0] - x[0]) if x.size > 1 else x[0] - 1.0], mids,
                            [x[-1] + (x[-1] - mids[-1]) if x.size > 1 else x[-1] + 1.0]])
    bands: list[tuple[str, float, float]] = []
    for k, lab in enumerate(labs):
        lo, hi = max(0.0, float(edges[k])), float(edges[k + 1])
        if bands and bands[-1][0] == lab:
            bands[-1] = (lab, bands[-1][1], hi)
        else:
            bands.append((lab, lo, hi))
    return [b for b in bands if b[0] != "unknown"]


def check_labels(labels, k: int) -> tuple:
    """Regime labels, one per speed, each a name of :data:`REGIMES` or ``"unknown"``.

    Parameters
    ----------
    labels : sequence of str or None
        The labels (None: all ``"unknown"``).
    k : int
        The number of speeds.
    """
    if labels is None:
        return ("unknown",) * k
    labels = tuple(str(x) for x in labels)
    if len(labels) != k:
        raise ValidationError(f"regimes has {len(labels)} labels; one per speed ({k}) is "
                              "required")
    bad = [x for x in labels if x not in REGIMES + ("unknown",)]
    if bad:
        raise ValidationError(f"regimes: {bad[0]!r} is not allowed: one of "
                              f"{', '.join(REGIMES)} or 'unknown'")
    return labels


def froude(rpm, radius: float) -> np.ndarray:
    """Froude number ``w^2 R / g`` of drum speed(s) ``rpm`` for a drum of ``radius`` m.

    Parameters
    ----------
    rpm : float or array_like
        Drum speed(s), rpm.
    radius : float
        Drum radius, m.
    """
    w = rpm_to_rad_s(np.asarray(rpm, dtype=float))
    return w * w * radius / GRAVITY


@dataclass(frozen=True)
class RegimeCall:
    """The label of one operating point.

    Attributes
    ----------
    label : str
        One of :data:`REGIMES` or ``"unknown"``.
    trusted : bool
        False outside the calibrated range or when the CDI fits no calibrated band.
    reason : str
    """

    label: str
    trusted: bool
    reason: str


@dataclass(frozen=True)
class RegimeClassifier:
    """Regime labels from Froude number and CDI, calibrated on a sweep.

    Build it with :meth:`calibrate`. Attributes are plain tuples so the object is hashable.

    Attributes
    ----------
    labels : tuple of str
        Regimes seen in the sweep, in order of increasing speed.
    edges : tuple of float
        Froude numbers between ``labels[i]`` and ``labels[i+1]``.
    edge_uncertainty_rpm : tuple of float
        Half the gap (rpm) between the sweep points bracketing each edge.
    cdi_bands : tuple of (str, float, float)
        ``(label, min CDI, max CDI)`` observed per regime.
    froude_range : (float, float)
        Froude numbers covered by the sweep: the trusted range.
    radius : float
        Drum radius (m) the Froude numbers refer to.
    errors : int
        Sweep points the fitted edges misclassify.
    """

    labels: tuple
    edges: tuple
    edge_uncertainty_rpm: tuple
    cdi_bands: tuple
    froude_range: tuple
    radius: float
    errors: int

    @classmethod
    def calibrate(cls, sweep, *, radius: float | None = None, scene=None) -> RegimeClassifier:
        """Fit the classifier to labelled sweep points.

        Parameters
        ----------
        sweep : sequence of (rpm, cdi, label)
            At least two points; labels from :data:`REGIMES`. Regimes must
            follow each other in the usual order with speed (rolling, cascading, cataracting,
            centrifuging); regimes missing from the sweep are simply not predicted.
        radius : float, optional
            Drum radius, m. Default: ``scene.drum.radius``, else the paper's drum.
        scene : Scene, optional

        Raises
        ------
        ValidationError
            On malformed points, unknown labels or a sweep with fewer than two points.
        """
        if radius is None:
            radius = (scene or Scene.paper()).drum.radius
        radius = float(radius)
        if not math.isfinite(radius) or radius <= 0:
            raise ValidationError(f"radius = {radius!r} is not allowed: a drum radius > 0 (m)")
        try:
            pts = [(float(r), float(c), str(lab)) for r, c, lab in sweep]
        except (TypeError, ValueError):
            raise ValidationError("sweep is not allowed: a sequence of (rpm, cdi, label) "
                                  "points is required") from None
        if len(pts) < 2:
            raise ValidationError(f"sweep has {len(pts)} point(s); at least 2 are required")
        for r, c, lab in pts:
            if not (math.isfinite(r) and r >= 0 and math.isfinite(c) and c >= 0):
                raise ValidationError(f"sweep point ({r}, {c}, {lab!r}): rpm and CDI must be "
                                      "finite numbers >= 0")
            if lab not in REGIMES:
                raise ValidationError(f"sweep label {lab!r} is not allowed: one of {REGIMES}")
        pts.sort(key=lambda p: p[0])
        rpm = np.array([p[0] for p in pts])
        cdis = np.array([p[1] for p in pts])
        rank = np.array([REGIMES.index(p[2]) for p in pts])
        fr = froude(rpm, radius)
        present = sorted(set(rank.tolist()))
        labels = tuple(REGIMES[i] for i in present)
        edges, unc = [], []
        errors = 0
        for a, b in zip(present[:-1], present[1:]):
            # Points of the two neighbouring regimes only; stump between them minimising errors.
            sel = (rank == a) | (rank == b)
            f, y = fr[sel], rank[sel] == b
            cands = np.concatenate([[f[0] - 1.0], 0.5 * (f[1:] + f[:-1]), [f[-1] + 1.0]])
            errs = [int(np.sum((f >= t) != y)) for t in cands]
            best = int(np.argmin(errs))
            errors += errs[best]
            t = float(np.clip(cands[best], f[0], f[-1]))
            edges.append(t)
            lo = rpm[sel][f < t]
            hi = rpm[sel][f >= t]
            unc.append(float(0.5 * (hi.min() - lo.max())) if lo.size and hi.size else math.inf)
        if np.any(np.diff(edges) <= 0):
            raise ValidationError(
                "the calibration sweep does not order the regimes by speed (rolling < cascading "
                "< cataracting < centrifuging); fitted Froude edges "
                f"{', '.join(f'{e:.3g}' for e in edges)} between {', '.join(labels)}: check the "
                "labels of the sweep points")
        bands = tuple((REGIMES[i], float(cdis[rank == i].min()), float(cdis[rank == i].max()))
                      for i in present)
        return cls(labels, tuple(edges), tuple(unc), bands, (float(fr[0]), float(fr[-1])),
                   radius, errors)

    def band(self, label: str) -> tuple[float, float]:
        """Calibrated CDI band ``(lo, hi)`` of a regime.

        Parameters
        ----------
        label : str
            A regime of the calibration sweep.
        """
        for lab, lo, hi in self.cdi_bands:
            if lab == label:
                return lo, hi
        raise ValidationError(f"regime {label!r} is not in the calibration sweep; it has "
                              f"{self.labels}")

    def trusted(self, rpm) -> bool:
        """Whether ``rpm`` lies inside the calibrated Froude range.

        Parameters
        ----------
        rpm : float
            Drum speed, rpm.
        """
        f = float(froude(rpm, self.radius))
        lo, hi = self.froude_range
        return lo <= f <= hi

    def classify(self, rpm, cdi=None, *, scene=None) -> RegimeCall:
        """Label one operating point.

        Parameters
        ----------
        rpm : float
            Drum speed, rpm (>= 0).
        cdi : float, optional
            Collective dynamics index of P at that speed; confirms or moves the speed label.
        scene : Scene, optional
            Unused; accepted so that callers can pass the drum they classify.
        """
        r = float(rpm)
        if not math.isfinite(r) or r < 0:
            raise ValidationError(f"rpm = {rpm!r} is not allowed: a finite speed >= 0")
        if cdi is not None and (not math.isfinite(float(cdi)) or float(cdi) < 0):
            raise ValidationError(f"cdi = {cdi!r} is not allowed: a finite number >= 0")
        if not self.trusted(r):
            return RegimeCall("unknown", False, f"{r:g} rpm lies outside the calibrated range "
                              f"(Froude {self.froude_range[0]:.3g}-{self.froude_range[1]:.3g})")
        f = float(froude(r, self.radius))
        i = int(np.searchsorted(np.asarray(self.edges), f, side="right"))
        label = self.labels[i]
        reason = f"Froude {f:.3g} -> {label}"
        if cdi is None:
            return RegimeCall(label, True, reason)
        c = float(cdi)
        lo, hi = self.band(label)
        if lo <= c <= hi:
            return RegimeCall(label, True, reason + f"; CDI {c:.3g} in its band")
        # Move across the nearest edge when the CDI fits the neighbour's band there.
        nbrs = []
        if i > 0:
            nbrs.append((abs(f - self.edges[i - 1]), self.labels[i - 1]))
        if i < len(self.edges):
            nbrs.append((abs(f - self.edges[i]), self.labels[i + 1]))
        for _, lab in sorted(nbrs):
            blo, bhi = self.band(lab)
            if blo <= c <= bhi:
                return RegimeCall(lab, True, reason + f"; CDI {c:.3g} outside its band "
                                  f"[{lo:.3g}, {hi:.3g}] but in the {lab} band")
            break
        return RegimeCall(label, False, reason + f"; CDI {c:.3g} fits no calibrated band "
                          "nearby: label by speed only")
