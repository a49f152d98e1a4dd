"""Factories for tests, demos and benchmarks: models and scenes that need no DEM run.

Not physics: what these build is made to behave like a drum in the ways the code under test
cares about (stochastic, rotation-like, regimes in the usual order), quickly.
"""

from __future__ import annotations

import math

import numpy as np

from drumctl.cells import CellGrid
from drumctl.regimes import paper_regime
from drumctl.scene import Scene
from drumctl.surrogate import SpeedScheduledModel

SMALL = {"particles": {"count": 250, "diameter": 0.006},
         "run": {"time_step": None, "time_step_fraction": 0.2, "settle_time": 0.3}}
"""The small study scene over the paper's: its drum and fill (35 %) with 250 particles of 6 mm,
so that a DEM revolution takes about a second on one core."""


def small_scene(rpm: float = 40.0, seed: int = 7, samples_per_revolution: int = 10,
                **updates) -> Scene:
    """The small study scene (:data:`SMALL`), time step 0.2 of the Rayleigh step.

    Parameters
    ----------
    rpm : float
        ``run.rpm``.
    seed : int
        ``run.seed``.
    samples_per_revolution : int
        ``run.samples_per_revolution``.
    **updates
        Section dicts merged over :data:`SMALL` (``run={"time_step_fraction": 0.1}``).
    """
    sections = {k: dict(v) for k, v in SMALL.items()}
    sections["run"].update(rpm=float(rpm), seed=int(seed),
                           samples_per_revolution=int(samples_per_revolution))
    for key, value in updates.items():
        sections.setdefault(key, {}).update(value)
    return Scene.paper().updated(**sections)


def tiled_bed(bed, scene, k: int, bed_cls=None):
    """The bed of a periodic slice ``k`` times as long: ``k`` copies shifted along z.

    Parameters
    ----------
    bed : Bed
        A bed of ``scene``.
    scene : Scene
        A drum with a periodic axis.
    k : int
        Copies.
    bed_cls : type, optional
        Builds the result (default :class:`drumctl.dem.Bed`; another revision's Bed class in
        ``studies/bench_dem_ab.py``).
    """
    if bed_cls is None:
        from drumctl.dem import Bed

        bed_cls = Bed
    if k == 1:
        return bed
    L = scene.drum.length
    n = bed.n_particles

    def tile(a, shift=False):
        out = np.concatenate([a] * k)
        if shift:
            out[:, 2] += np.repeat(np.arange(k) * L, n)
        return out

    pairs = np.concatenate([bed.contact_pairs + c * n for c in range(k)])
    return bed_cls(tile(bed.positions, True), tile(bed.velocities), tile(bed.spins),
                   tile(bed.forces), tile(bed.torques), np.tile(bed.radii, k),
                   np.tile(bed.masses, k), contact_pairs=pairs,
                   contact_history=np.concatenate([bed.contact_history] * k),
                   wall_history=np.concatenate([bed.wall_history] * k, axis=1))


def flowing_bed(scene, revolutions: float):
    """The settled bed of ``scene`` after ``revolutions`` of the drum at the scene's rpm.

    Parameters
    ----------
    scene : Scene
        The drum.
    revolutions : float
        Revolutions to turn it (0: the settled bed).
    """
    from drumctl.dem import settle
    from drumctl.dem.engine import State

    state = State(scene, settle(scene, progress=False))
    steps = int(round(revolutions * 2.0 * math.pi / scene.run.omega / scene.time_step))
    if steps:
        state.advance(steps, scene.time_step, 0.0, scene.run.omega, 0.0)
    return state.to_bed()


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

    Parameters
    ----------
    rpms : sequence of float
        The identified speeds, rpm.
    seed : int
        Seed of the fixed random component.
    diameter : float
        Drum diameter, m (the grid's).
    """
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
    labels = [paper_regime(r) for r in rpms]
    return SpeedScheduledModel.from_matrices(np.asarray(rpms, dtype=float), np.stack(Ps),
                                             grid=grid, regimes=labels)
