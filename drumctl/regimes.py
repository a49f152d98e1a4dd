"""A flow-regime classifier calibrated on a speed sweep.

Regime labels are read from the bed (:mod:`drumctl.kinematics`) wherever the DEM was run. For
speeds nobody ran, :class:`RegimeClassifier` predicts them: it takes a sweep of operating points
``(rpm, CDI, label)`` whose labels were observed (the kinematic labels of a sweep), and learns

* the Froude-number edges between consecutive regimes (a one-dimensional decision stump per pair
  of neighbouring regimes, so a mislabelled point costs one error instead of moving an edge to
  it), and
* the CDI band seen in each regime.

A point is labelled by its Froude number; its CDI then confirms the label or, when it lies in
the band of the neighbouring regime across the nearest edge and not in its own, moves the point
across that edge (the CDI collapse at the onset of centrifuging is such a case).

Where it is trusted
-------------------
Only inside the Froude range the sweep covered and for drums like the sweep's (fill level,
particle size and friction move the edges, and the Froude number accounts only for drum radius
and speed). An edge is known to within half the gap between the two sweep points that bracket
it (``edge_uncertainty_rpm``). Outside the calibrated range the classifier answers ``"unknown"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drumctl.analysis import REGIMES
from drumctl.errors import ValidationError
from drumctl.scene import GRAVITY


def froude(rpm, radius: float) -> np.ndarray:
    """Froude number ``w^2 R / g`` of drum speed(s) ``rpm`` for a drum of ``radius`` m."""
    w = np.asarray(rpm, dtype=float) * 2.0 * math.pi / 60.0
    return w * w * radius / GRAVITY


@dataclass(frozen=True)
class RegimeCall:
    """The label of one operating point.

    Attributes
    ----------
    label : str
        One of :data:`drumctl.analysis.REGIMES` or ``"unknown"``.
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
            At least two points; labels from :data:`drumctl.analysis.REGIMES`. Regimes must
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
            from drumctl.scene import Scene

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
        """Calibrated CDI band ``(lo, hi)`` of a regime."""
        for lab, lo, hi in self.cdi_bands:
            if lab == label:
                return lo, hi
        raise ValidationError(f"regime {label!r} is not in the calibration sweep; it has "
                              f"{self.labels}")

    def trusted(self, rpm) -> bool:
        """Whether ``rpm`` lies inside the calibrated Froude range."""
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
