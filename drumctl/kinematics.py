"""Flow-regime labels from DEM kinematics, independent of the Markov operator.

The CDI-to-regime link is only worth something if it is checked against a label that does not
come from P. This module labels a trajectory from what the particles do:

* **co-rotating fraction**: particles moving with the drum as a rigid body,
  ``|v - w z x r| < tol * w R`` (needs velocities);
* **free-flight fraction**: particles touching nothing (no other particle centre within
  ``contact_factor`` diameters, not touching the wall): airborne particles thrown off the
  shoulder of the bed;
* **free surface**: the top of the bed in vertical columns across the cross-section; a straight
  line fitted to its middle gives the **dynamic angle of repose**, and the root-mean-square
  deviation from that line, in particle diameters, says how curved ("S"/kidney shaped) it is.

The label these measures point to is the rule :func:`drumctl.regimes.classify` (thresholds in
:data:`drumctl.regimes.THRESHOLDS`): this module measures the bed, :mod:`drumctl.regimes` says
what a regime is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from drumctl.errors import ValidationError
from drumctl.regimes import THRESHOLDS, classify
from drumctl.units import rpm_to_rad_s

__all__ = ["DRIFT_LIMIT", "KinematicRegime", "THRESHOLDS", "classify", "co_rotating_fraction",
           "free_flight_fraction", "free_surface", "label_trajectory", "regime_meta",
           "sample_measures", "settled", "surface_angle", "warmup_drift"]

DRIFT_LIMIT = 0.05
"""Largest :func:`warmup_drift` of a learning window that counts as stationary: 5 % of the bed
changing between moving with the wall and flowing over it."""


@dataclass(frozen=True)
class KinematicRegime:
    """Kinematic measures of a run and the regime they point to.

    Angles are in degrees; fractions are averages over the samples analysed.

    Attributes
    ----------
    label : str
        The regime the measures point to (:func:`drumctl.regimes.classify`).
    co_rotating_fraction : float
        Share of particles turning with the drum.
    free_flight_fraction : float
        Share of particles touching nothing.
    angle_of_repose : float
        Dynamic angle of repose, degrees.
    surface_curvature : float
        RMS deviation of the surface from a line, particle diameters.
    n_samples : int
        Samples analysed.
    """

    label: str
    co_rotating_fraction: float
    free_flight_fraction: float
    angle_of_repose: float
    surface_curvature: float
    n_samples: int

    def as_dict(self) -> dict:
        """The measures by name."""
        return dict(self.__dict__)


def co_rotating_fraction(positions, velocities, omega: float, drum_radius: float,
                         tol: float = THRESHOLDS["co_rotation_tolerance"]) -> float:
    """Fraction of particles moving with the drum as a rigid body.

    Parameters
    ----------
    positions, velocities : ndarray, shape (n_particles, 2 or 3)
        Cross-section coordinates come first (x, y).
    omega : float
        Drum angular speed, rad/s (positive: counter-clockwise seen from +z).
    drum_radius : float
    tol : float
        Allowed velocity deviation as a fraction of the wall speed ``omega * R``.
    """
    x, y = positions[:, 0], positions[:, 1]
    rigid = np.stack([-omega * y, omega * x], axis=1)
    dev = np.linalg.norm(velocities[:, :2] - rigid, axis=1)
    return float(np.mean(dev < tol * abs(omega) * drum_radius))


def free_flight_fraction(positions, radii, drum_radius: float,
                         contact_factor: float = THRESHOLDS["contact_factor"],
                         box_length: float | None = None,
                         end_walls: float | None = None) -> float:
    """Fraction of particles touching neither another particle nor a wall of the drum.

    Parameters
    ----------
    positions : ndarray, shape (n_particles, 3)
    radii : ndarray, shape (n_particles,)
    drum_radius : float
    contact_factor : float
        A neighbour closer than ``contact_factor * (r_i + r_j)`` counts as touching.
    box_length : float, optional
        Period along z for a periodic drum (neighbours are then found across it).
    end_walls : float, optional
        Drum length for a drum with end walls at ``z = 0`` and ``z = end_walls``: a particle
        resting against an end wall is not in free flight.
    """
    pos = np.asarray(positions, dtype=float)
    radii = np.asarray(radii, dtype=float)
    reach = contact_factor * 2.0 * float(radii.max())
    pts = pos.copy()
    boxsize = None
    if box_length is not None:
        big = 4.0 * drum_radius + 10.0 * reach
        pts[:, 0] += big / 2
        pts[:, 1] += big / 2
        pts[:, 2] = np.mod(pts[:, 2], box_length)
        boxsize = [big, big, box_length]
    tree = cKDTree(pts, boxsize=boxsize)
    d, _ = tree.query(pts, k=2, distance_upper_bound=reach)
    nearest = d[:, 1]
    touching_particle = nearest < contact_factor * 2.0 * radii  # monodisperse reach test
    r = np.hypot(pos[:, 0], pos[:, 1])
    gap = (contact_factor - 1.0) * 2.0 * radii
    touching_wall = r + radii >= drum_radius - gap
    if end_walls is not None:
        z = pos[:, 2]
        touching_wall |= (z - radii <= gap) | (z + radii >= end_walls - gap)
    return float(np.mean(~touching_particle & ~touching_wall))


def free_surface(positions, diameter: float, drum_radius: float, n_columns: int = 20):
    """Top of the bed in vertical columns: (x centres, surface heights), NaN where empty.

    The top of a column is the highest particle centre among those whose column neighbours are
    dense (airborne particles are excluded by requiring at least three particles within two
    diameters below the top one).

    Parameters
    ----------
    positions : ndarray, shape (n_particles, 2 or 3)
        Cross-section coordinates first (x, y), m.
    diameter : float
        Particle diameter, m.
    drum_radius : float
        m.
    n_columns : int
        Vertical columns across the drum.
    """
    x, y = positions[:, 0], positions[:, 1]
    edges = np.linspace(-drum_radius, drum_radius, n_columns + 1)
    centres = 0.5 * (edges[1:] + edges[:-1])
    heights = np.full(n_columns, np.nan)
    col = np.clip(np.searchsorted(edges, x) - 1, 0, n_columns - 1)
    for c in range(n_columns):
        ys = np.sort(y[col == c])[::-1]
        for k, top in enumerate(ys):
            if np.count_nonzero(ys[k + 1:] > top - 2.0 * diameter) >= 3:
                heights[c] = top
                break
    return centres, heights


def surface_angle(positions, diameter: float, drum_radius: float, n_columns: int = 20,
                  middle: float = 0.6):
    """Dynamic angle of repose (degrees) and surface curvature (RMS off a line, in diameters).

    Fits a straight line to the free surface over the middle ``middle`` fraction of the
    occupied columns (the ends meet the wall and bend). The angle is positive when the surface
    rises towards +x: a drum turning counter-clockwise (positive rpm) moves its wall upwards at
    +x and lifts the bed on that side.

    Parameters
    ----------
    positions : ndarray, shape (n_particles, 2 or 3)
        Cross-section coordinates first (x, y), m.
    diameter : float
        Particle diameter, m.
    drum_radius : float
        m.
    n_columns : int
        Vertical columns across the drum.
    middle : float
        Fraction of the occupied columns the line is fitted to.
    """
    xc, h = free_surface(positions, diameter, drum_radius, n_columns)
    ok = np.flatnonzero(np.isfinite(h))
    if ok.size < 4:
        return math.nan, math.nan
    span = ok[-1] - ok[0] + 1
    cut = int(round(0.5 * (1.0 - middle) * span))
    sel = ok[(ok >= ok[0] + cut) & (ok <= ok[-1] - cut)]
    if sel.size < 3:
        sel = ok
    slope, icpt = np.polyfit(xc[sel], h[sel], 1)
    # Where the surface meets the wall it follows the circle, not the bed: measure the
    # curvature (an S- or kidney-shaped cascading surface leaves the line) on the middle only.
    resid = h[sel] - (slope * xc[sel] + icpt)
    return math.degrees(math.atan(slope)), float(np.sqrt(np.mean(resid**2)) / diameter)


def _check_traj(traj) -> None:
    if traj.velocities is None:
        raise ValidationError("the trajectory has no velocities: run the DEM with "
                              "velocities=True (drumctl simulate --velocities)")
    if traj.scene is None:
        raise ValidationError("the trajectory carries no scene: the drum size is needed")


def sample_measures(traj, samples=None) -> dict:
    """Co-rotating and free-flight fractions, surface angle and curvature of each sample.

    Parameters
    ----------
    traj : Trajectory
        With ``velocities`` and ``scene``.
    samples : slice or index array, optional
        Samples to measure (default: all).

    Returns
    -------
    dict of ndarray
        ``co_rotating``, ``free_flight``, ``angle_of_repose`` and ``surface_curvature``, one
        value per sample (the surface measures NaN where no surface is found).
    """
    _check_traj(traj)
    scene = traj.scene
    idx = np.arange(traj.n_samples)[samples if samples is not None else slice(None)]
    R, d = scene.drum.radius, scene.particles.diameter
    box = scene.drum.length if scene.drum.axial == "periodic" else None
    ends = scene.drum.length if scene.drum.axial == "walls" else None
    out = {key: np.empty(idx.size) for key in
           ("co_rotating", "free_flight", "angle_of_repose", "surface_curvature")}
    for j, k in enumerate(idx):
        pos, vel = traj.positions[k], traj.velocities[k]
        omega = rpm_to_rad_s(traj.rpm[k])
        out["co_rotating"][j] = co_rotating_fraction(pos, vel, omega, R)
        out["free_flight"][j] = free_flight_fraction(pos, traj.radii, R, box_length=box,
                                                     end_walls=ends)
        out["angle_of_repose"][j], out["surface_curvature"][j] = surface_angle(pos, d, R)
    return out


def _summarise(m: dict) -> KinematicRegime:
    def mean(a):
        return float(np.nanmean(a)) if np.any(np.isfinite(a)) else math.nan

    co_f, ff_f = float(np.mean(m["co_rotating"])), float(np.mean(m["free_flight"]))
    curvature = mean(m["surface_curvature"])
    return KinematicRegime(classify(co_f, ff_f, curvature), co_f, ff_f,
                           mean(m["angle_of_repose"]), curvature, int(m["co_rotating"].size))


def label_trajectory(traj, *, samples=None) -> KinematicRegime:
    """Kinematic regime label of a trajectory (needs velocities and a scene).

    Parameters
    ----------
    traj : Trajectory
        With ``velocities`` and ``scene``.
    samples : slice or index array, optional
        Samples to analyse (default: all). Averages are taken over them.
    """
    return _summarise(sample_measures(traj, samples))


def warmup_drift(co_rotating_per_revolution) -> float:
    """How far the bed still was from its settled state when learning began: the share of the
    bed turning with the wall in the first learning revolution against its mean over the last
    half of the window (absolute difference; NaN with fewer than 2 revolutions).

    A bed locking into centrifuging (revolutions 2-5 from rest at twice the critical speed) or
    still slowing into a new flow puts that transient into P; more warm-up revolutions leave it
    out.

    Parameters
    ----------
    co_rotating_per_revolution : array_like, shape (R,)
        ``regime_meta(...)["co_rotating_per_revolution"]`` of the learning window.
    """
    c = np.asarray(co_rotating_per_revolution, dtype=float).ravel()
    if c.size < 2:
        return float("nan")
    return float(abs(c[0] - c[c.size // 2:].mean()))


def settled(co_rotating_per_revolution) -> bool:
    """Whether the bed has settled: the share turning with the wall changed by at most
    ``DRIFT_LIMIT / 2`` between the last two revolutions (False with fewer than two).

    Parameters
    ----------
    co_rotating_per_revolution : array_like, shape (R,)
        The share per revolution so far.
    """
    c = np.asarray(co_rotating_per_revolution, dtype=float).ravel()
    return bool(c.size >= 2 and abs(c[-1] - c[-2]) <= 0.5 * DRIFT_LIMIT)


def regime_meta(traj) -> dict:
    """The observed regime of a trajectory as model metadata (empty without velocities).

    Keys: ``regime`` (the label of :func:`label_trajectory` over all samples), the window's
    ``co_rotating``, ``free_flight``, ``angle_of_repose`` and ``surface_curvature``, and
    ``co_rotating_per_revolution`` (one value per whole revolution: how the bed locked in).

    Parameters
    ----------
    traj : Trajectory
        With velocities and a scene for a label.
    """
    if traj.velocities is None or traj.scene is None:
        return {}
    m = sample_measures(traj)
    whole = _summarise(m)
    spr = traj.samples_per_revolution
    revs = (traj.n_samples - 1) // spr
    per_rev = m["co_rotating"][:revs * spr].reshape(revs, spr).mean(axis=1)
    return {"regime": whole.label, "co_rotating": whole.co_rotating_fraction,
            "free_flight": whole.free_flight_fraction,
            "angle_of_repose": whole.angle_of_repose,
            "surface_curvature": whole.surface_curvature,
            "co_rotating_per_revolution": per_rev}
