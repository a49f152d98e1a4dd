"""Kinematic regime labels on hand-made beds with known answers."""

import math

import numpy as np
import pytest

from drumctl.errors import ValidationError
from drumctl.kinematics import (
    classify,
    co_rotating_fraction,
    free_flight_fraction,
    label_trajectory,
    surface_angle,
)
from drumctl.scene import Scene
from drumctl.trajectory import Trajectory

R, D = 0.05, 0.003


def _tilted_bed(angle_deg, rng, n=1500):
    """Points filling the drum below a straight surface through the centre at angle_deg."""
    pts = []
    t = math.tan(math.radians(angle_deg))
    while len(pts) < n:
        x, y = rng.uniform(-R + D, R - D, size=2)
        if x * x + y * y < (R - D / 2) ** 2 and y < t * x - 0.01:
            pts.append((x, y, rng.uniform(0, 0.017)))
    return np.asarray(pts)


def test_rigid_rotation_is_fully_co_rotating():
    rng = np.random.default_rng(1)
    pos = _tilted_bed(0, rng, 300)
    w = 3.0
    vel = np.stack([-w * pos[:, 1], w * pos[:, 0], np.zeros(len(pos))], axis=1)
    assert co_rotating_fraction(pos, vel, w, R) == 1.0
    assert co_rotating_fraction(pos, np.zeros_like(vel), w, R) < 0.1


@pytest.mark.parametrize("angle", [20.0, 35.0])
def test_angle_of_repose_of_a_straight_surface(angle):
    rng = np.random.default_rng(2)
    pos = _tilted_bed(angle, rng, 4000)
    got, curvature = surface_angle(pos, D, R)
    assert abs(got - angle) < 3.0
    assert curvature < 0.5


def test_free_flight_counts_only_isolated_particles():
    # A dense cubic lattice (touching) plus 5 isolated particles far from everything.
    g = np.arange(-5, 5) * D
    lattice = np.array([(x, y - 0.02, z) for x in g for y in g for z in g[:4] + 0.005])
    lone = np.array([(0.0, 0.03 - 0.004 * k, 0.008) for k in range(5)])
    pos = np.concatenate([lattice, lone])
    frac = free_flight_fraction(pos, np.full(len(pos), D / 2), R)
    assert math.isclose(frac, 5 / len(pos))
    # two of the lone particles rest against an end wall: not in free flight
    lone[:2, 2] = [D / 2, 0.017 - D / 2]
    pos = np.concatenate([lattice, lone])
    frac = free_flight_fraction(pos, np.full(len(pos), D / 2), R, end_walls=0.017)
    assert math.isclose(frac, 3 / len(pos))
    assert math.isclose(free_flight_fraction(pos, np.full(len(pos), D / 2), R), 5 / len(pos))


def test_classify_rules():
    assert classify(0.95, 0.0, 0.1) == "centrifuging"
    assert classify(0.2, 0.1, 0.1) == "cataracting"
    assert classify(0.2, 0.0, 1.0) == "cascading"
    assert classify(0.2, 0.0, 0.1) == "rolling"


def test_label_needs_velocities():
    t = Trajectory.from_arrays(np.zeros((2, 3, 3)), 1, scene=Scene.paper())
    with pytest.raises(ValidationError, match="velocities"):
        label_trajectory(t)


def test_models_carry_the_regime_observed_in_their_bed(tmp_path):
    from drumctl.markov import TransitionModel, estimate_from_trajectory

    rng = np.random.default_rng(4)
    bed = _tilted_bed(0, rng, 400)
    spr, revs, rpm = 4, 3, 120.0
    w = rpm * 2 * math.pi / 60
    # revolution 1 at rest, then the bed locks onto the wall and turns with it
    pos, vel = [], []
    for k in range(revs * spr + 1):
        a = 0.0 if k <= spr else 2 * math.pi * (k - spr) / spr
        c, s = math.cos(a), math.sin(a)
        p = bed @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
        v = np.zeros_like(p) if k < spr else np.stack([-w * p[:, 1], w * p[:, 0],
                                                       np.zeros(len(p))], axis=1)
        pos.append(p)
        vel.append(v)
    traj = Trajectory.from_arrays(np.array(pos), spr, rpm=rpm, scene=Scene.paper(),
                                  velocities=np.array(vel), radii=np.full(len(bed), D / 2))
    model = estimate_from_trajectory(traj)
    # samples 4..12 turn with the wall: 9 of 13, below the 0.85 threshold on average
    assert model.meta["co_rotating"] == pytest.approx(9 / 13)
    assert model.regime != "centrifuging"
    np.testing.assert_allclose(model.meta["co_rotating_per_revolution"], [0.0, 1.0, 1.0])
    back = TransitionModel.read(model.write(tmp_path / "m.h5"))
    assert back.regime == model.regime
    np.testing.assert_allclose(back.meta["co_rotating_per_revolution"], [0.0, 1.0, 1.0])
    locked = estimate_from_trajectory(traj.select(slice(spr, None)))
    assert locked.regime == "centrifuging" and locked.meta["co_rotating"] == 1.0
    still = Trajectory.from_arrays(np.array(pos), spr, rpm=rpm, scene=Scene.paper())
    assert estimate_from_trajectory(still).regime is None


def test_warmup_drift_compares_the_first_learning_revolution_with_the_settled_half():
    from drumctl.kinematics import DRIFT_LIMIT, warmup_drift

    locking = [0.44, 0.83, 0.96, 0.98, 0.98, 0.98]  # a bed locking onto the wall
    assert warmup_drift(locking) == pytest.approx(0.54)
    assert warmup_drift([0.33, 0.31, 0.35, 0.33]) == pytest.approx(0.01)  # last half 0.34
    assert warmup_drift([0.5, 0.2, 0.3]) == pytest.approx(0.25)  # last half: revolutions 2-3
    assert np.isnan(warmup_drift([0.9]))
    assert warmup_drift(locking) > DRIFT_LIMIT > warmup_drift([0.33, 0.31, 0.35, 0.33])
