"""Chung & Ooi (2011) benchmark tests 1-4 on the DEM's own kernels, against closed forms.

Material and impact parameters follow the benchmark (alumina, cast iron, aluminium and magnesium
alloys, glass); the closed forms are derived in drumctl.dem.impact (Hertz) and below
(impulse-momentum with Coulomb friction for the gross-sliding range of test 4).
"""

import math

import pytest

from drumctl.dem import impact
from drumctl.dem.impact import hertz_contact_time, hertz_max_overlap
from drumctl.errors import ValidationError

TOL = 0.02


def sphere_mass(radius, density):
    return density * 4.0 / 3.0 * math.pi * radius**3


def hertz_estar(E, nu, rigid_target=False):
    """Hertz modulus of two equal bodies, or of one on a rigid target, from the textbook
    ``1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2`` (the rigid body adds nothing); written out here
    so that the expected values do not depend on the package's own ``effective_moduli``."""
    return 1.0 / ((1.0 - nu * nu) / E * (1.0 if rigid_target else 2.0))


def hertz_max_force(mstar, rstar, estar, v):
    return 4.0 / 3.0 * estar * math.sqrt(rstar) * hertz_max_overlap(mstar, rstar, estar, v) ** 1.5


def test_hertz_contact_time_constant():
    # 2 * (2/5) B(2/5, 1/2) (15/16)^(2/5) = 2.868: the textbook coefficient
    m, r, e, v = 1.0, 1.0, 1.0, 1.0
    assert hertz_contact_time(m, r, e, v) == pytest.approx(2.868, rel=1e-3)


@pytest.mark.parametrize("E, nu, rho", [(3.8e11, 0.23, 4000.0),    # alumina
                                        (1.0e11, 0.25, 7000.0)])   # cast iron
def test_1_elastic_normal_impact_of_two_spheres(E, nu, rho):
    R, v = 0.010, 10.0
    res = impact(R, rho, E, nu, v, target="sphere")
    m = sphere_mass(R, rho)
    estar = hertz_estar(E, nu)
    mstar, rstar, vrel = m / 2.0, R / 2.0, 2.0 * v
    assert res.contact_time == pytest.approx(hertz_contact_time(mstar, rstar, estar, vrel),
                                             rel=TOL)
    # the overlap of the pair is the sum of both spheres' deformations
    assert res.max_overlap == pytest.approx(hertz_max_overlap(mstar, rstar, estar, vrel),
                                            rel=TOL)
    assert res.max_force == pytest.approx(hertz_max_force(mstar, rstar, estar, vrel), rel=TOL)
    assert res.normal_restitution == pytest.approx(1.0, rel=TOL)


@pytest.mark.parametrize("E, nu, rho", [(7.0e10, 0.33, 2700.0),    # aluminium alloy
                                        (4.5e10, 0.35, 1800.0)])   # magnesium alloy
def test_2_elastic_sphere_wall_impact(E, nu, rho):
    R, v = 0.10, 0.2
    res = impact(R, rho, E, nu, v, target="wall")
    m = sphere_mass(R, rho)
    estar = hertz_estar(E, nu, rigid_target=True)
    assert res.contact_time == pytest.approx(hertz_contact_time(m, R, estar, v), rel=TOL)
    assert res.max_overlap == pytest.approx(hertz_max_overlap(m, R, estar, v), rel=TOL)
    assert res.max_force == pytest.approx(hertz_max_force(m, R, estar, v), rel=TOL)
    assert res.normal_restitution == pytest.approx(1.0, rel=TOL)


@pytest.mark.parametrize("e", [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
@pytest.mark.parametrize("target", ["sphere", "wall"])
def test_3_restitution_sweep(e, target):
    # glass spheres, R = 10 mm, 3.9 m/s
    res = impact(0.010, 2500.0, 4.8e10, 0.20, 3.9, restitution=e, target=target)
    assert res.normal_restitution == pytest.approx(e, rel=TOL)


def test_3_restitution_does_not_depend_on_speed():
    slow = impact(0.010, 2500.0, 4.8e10, 0.20, 0.5, restitution=0.6, target="wall")
    fast = impact(0.010, 2500.0, 4.8e10, 0.20, 20.0, restitution=0.6, target="wall")
    assert slow.normal_restitution == pytest.approx(fast.normal_restitution, rel=1e-3)


@pytest.mark.parametrize("angle", [40.0, 50.0, 60.0, 70.0, 80.0])
def test_4_oblique_impact_gross_sliding(angle):
    # alumina sphere, R = 2.5 mm, 3.9 m/s, mu = 0.092 on a rigid wall, elastic normal
    R, rho, v, mu, e = 0.0025, 4000.0, 3.9, 0.092, 1.0
    th = math.radians(angle)
    vn, vt = v * math.cos(th), v * math.sin(th)
    # gross sliding throughout when the contact point never stops: tan(th) > 7/2 mu (1 + e)
    assert math.tan(th) > 3.5 * mu * (1.0 + e)
    res = impact(R, rho, 3.8e11, 0.23, v, restitution=e, friction=mu, angle=angle,
                 target="wall")
    # impulse-momentum: tangential impulse mu * m (1 + e) vn, its moment about the centre R times
    # that, moment of inertia 2/5 m R^2
    vt_after = vt - mu * (1.0 + e) * vn
    spin_after = 2.5 * mu * (1.0 + e) * vn / R
    assert res.tangential_restitution == pytest.approx(vt_after / vt, rel=TOL)
    assert res.rebound_spin == pytest.approx(spin_after, rel=TOL)
    assert res.normal_restitution == pytest.approx(e, rel=TOL)


def test_end_wall_has_its_own_friction():
    # the same gross-sliding impact on the end wall, first with mu = 0.092 on the wall alone,
    # then frictionless while the particles (and the drum's cylinder) keep mu = 0.3
    R, rho, v, mu, angle = 0.0025, 4000.0, 3.9, 0.092, 60.0
    vn = v * math.cos(math.radians(angle))
    res = impact(R, rho, 3.8e11, 0.23, v, friction=0.3, wall_friction=mu, angle=angle,
                 target="wall")
    assert res.rebound_spin == pytest.approx(2.5 * mu * 2.0 * vn / R, rel=TOL)
    free = impact(R, rho, 3.8e11, 0.23, v, friction=0.3, wall_friction=0.0, angle=angle,
                  target="wall")
    assert free.rebound_spin == 0.0 and free.tangential_restitution == pytest.approx(1.0)


def test_sticking_impact_rolls_less_than_the_sliding_formula():
    # below the gross-sliding angle, friction cannot act for the whole contact: the spin stays
    # below the sliding value (a check that the test above could fail)
    R, v, mu = 0.0025, 3.9, 0.092
    th = math.radians(10.0)
    res = impact(R, 4000.0, 3.8e11, 0.23, v, friction=mu, angle=10.0, target="wall")
    assert res.rebound_spin < 0.9 * 2.5 * mu * 2.0 * v * math.cos(th) / R


@pytest.mark.parametrize("kwargs, word", [
    ({"radius": -1.0}, "radius"), ({"speed": 0.0}, "speed"), ({"poisson_ratio": 0.5},
                                                               "poisson_ratio"),
    ({"restitution": 0.0}, "restitution"), ({"angle": 95.0}, "angle"),
    ({"target": "plane"}, "target"),
])
def test_bad_arguments_are_named(kwargs, word):
    args = {"radius": 0.01, "density": 2500.0, "youngs_modulus": 1e9, "poisson_ratio": 0.3,
            "speed": 1.0}
    extra = {k: v for k, v in kwargs.items() if k not in args}
    args.update({k: v for k, v in kwargs.items() if k in args})
    with pytest.raises(ValidationError, match=word):
        impact(**args, **extra)


def _unequal_impact(r1, r2, rho, E, nu, v, restitution, steps_per_contact=2000):
    """Head-on impact of two spheres of different sizes on the drum kernels: the per-particle
    radius and mass path (R* and m* per pair) that a polydisperse bed uses."""
    import numpy as np

    from drumctl.dem.contact import make_params
    from drumctl.dem.engine import Bed, State
    from drumctl.scene import Drum, Material, Particles, Run, Scene

    m1, m2 = sphere_mass(r1, rho), sphere_mass(r2, rho)
    mstar, rstar = m1 * m2 / (m1 + m2), r1 * r2 / (r1 + r2)
    estar = hertz_estar(E, nu)
    tc = hertz_contact_time(mstar, rstar, estar, 2.0 * v)
    dt = tc / steps_per_contact
    box = 40.0 * r1
    scene = Scene(drum=Drum(diameter=box, length=box, axial="walls"),
                  particles=Particles(count=2, diameter=2.0 * min(r1, r2), density=rho),
                  material=Material(youngs_modulus=E, poisson_ratio=nu,
                                    restitution=restitution, friction=0.0, rolling_friction=0.0),
                  run=Run(rpm=1.0, time_step=dt, time_step_fraction=None))
    zc, gap = 0.5 * box, 1e-4 * r2
    pos = np.array([[0.0, 0.0, zc - r1 - gap], [0.0, 0.0, zc + r2 + gap]])
    vel = np.array([[0.0, 0.0, v], [0.0, 0.0, -v]])
    z = np.zeros((2, 3))
    bed = Bed(pos, vel, z.copy(), z.copy(), z.copy(), np.array([r1, r2]), np.array([m1, m2]),
              scene=scene)
    state = State(scene, bed, prm=make_params(scene, 0.2 * r2, gravity=0.0), sort_interval=0)
    steps_in_contact = 0
    for _ in range(20 * steps_per_contact):
        state.advance(1, dt)
        touching = state.pos[2, 1] - state.pos[2, 0] < r1 + r2
        steps_in_contact += touching
        if steps_in_contact and not touching:
            break
    momentum = m1 * state.vel[2, 0] + m2 * state.vel[2, 1]
    en = (state.vel[2, 1] - state.vel[2, 0]) / (2.0 * v)
    return steps_in_contact * dt, tc, en, momentum, m1 * v - m2 * v


@pytest.mark.parametrize("ratio", [1.0, 0.5, 0.25])
def test_unequal_spheres_use_their_own_effective_radius_and_mass(ratio):
    r1, rho, E, nu, v = 0.01, 2500.0, 1e8, 0.3, 0.5
    t, tc, en, p_after, p_before = _unequal_impact(r1, ratio * r1, rho, E, nu, v, 1.0)
    assert t == pytest.approx(tc, rel=TOL)
    assert en == pytest.approx(1.0, rel=TOL)
    assert p_after == pytest.approx(p_before, rel=1e-9, abs=1e-12 * abs(p_before) + 1e-15)
    # damping is scaled with m*, so the restitution holds whatever the size ratio
    _, _, en, _, _ = _unequal_impact(r1, ratio * r1, rho, E, nu, v, 0.5)
    assert en == pytest.approx(0.5, rel=TOL)
