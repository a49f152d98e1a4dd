"""No damping and no friction in a closed drum: total energy is conserved by the integrator."""

import numpy as np

from drumctl.dem import fill
from drumctl.dem.contact import P_E_PP, P_E_W
from drumctl.dem.engine import State
from drumctl.dem.neighbours import all_pairs
from drumctl.scene import GRAVITY, Scene


def total_energy(state, scene):
    """Kinetic + gravitational (from the drum bottom) + Hertz elastic energy (2/5 K delta^2.5)."""
    m, r = state.mass, state.radius
    inertia = 0.4 * m * r**2
    ke = 0.5 * np.sum(m * np.sum(state.vel**2, axis=0) + inertia * np.sum(state.omg**2, axis=0))
    R, L = scene.drum.radius, scene.drum.length
    pe = np.sum(m * GRAVITY * (state.pos[1] + R))
    pos = state.pos
    d = np.sqrt(np.sum((pos[:, :, None] - pos[:, None, :]) ** 2, axis=0))
    rs = r[:, None] + r[None, :]
    rstar = r[:, None] * r[None, :] / rs
    delta = np.triu(np.clip(rs - d, 0.0, None), k=1)
    el = np.sum(0.4 * 4.0 / 3.0 * state.prm[P_E_PP] * np.sqrt(rstar) * delta**2.5)
    kw = 0.4 * 4.0 / 3.0 * state.prm[P_E_W] * np.sqrt(r)
    dw = np.clip(np.hypot(pos[0], pos[1]) + r - R, 0.0, None)
    dlo = np.clip(r - pos[2], 0.0, None)
    dhi = np.clip(pos[2] + r - L, 0.0, None)
    el += np.sum(kw * (dw**2.5 + dlo**2.5 + dhi**2.5))
    return ke + pe + el


def test_energy_drift_below_1e_3_over_10000_steps():
    scene = Scene().updated(
        drum={"diameter": 0.03, "length": 0.012, "axial": "walls", "wall_friction": 0.0},
        particles={"count": 120},
        material={"restitution": 1.0, "friction": 0.0, "rolling_friction": 0.0},
        run={"time_step_fraction": 0.15})
    bed = fill(scene)
    rng = np.random.default_rng(7)
    bed.velocities[:] = rng.normal(0.0, 0.3, bed.velocities.shape)
    state = State(scene, bed)
    e0 = total_energy(state, scene)
    worst = 0.0
    contacts_seen = 0
    for _ in range(100):
        state.advance(100, scene.time_step)
        worst = max(worst, abs(total_energy(state, scene) - e0) / e0)
        contacts_seen += len(all_pairs(state.pos, state.radius, 0.0, False, scene.drum.length))
    assert state.steps == 10_000
    assert contacts_seen > 100  # the particles did collide (and hit the walls)
    print(f"energy drift over 10000 steps: {worst:.2e}")
    assert worst < 1e-3, worst
