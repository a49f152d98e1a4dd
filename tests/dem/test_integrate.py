"""The time stepper (``drumctl.dem.integrate``) on a few particles, against closed forms.

Free flight under gravity is integrated exactly by velocity Verlet (constant acceleration), the
drum angle of a linear speed ramp exactly by the trapezoid rule, and one step of a resting
contact gives the half kick of its force and torque: ``dv = h/2 F/m`` and
``dw = h/2 T/I`` with the solid-sphere inertia ``I = 2/5 m r^2``, the Hertz force
``4/3 E* sqrt(r delta) delta`` and, sliding, the Coulomb force ``mu F_n`` (all written out here).
The rebuild rule (displacement since the last list build above half the skin) is counted by
hand. The scenes are a few particles, so these run in seconds with ``NUMBA_DISABLE_JIT=1``,
which is how the mutation study runs the DEM modules.
"""

import math

import numpy as np
import pytest

from drumctl.dem.bed import Bed
from drumctl.dem.contact import make_params
from drumctl.dem.engine import State
from drumctl.scene import Scene

E, NU, DENSITY, RADIUS = 1e7, 0.3, 2500.0, 1.5e-3
MASS = DENSITY * 4.0 / 3.0 * math.pi * RADIUS**3
INERTIA = 0.4 * MASS * RADIUS**2
DRUM_R, LENGTH = 0.05, 0.06
# particle on a wall of the same material: 1/E* = 2 (1 - nu^2) / E, R* = r, m* = m
E_WALL = E / (2.0 * (1.0 - NU * NU))
G_ACC = 9.81


def hertz(delta):
    return 4.0 / 3.0 * E_WALL * math.sqrt(RADIUS * delta) * delta


def scene_of(n, axial="walls", **material):
    values = {"youngs_modulus": E, "poisson_ratio": NU, "restitution": 0.8, "friction": 0.3,
              "rolling_friction": 0.002}
    values.update(material)
    return Scene().updated(
        drum={"diameter": 2 * DRUM_R, "length": LENGTH, "axial": axial, "wall_friction": 0.25,
              "end_wall_friction": 0.15},
        particles={"count": n, "diameter": 2 * RADIUS, "density": DENSITY},
        material=values, run={"time_step": 1e-5, "time_step_fraction": None})


def state_of(pos, vel, *, spins=None, forces=None, torques=None, axial="walls", gravity=None,
             skin=None, threads=1):
    pos = np.asarray(pos, float)
    n = len(pos)
    z = np.zeros((n, 3))
    scene = scene_of(n, axial)
    bed = Bed(pos, np.asarray(vel, float), z.copy() if spins is None else np.asarray(spins),
              z.copy() if forces is None else np.asarray(forces),
              z.copy() if torques is None else np.asarray(torques),
              np.full(n, RADIUS), np.full(n, MASS), scene=scene)
    skin = 0.4 * RADIUS if skin is None else skin
    prm = make_params(scene, skin, gravity=gravity)
    return State(scene, bed, skin=skin, prm=prm, threads=threads, sort_interval=0)


# well inside the drum, apart from each other and from every wall
FREE_POS = [[0.0, 0.0, 0.03], [0.012, -0.01, 0.02], [-0.015, 0.011, 0.04]]
FREE_VEL = [[0.31, -0.22, 0.13], [-0.4, 0.05, -0.27], [0.0, 0.35, 0.2]]
FREE_SPIN = [[3.0, -1.0, 2.0], [0.0, 5.0, -4.0], [-2.0, 0.5, 0.0]]


@pytest.mark.parametrize("threads", [1, 2])
def test_free_flight_under_gravity_and_the_ramp_angle_are_exact(threads):
    n_steps, dt, dt_last = 60, 4e-5, 1.7e-5
    omega0, alpha = 2.5, 40.0
    state = state_of(FREE_POS, FREE_VEL, spins=FREE_SPIN, axial="periodic", threads=threads)
    worst = state.advance(n_steps, dt, dt_last, omega0, alpha)
    t = n_steps * dt + dt_last
    g = np.array([0.0, G_ACC, 0.0])
    expected_pos = np.asarray(FREE_POS) + np.asarray(FREE_VEL) * t - 0.5 * g * t * t
    np.testing.assert_allclose(state.positions(), expected_pos, rtol=0, atol=1e-15)
    np.testing.assert_allclose(state.velocities(), np.asarray(FREE_VEL) - g * t, rtol=1e-13,
                               atol=1e-15)
    assert np.array_equal(state.spins(), np.asarray(FREE_SPIN, float))
    assert state.steps == n_steps + 1
    assert state.time == pytest.approx(t, rel=1e-14)
    assert state.angle == pytest.approx(omega0 * t + 0.5 * alpha * t * t, rel=1e-12)
    assert worst == 0.0


def test_the_first_half_kick_uses_the_forces_and_torques_the_bed_holds():
    # a free particle: the bed's force and torque act for half a step, then none
    h = 3e-5
    f0 = np.array([[2e-4, -3e-4, 5e-4]])
    t0 = np.array([[4e-9, -7e-9, 1e-8]])
    v0 = np.array([[0.1, 0.2, -0.3]])
    w0 = np.array([[1.0, -2.0, 3.0]])
    state = state_of([FREE_POS[0]], v0, spins=w0, forces=f0, torques=t0)
    state.advance(1, h)
    g = np.array([0.0, G_ACC, 0.0])
    v_half = v0 + 0.5 * h * (f0 / MASS - g)
    np.testing.assert_allclose(state.velocities(), v_half - 0.5 * h * g, rtol=1e-14)
    np.testing.assert_allclose(state.spins(), w0 + 0.5 * h * t0 / INERTIA, rtol=1e-14)
    np.testing.assert_allclose(state.positions(), np.asarray([FREE_POS[0]]) + h * v_half,
                               rtol=1e-14)


def test_one_step_of_sliding_wall_contacts_kicks_by_half_the_force_and_torque():
    # three particles resting on a wall (no normal velocity, so no damping) and sliding along
    # it: the Coulomb force mu F_n opposes the slip, its torque is r n x F_t, and on the
    # rotating cylinder the rolling resistance adds mu_r r F_n against the relative spin
    h = 2e-6
    omega = 3.0
    d_floor, d_floor2, d_cyl = 2e-4 * RADIUS, 3e-4 * RADIUS, 5e-4 * RADIUS
    a = math.radians(-70.0)  # where the third particle touches the cylinder
    n_cyl = np.array([math.cos(a), math.sin(a), 0.0])  # outward normal there
    pos = [[0.0, 0.0, RADIUS - d_floor],                        # on z = 0, sliding along +x
           [0.02, 0.01, LENGTH - RADIUS + d_floor2],            # on z = L, sliding along -y
           list((DRUM_R - RADIUS + d_cyl) * n_cyl + [0, 0, 0.03])]  # at rest on the cylinder
    vel = [[0.05, 0.0, 0.0], [0.0, -0.08, 0.0], [0.0, 0.0, 0.0]]
    # the end walls turn with the drum: make each end-wall particle move with the wall point
    # under it plus its own slip, so the slip is the velocity given above
    wall_v = [omega * np.array([-p[1], p[0], 0.0]) for p in pos[:2]]
    vel[0] = list(np.asarray(vel[0]) + wall_v[0])
    vel[1] = list(np.asarray(vel[1]) + wall_v[1])
    state = state_of(pos, vel, gravity=0.0)
    worst = state.advance(1, h, 0.0, omega, 0.0)
    dv = (state.velocities() - np.asarray(vel)) / (0.5 * h) * MASS   # the force, N
    dw = state.spins() / (0.5 * h) * INERTIA                        # the torque, N m

    # every particle has spin 0 against the drum's omega z: the rolling resistance (on the
    # whole relative spin, as in LIGGGHTS) is mu_r r F_n along +z at each contact
    slip = [np.array([1.0, 0.0, 0.0]), np.array([0.0, -1.0, 0.0])]
    normal = [np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])]
    wall_dir = np.array([-n_cyl[1], n_cyl[0], 0.0])  # the cylinder moves along omega z x n
    cases = [(normal[0], d_floor, -0.15 * slip[0]), (normal[1], d_floor2, -0.15 * slip[1]),
             (n_cyl, d_cyl, 0.25 * wall_dir)]  # the wall drags the resting particle along
    for k, (n, delta, friction) in enumerate(cases):
        fn = hertz(delta)
        ft = friction * fn
        np.testing.assert_allclose(dv[k], -fn * n + ft, rtol=1e-4, atol=1e-4 * fn)
        expected_t = RADIUS * np.cross(n, ft) + np.array([0.0, 0.0, 0.002 * RADIUS * fn])
        np.testing.assert_allclose(dw[k], expected_t, rtol=1e-4, atol=1e-4 * fn * RADIUS)
    assert worst == pytest.approx(d_cyl / RADIUS, rel=1e-9)


def test_one_step_of_a_sliding_pair_and_of_axial_sliding_on_the_cylinder():
    # a pair touching along x, sliding past each other along y and z, spins 0 (so no rolling
    # torque); a particle pressed into the resting cylinder sliding along the axis. Each slip
    # stretches the spring past the Coulomb limit within the step (gross slip, no damping)
    h = 2e-6
    d_pair, d_cyl = 1e-4 * RADIUS, 2e-4 * RADIUS
    pos = [[0.0, 0.0, 0.02], [2 * RADIUS - d_pair, 0.0, 0.02],
           [0.0, -(DRUM_R - RADIUS + d_cyl), 0.04]]
    vel = [[0.0, 0.03, 0.04], [0.0, 0.0, 0.0], [0.0, 0.0, 0.06]]
    state = state_of(pos, vel, gravity=0.0)
    state.advance(1, h)
    force = (state.velocities() - np.asarray(vel)) / (0.5 * h) * MASS
    torque = state.spins() / (0.5 * h) * INERTIA
    # pair: R* = r/2, E* as for the wall (same material), the Coulomb force 0.3 F_n against the
    # slip (0.6, 0.8) of particle 0 relative to particle 1
    fn = 4.0 / 3.0 * E_WALL * math.sqrt(0.5 * RADIUS * d_pair) * d_pair
    ft = -0.3 * fn * np.array([0.0, 0.6, 0.8])
    # the drift tilts the normal by v h / d, which gives the pair a normal speed whose damping
    # changes F_n by about 1e-3
    np.testing.assert_allclose(force[0], [-fn, 0.0, 0.0] + ft, rtol=3e-3, atol=3e-3 * fn)
    np.testing.assert_allclose(force[1], -force[0], rtol=1e-9, atol=1e-9 * fn)
    n = np.array([1.0, 0.0, 0.0])   # from 0 to 1
    np.testing.assert_allclose(torque[0], RADIUS * np.cross(n, ft), rtol=3e-3,
                               atol=3e-3 * fn * RADIUS)
    np.testing.assert_allclose(torque[1], torque[0], rtol=1e-9, atol=1e-9 * fn * RADIUS)
    fn = hertz(d_cyl)
    ft = -0.25 * fn * np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(force[2], [0.0, fn, 0.0] + ft, rtol=1e-4, atol=1e-4 * fn)
    np.testing.assert_allclose(torque[2], RADIUS * np.cross([0.0, -1.0, 0.0], ft), rtol=1e-4,
                               atol=1e-4 * fn * RADIUS)


def test_worst_overlap_includes_the_end_walls():
    state = state_of([[0.0, 0.0, RADIUS - 4e-4 * RADIUS],
                      [0.0, -(DRUM_R - RADIUS + 1e-4 * RADIUS), 0.03]],
                     np.zeros((2, 3)), gravity=0.0)
    assert state.advance(1, 1e-7) == pytest.approx(4e-4, rel=1e-6)


def count_rebuilds(x0, v, h, steps, skin, wrap=None):
    """Rebuilds of the rule 'displacement since the last build > skin / 2', by hand."""
    ref = np.array(x0, float)
    x = np.array(x0, float)
    count = 0
    for _ in range(steps):
        x = x + h * np.asarray(v)  # unwrapped: the rule measures the true displacement
        if np.sum((x - ref) ** 2) > 0.25 * skin * skin:
            count += 1
            ref = x.copy()
    return count


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_list_is_rebuilt_when_a_particle_moved_half_the_skin(axis):
    skin, h, steps, speed = 0.4 * RADIUS, 1e-5, 300, 0.47
    v = np.zeros(3)
    v[axis] = speed
    pos = [[0.0, -0.01, 0.015], FREE_POS[1]]   # the second particle stays put
    state = state_of(pos, [v, np.zeros(3)], gravity=0.0, skin=skin)
    state.advance(steps, h)
    expected = count_rebuilds(pos[0], v, h, steps, skin)
    assert expected >= 3
    assert state.rebuilds == expected


@pytest.mark.parametrize("z0, speed", [(0.001, -0.61), (LENGTH - 0.001, 0.61)])
def test_the_periodic_axis_wraps_positions_but_not_the_rebuild_displacement(z0, speed):
    skin, h, steps = 0.4 * RADIUS, 1e-5, 400
    pos = [[0.0, 0.0, z0], FREE_POS[2]]
    v = np.array([0.0, 0.0, speed])
    state = state_of(pos, [v, np.zeros(3)], gravity=0.0, skin=skin, axial="periodic")
    state.advance(steps, h)
    z = z0 + speed * steps * h
    assert not 0.0 <= z < LENGTH   # the particle crossed an end
    assert state.positions()[0, 2] == pytest.approx(z % LENGTH, abs=1e-12)
    assert 0.0 <= state.positions()[0, 2] < LENGTH
    assert state.rebuilds == count_rebuilds(pos[0], v, h, steps, skin)


def test_a_list_that_outgrows_its_arrays_continues_where_it_stopped():
    # eight particles converge and collide: the list grows from empty, and arrays far too
    # small make the stepper stop and resume several times; the run must be the same
    rng = np.random.default_rng(3)
    pos = np.column_stack([np.linspace(-0.02, 0.02, 8), rng.uniform(-0.004, 0.004, 8),
                           np.full(8, 0.03) + rng.uniform(-0.003, 0.003, 8)])
    vel = -pos * [40.0, 40.0, 0.0]
    runs = []
    for small in (False, True):
        state = state_of(pos, vel, gravity=0.0)
        if small:
            state._allocate(1)
        state.advance(1500, 1e-5)
        runs.append(state)
    ample, tight = runs
    assert tight.nbr.shape[0] >= tight.list_size > 1
    assert ample.list_size == tight.list_size
    assert ample.steps == tight.steps == 1500
    assert ample.rebuilds == tight.rebuilds
    assert np.array_equal(ample.pos, tight.pos) and np.array_equal(ample.omg, tight.omg)
    assert np.abs(ample.velocities() - vel).max() > 0.01   # they collided


def test_positions_that_become_infinite_stop_the_stepper():
    state = state_of([FREE_POS[0], FREE_POS[1]], [[math.inf, 0.0, 0.0], [0.0, 0.0, 0.0]])
    with pytest.raises(Exception, match="NaN/inf after 0 of 5 steps"):
        state.advance(5, 1e-5)
