"""Single impacts on the drum's own kernels, for verification against closed forms.

:func:`impact` runs one collision with the same :class:`~drumctl.dem.engine.State` and stepper
the drum uses (the ``walls`` feature set: the "wall" target is the end wall ``z = 0``, made
rigid; the drum's cylinder is far away), with gravity off, and measures the contact: duration,
largest overlap and force, restitution of the normal and tangential centre velocity, and the
spin the friction leaves. This is how the Chung & Ooi (2011) benchmark tests 1-4 are checked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drumctl.dem.contact import P_GRAVITY, effective_moduli, make_params
from drumctl.dem.engine import Bed, State
from drumctl.errors import ValidationError, check_positive, check_range, is_integer
from drumctl.scene import Drum, Material, Particles, Run, Scene

TARGETS = ("sphere", "wall")


@dataclass(frozen=True)
class ImpactResult:
    """Measured impact quantities.

    Attributes
    ----------
    contact_time : float
        Duration of the contact, s (overlap > 0; crossing times interpolated within a step).
    max_overlap : float
        Largest overlap, m.
    max_force : float
        Largest normal contact force on one sphere, N.
    normal_restitution : float
        Normal separation speed after / approach speed before (relative, for two spheres).
    tangential_restitution : float
        Tangential centre velocity after / before (nan for a normal impact).
    rebound_spin : float
        Angular velocity after the impact, rad/s, positive in the sense of rolling forward
        along the tangential velocity on the target.
    time_step : float
        The DEM step used, s.
    """

    contact_time: float
    max_overlap: float
    max_force: float
    normal_restitution: float
    tangential_restitution: float
    rebound_spin: float
    time_step: float


def hertz_contact_time(mstar: float, rstar: float, estar: float, speed: float) -> float:
    """Duration of an elastic Hertz impact, s (``speed``: normal approach speed).

    ``t_c = 2 (delta_max / v) * integral_0^1 (1 - x^(5/2))^(-1/2) dx`` with the integral
    ``(2/5) B(2/5, 1/2) = 1.4716...``, i.e. ``2.868 (m*^2 / (R* E*^2 v))^(1/5)``.

    Parameters
    ----------
    mstar : float
        Effective mass m*, kg.
    rstar : float
        Effective radius R*, m.
    estar : float
        Effective modulus E*, Pa.
    speed : float
        Normal approach speed, m/s.
    """
    from scipy.special import beta

    return 2.0 * hertz_max_overlap(mstar, rstar, estar, speed) / speed * 0.4 * beta(0.4, 0.5)


def hertz_max_overlap(mstar: float, rstar: float, estar: float, speed: float) -> float:
    """Largest overlap of an elastic Hertz impact: ``(15 m* v^2 / (16 R*^0.5 E*))^(2/5)``.

    Parameters
    ----------
    mstar : float
        Effective mass m*, kg.
    rstar : float
        Effective radius R*, m.
    estar : float
        Effective modulus E*, Pa.
    speed : float
        Normal approach speed, m/s.
    """
    return (15.0 * mstar * speed**2 / (16.0 * math.sqrt(rstar) * estar)) ** 0.4


def impact(radius, density, youngs_modulus, poisson_ratio, speed, *, restitution=1.0,
           friction=0.0, angle=0.0, target="sphere", steps_per_contact: int = 1000,
           wall_friction=None) -> ImpactResult:
    """Run one impact on the DEM kernels and measure it.

    Parameters
    ----------
    radius, density, youngs_modulus : float
        Sphere radius (m), density (kg/m^3), Young's modulus (Pa).
    poisson_ratio : float
        In (0, 0.5).
    speed : float
        Speed of each sphere (``"sphere"``: the two approach each other, each at ``speed``) or
        of the sphere towards the wall, m/s.
    restitution : float
        Normal coefficient of restitution in (0, 1].
    friction : float
        Sliding friction coefficient (sphere-sphere and sphere-wall).
    wall_friction : float, optional
        Sliding friction of the wall alone (the scene's ``drum.end_wall_friction``); default
        ``friction``.
    angle : float
        Impact angle from the normal, degrees, in [0, 90).
    target : {"sphere", "wall"}
        Two equal spheres, or one sphere on a rigid flat wall.
    steps_per_contact : int
        Time steps per (estimated elastic) contact duration, at least 3. Below about 20 the
        integration error shows in the result (the rebound is too elastic): that is what a
        time-step study measures, not an accurate impact.

    Returns
    -------
    ImpactResult
    """
    for name, value in (("radius", radius), ("density", density),
                        ("youngs_modulus", youngs_modulus), ("speed", speed)):
        check_positive(name, value, exc=ValidationError)
    check_range("poisson_ratio", poisson_ratio, 0.0, 0.5, low_open=True, high_open=True,
                exc=ValidationError)
    check_range("restitution", restitution, 0.0, 1.0, low_open=True, exc=ValidationError)
    check_positive("friction", friction, allow_zero=True, exc=ValidationError)
    if wall_friction is not None:
        check_positive("wall_friction", wall_friction, allow_zero=True, exc=ValidationError)
    check_range("angle", angle, 0.0, 90.0, high_open=True, exc=ValidationError)
    if target not in TARGETS:
        raise ValidationError(f"target = {target!r} is not allowed: use 'sphere' or 'wall'")
    if not is_integer(steps_per_contact) or steps_per_contact < 3:
        raise ValidationError(f"steps_per_contact = {steps_per_contact!r}: an integer >= 3 "
                              "is required")

    mass = density * 4.0 / 3.0 * math.pi * radius**3
    rigid = target == "wall"
    if rigid:
        estar, _ = effective_moduli(youngs_modulus, poisson_ratio, math.inf, poisson_ratio)
        mstar, rstar, vn = mass, radius, speed * math.cos(math.radians(angle))
    else:
        estar, _ = effective_moduli(youngs_modulus, poisson_ratio)
        mstar, rstar, vn = 0.5 * mass, 0.5 * radius, 2.0 * speed * math.cos(math.radians(angle))
    dt = hertz_contact_time(mstar, rstar, estar, vn) / steps_per_contact
    box = 40.0 * radius
    scene = Scene(
        drum=Drum(diameter=box, length=box, axial="walls", wall_friction=float(friction),
                  end_wall_friction=None if wall_friction is None else float(wall_friction)),
        particles=Particles(count=2 if not rigid else 1, diameter=2.0 * radius,
                            density=float(density)),
        material=Material(youngs_modulus=float(youngs_modulus),
                          poisson_ratio=float(poisson_ratio), restitution=float(restitution),
                          friction=float(friction), rolling_friction=0.0),
        run=Run(rpm=1.0, time_step=dt, time_step_fraction=None))
    gap = 1e-4 * radius
    a = math.radians(angle)
    v_n, v_t = speed * math.cos(a), speed * math.sin(a)
    if rigid:
        pos = np.array([[0.0, 0.0, radius + gap]])
        vel = np.array([[v_t, 0.0, -v_n]])
    else:
        zc = 0.5 * box
        pos = np.array([[0.0, 0.0, zc - radius - gap], [0.0, 0.0, zc + radius + gap]])
        vel = np.array([[v_t, 0.0, v_n], [-v_t, 0.0, -v_n]])
    n = pos.shape[0]
    z = np.zeros((n, 3))
    bed = Bed(pos, vel, z.copy(), z.copy(), z.copy(), np.full(n, radius), np.full(n, mass),
              scene=scene)
    prm = make_params(scene, 0.2 * radius,
                      wall_youngs_modulus=math.inf if rigid else None, gravity=0.0)
    assert prm[P_GRAVITY] == 0.0
    state = State(scene, bed, prm=prm, sort_interval=0)  # particles 0 and 1 stay in place

    def overlap():
        if rigid:
            return radius - state.pos[2, 0]
        return 2.0 * radius - (state.pos[2, 1] - state.pos[2, 0])

    prev = overlap()
    t_start = t_end = None
    max_ov = max_f = 0.0
    step = 0
    limit = 50 * steps_per_contact
    while step < limit:
        state.advance(1, dt)
        step += 1
        ov = overlap()
        if ov > 0.0 and t_start is None:
            t_start = (step - 1 + (-prev) / (ov - prev)) * dt
        if ov > 0.0:
            max_ov = max(max_ov, ov)
            max_f = max(max_f, abs(state.frc[2, 0]))
        if ov <= 0.0 and t_start is not None:
            t_end = (step - 1 + prev / (prev - ov)) * dt
            break
        prev = ov
    if t_end is None:
        raise ValidationError("the spheres did not separate within 50 contact times; "
                              "is the restitution too low for a rebound?")
    # a few more steps to be sure the contact (and its damping) is over
    state.advance(5, dt)
    v_after = state.vel[:, 0]
    if rigid:
        vn_out = v_after[2]
        en = vn_out / v_n
        spin = state.omg[1, 0]  # t x n = x x (-z) = +y
    else:
        en = (state.vel[2, 1] - state.vel[2, 0]) / (2.0 * v_n)
        spin = -state.omg[1, 0]  # t x n = x x z = -y
    et = v_after[0] / v_t if v_t != 0.0 else float("nan")
    return ImpactResult(contact_time=float(t_end - t_start), max_overlap=float(max_ov),
                        max_force=float(max_f), normal_restitution=float(en),
                        tangential_restitution=float(et), rebound_spin=float(spin),
                        time_step=float(dt))
