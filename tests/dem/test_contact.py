"""The two evaluations of the contact law agree: the scalar one (drum wall, end walls) and the
SIMD block one (particle pairs).

Both implement the same Hertz-Mindlin law with history, damping and rolling resistance, written
twice for speed; a change to one that is not made to the other must fail here.
"""

import inspect
import math

import numpy as np
import pytest

from drumctl.dem.contact import (
    BLOCK,
    F_AX,
    F_DX,
    F_FX,
    F_HX,
    F_MSTAR,
    F_RI,
    F_RJ,
    F_RSTAR,
    F_TIX,
    F_TJX,
    F_VX,
    F_WX,
    damping_coefficient,
    effective_moduli,
    make_force_kernels,
    new_block,
)

E, G = effective_moduli(1e7, 0.3)
GTR = math.sqrt(4.0 * G / E)
BETA = damping_coefficient(0.5)
MU, MUR, DT = 0.3, 0.05, 2e-5


def _py(kernel):
    return getattr(kernel, "py_func", kernel)


def _field(blk, f, values):
    blk[f * BLOCK:f * BLOCK + values.shape[0]] = values


def _vec(blk, f0, v):
    for c in range(3):
        _field(blk, f0 + c, v[:, c])


def random_contacts(rng, n=BLOCK):
    ri = rng.uniform(1e-3, 3e-3, n)
    rj = rng.uniform(1e-3, 3e-3, n)
    mi = 2500 * 4 / 3 * np.pi * ri**3
    mj = 2500 * 4 / 3 * np.pi * rj**3
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    delta = rng.uniform(1e-7, 0.02, n) * np.minimum(ri, rj)
    d = (ri + rj - delta)[:, None] * normal  # vector from i to j
    v = rng.normal(scale=0.3, size=(n, 3))   # v_i - v_j
    wi = rng.normal(scale=50.0, size=(n, 3))
    wj = rng.normal(scale=50.0, size=(n, 3))
    wj[: n // 8] = wi[: n // 8]  # no relative spin: no rolling torque
    # springs from nothing to beyond the Coulomb limit: sticking and gross slip both occur
    hist = rng.normal(size=(n, 3)) * rng.uniform(0.0, 3e-5, n)[:, None]
    return dict(ri=ri, rj=rj, mi=mi, mj=mj, n=normal, delta=delta, d=d, v=v, wi=wi, wj=wj,
                hist=hist)


@pytest.mark.parametrize("rolling", [True, False])
def test_block_and_scalar_contact_law_agree(rolling):
    k = make_force_kernels(rolling, True)
    # the Python functions behind the kernels (the kernels themselves under NUMBA_DISABLE_JIT)
    closure = inspect.getclosurevars(_py(k.pair_forces)).nonlocals
    block = inspect.getclosurevars(_py(closure["_contacts"])).nonlocals["_block_contacts"]
    rng = np.random.default_rng(11)
    c = random_contacts(rng)
    rstar = c["ri"] * c["rj"] / (c["ri"] + c["rj"])
    mstar = c["mi"] * c["mj"] / (c["mi"] + c["mj"])
    a = c["ri"][:, None] * c["wi"] + c["rj"][:, None] * c["wj"]
    blk = new_block()
    _vec(blk, F_DX, c["d"])
    _field(blk, F_RI, c["ri"])
    _field(blk, F_RJ, c["rj"])
    _field(blk, F_RSTAR, rstar)
    _field(blk, F_MSTAR, mstar)
    _vec(blk, F_VX, c["v"])
    _vec(blk, F_AX, a)
    _vec(blk, F_WX, c["wi"] - c["wj"])
    _vec(blk, F_HX, c["hist"])
    block(blk, E, G, GTR, BETA, MU, MUR, DT)

    slipped = 0
    for q in range(BLOCK):
        nx, ny, nz = c["n"][q]
        # the scalar law takes the contact-point velocity v + a x n
        vc = c["v"][q] + np.cross(a[q], c["n"][q])
        w = c["wi"][q] - c["wj"][q]
        hist = c["hist"][q:q + 1].copy()
        fx, fy, fz, tx, ty, tz, mx, my, mz = k.contact(
            nx, ny, nz, c["delta"][q], *vc, *w, rstar[q], mstar[q], E, G, GTR, BETA, MU, MUR,
            hist, 0, DT)
        ft = np.array([tx, ty, tz])
        torque_i = c["ri"][q] * np.cross(c["n"][q], ft) + np.array([mx, my, mz])
        torque_j = c["rj"][q] * np.cross(c["n"][q], ft) - np.array([mx, my, mz])
        got = {
            "force": [blk[(F_FX + i) * BLOCK + q] for i in range(3)],
            "torque_i": [blk[(F_TIX + i) * BLOCK + q] for i in range(3)],
            "torque_j": [blk[(F_TJX + i) * BLOCK + q] for i in range(3)],
            "history": [blk[(F_HX + i) * BLOCK + q] for i in range(3)],
        }
        want = {"force": [fx, fy, fz], "torque_i": torque_i, "torque_j": torque_j,
                "history": hist[0]}
        for name in got:
            scale = max(np.abs(want[name]).max(), 1e-300)
            np.testing.assert_allclose(got[name], want[name], rtol=0, atol=1e-11 * scale,
                                       err_msg=f"contact {q}: {name}")
        # gross slip: the tangential force sits on the Coulomb limit mu |Fn|
        limit = MU * abs(np.dot([fx, fy, fz], c["n"][q]))
        slipped += abs(np.linalg.norm(ft) - limit) < 1e-9 * limit
    assert 5 < slipped < BLOCK - 5  # both branches of the Coulomb limit were compared


# ---------------------------------------------------------------------- constants and walls
# The references below are the textbook formulas written out here, independently of the
# package: Hertz E* and Mindlin G* (Johnson, Contact Mechanics, ch. 4 and 7) and the damping of
# LIGGGHTS' hertz model, gamma = 2 sqrt(5/6) beta sqrt(S m*), beta = -ln e / sqrt(ln^2 e + pi^2).

def textbook_estar(E1, nu1, E2, nu2):
    # 1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2; a rigid body (E = inf) adds nothing
    return 1.0 / ((1.0 - nu1**2) / E1 + (0.0 if math.isinf(E2) else (1.0 - nu2**2) / E2))


def textbook_gstar(E1, nu1, E2, nu2):
    # 1/G* = (2 - nu1)/G1 + (2 - nu2)/G2 with G = E / (2 (1 + nu))
    G1 = E1 / (2.0 * (1.0 + nu1))
    G2 = E2 / (2.0 * (1.0 + nu2))
    return 1.0 / ((2.0 - nu1) / G1 + (0.0 if math.isinf(E2) else (2.0 - nu2) / G2))


def textbook_beta(e):
    return -math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2)


@pytest.mark.parametrize("E1, nu1, E2, nu2", [(1e7, 0.3, 1e7, 0.3), (2e9, 0.3, 7e10, 0.25),
                                              (4.8e10, 0.2, math.inf, 0.3)])
def test_effective_moduli_are_the_textbook_hertz_and_mindlin_moduli(E1, nu1, E2, nu2):
    e, g = effective_moduli(E1, nu1, E2, nu2)
    assert e == pytest.approx(textbook_estar(E1, nu1, E2, nu2), rel=1e-14)
    assert g == pytest.approx(textbook_gstar(E1, nu1, E2, nu2), rel=1e-14)
    if E2 == E1 and nu2 == nu1:
        assert effective_moduli(E1, nu1) == (e, g)
    # two equal bodies of steel-like nu = 0.3: E* = E / (2 (1 - 0.09)) exactly
    assert effective_moduli(1.82, 0.3)[0] == pytest.approx(1.0, rel=1e-14)


@pytest.mark.parametrize("e", [0.1, 0.5, 0.8, 0.99])
def test_damping_coefficient_is_the_liggghts_hertz_damping(e):
    assert damping_coefficient(e) == pytest.approx(2.0 * math.sqrt(5.0 / 6.0) * textbook_beta(e),
                                                   rel=1e-14)
    assert damping_coefficient(1.0) == 0.0


def _one_particle(pos, r=1.5e-3, density=2500.0):
    m = density * 4.0 / 3.0 * math.pi * r**3
    arrays = dict(pos=np.array(pos, dtype=float).reshape(3, 1), vel=np.zeros((3, 1)),
                  omg=np.zeros((3, 1)), radius=np.array([r]), mass=np.array([m]),
                  hist_c=np.zeros((1, 3)), hist_lo=np.zeros((1, 3)), hist_hi=np.zeros((1, 3)),
                  frc=np.zeros((3, 1)), trq=np.zeros((3, 1)))
    return arrays, r, m


def _wall_call(k, a, prm, wall_w, dt):
    return k.wall_forces(a["pos"], a["vel"], a["omg"], a["radius"], a["mass"], a["hist_c"],
                         a["hist_lo"], a["hist_hi"], a["frc"], a["trq"], prm, wall_w, dt)


def _hand_sticking_contact(E, G, e, r, m, delta, slide, dt):
    """Normal and tangential force (magnitudes) on a particle at rest pressed by ``delta`` into
    a wall whose surface slides by at ``slide`` m/s, first step of the contact (no spring yet):
    Fn = 4/3 E* sqrt(R*) delta^1.5; F_t = S_t slide dt + gamma_t slide, along the wall."""
    st = 8.0 * G * math.sqrt(r * delta)
    gamma_t = 2.0 * math.sqrt(5.0 / 6.0) * textbook_beta(e) * math.sqrt(st * m)
    return 4.0 / 3.0 * E * math.sqrt(r) * delta**1.5, st * slide * dt + gamma_t * slide


@pytest.mark.parametrize("wall_w", [2.0, -3.0])
def test_drum_wall_drags_a_particle_along_its_motion(wall_w):
    """One particle at rest touching the cylinder at +x; the wall there moves along +y for
    Omega > 0 (Omega z x R x): the friction force points along the wall's motion, the normal
    force towards the axis, and the torque turns the particle with the drum."""
    from drumctl.dem.contact import P_DRUM_R, make_params
    from drumctl.scene import Scene

    scene = Scene()
    mat = scene.material
    prm = make_params(scene, skin=3e-4)
    R = prm[P_DRUM_R]
    delta, dt = 2e-5, 1e-6
    k = make_force_kernels(False, True)
    a, r, m = _one_particle([R - 1.5e-3 + delta, 0.0, 0.006])
    worst = _wall_call(k, a, prm, wall_w, dt)
    E = textbook_estar(mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus,
                       mat.poisson_ratio)
    G = textbook_gstar(mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus,
                       mat.poisson_ratio)
    fn, ft = _hand_sticking_contact(E, G, mat.restitution, r, m, delta, abs(wall_w) * R, dt)
    assert ft < scene.drum.wall_friction * fn  # sticking: the formulas above hold
    np.testing.assert_allclose(a["frc"][:, 0], [-fn, math.copysign(ft, wall_w), 0.0],
                               rtol=1e-9, atol=1e-12 * fn)
    # torque r n x F_t about the particle's centre: +z for a wall moving along +y at +x
    np.testing.assert_allclose(a["trq"][:, 0], [0.0, 0.0, r * math.copysign(ft, wall_w)],
                               rtol=1e-9, atol=1e-15)
    assert worst == pytest.approx(delta / r, rel=1e-6)
    # the threaded wall kernel: same force, same overlap
    b = _one_particle([R - 1.5e-3 + delta, 0.0, 0.006])[0]
    w_t = k.wall_forces_parallel(b["pos"], b["vel"], b["omg"], b["radius"], b["mass"],
                                 b["hist_c"], b["hist_lo"], b["hist_hi"], b["frc"], b["trq"],
                                 prm, wall_w, dt, np.zeros(2))
    assert w_t == worst and np.array_equal(b["frc"], a["frc"])


def test_walls_clear_the_springs_of_contacts_that_ended():
    from drumctl.dem.contact import make_params
    from drumctl.scene import Scene

    prm = make_params(Scene(), skin=3e-4)
    a, _, _ = _one_particle([0.01, 0.0, 0.008])  # inside the drum, touching nothing
    for h in ("hist_c", "hist_lo", "hist_hi"):
        a[h][:] = 1e-6
    assert _wall_call(make_force_kernels(False, False), a, prm, 1.0, 1e-6) == 0.0
    for h in ("hist_c", "hist_lo", "hist_hi"):
        assert not a[h].any(), h
    assert not a["frc"].any() and not a["trq"].any()


def test_end_wall_without_contact_clears_the_spring():
    from drumctl.dem.contact import make_params
    from drumctl.scene import Scene

    prm = make_params(Scene(), skin=3e-4)
    a, _, _ = _one_particle([0.0, 0.0, 0.005])
    a["hist_lo"][:] = 1e-6
    got = make_force_kernels(False, False).plane_forces(
        0, 0, a["pos"], a["vel"], a["omg"], a["radius"], a["mass"], a["hist_lo"], a["frc"],
        a["trq"], prm, 1.0, 1e-6)
    assert got == 0.0 and not a["hist_lo"].any() and not a["frc"].any()


@pytest.mark.parametrize("side", [0, 1])
def test_end_wall_drags_a_particle_along_its_motion(side):
    """One particle at rest at (x0, 0) touching an end wall: the wall point under it moves at
    Omega x0 along +y. Friction along +y, normal force back into the drum."""
    from drumctl.dem.contact import P_LENGTH, make_params
    from drumctl.scene import Scene

    scene = Scene()
    mat = scene.material
    prm = make_params(scene, skin=3e-4)
    L = prm[P_LENGTH]
    x0, wall_w, delta, dt = 0.02, 1.0, 2e-5, 1e-6
    z = 1.5e-3 - delta if side == 0 else L - 1.5e-3 + delta
    k = make_force_kernels(False, False)
    a, r, m = _one_particle([x0, 0.0, z])
    _wall_call(k, a, prm, wall_w, dt)
    E = textbook_estar(mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus,
                       mat.poisson_ratio)
    G = textbook_gstar(mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus,
                       mat.poisson_ratio)
    fn, ft = _hand_sticking_contact(E, G, mat.restitution, r, m, delta, wall_w * x0, dt)
    assert ft < scene.drum.wall_friction * fn
    np.testing.assert_allclose(a["frc"][:, 0], [0.0, ft, fn if side == 0 else -fn],
                               rtol=1e-9, atol=1e-12 * fn)


def test_pair_contact_with_the_scene_parameters_by_hand():
    """Two equal particles touching along x, i sliding past j along +y: the pair kernel with
    the scene's parameter vector gives Hertz repulsion and a tangential force against the
    sliding, of the textbook E*, G* and damping (R* = r/2, m* = m/2)."""
    from drumctl.dem.contact import make_params
    from drumctl.scene import Scene

    scene = Scene()
    mat = scene.material
    prm = make_params(scene, skin=3e-4)
    r, delta, u, dt = 1.5e-3, 2e-5, 1e-3, 1e-6
    m = 2500.0 * 4.0 / 3.0 * math.pi * r**3
    pos = np.array([[0.0, 2 * r - delta], [0.0, 0.0], [0.006, 0.006]])
    vel = np.array([[0.0, 0.0], [u, 0.0], [0.0, 0.0]])
    z2 = np.zeros((3, 2))
    frc, trq = z2.copy(), z2.copy()
    k = make_force_kernels(False, True)
    worst = k.pair_forces(pos, vel, z2.copy(), np.full(2, r), np.full(2, m),
                          np.array([0, 1, 1]), np.array([1]), np.zeros((1, 3)),
                          np.zeros(1, np.int64), np.zeros(1, np.int64), new_block(), frc, trq,
                          prm, dt)
    args = (mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus, mat.poisson_ratio)
    E, G = textbook_estar(*args), textbook_gstar(*args)
    rstar, mstar = r / 2, m / 2
    fn = 4.0 / 3.0 * E * math.sqrt(rstar) * delta**1.5
    st = 8.0 * G * math.sqrt(rstar * delta)
    ft = (st * dt + 2.0 * math.sqrt(5.0 / 6.0) * textbook_beta(mat.restitution)
          * math.sqrt(st * mstar)) * u
    assert ft < mat.friction * fn  # sticking
    np.testing.assert_allclose(frc[:, 0], [-fn, -ft, 0.0], rtol=1e-9, atol=1e-12 * fn)
    np.testing.assert_allclose(frc[:, 1], [fn, ft, 0.0], rtol=1e-9, atol=1e-12 * fn)
    # both particles are turned alike by the friction pair: r n x F_t on i, (-r n) x (-F_t)
    np.testing.assert_allclose(trq[2], [-r * ft, -r * ft], rtol=1e-9)
    assert worst == pytest.approx(delta / r, rel=1e-6)


def test_rolling_resistance_at_the_drum_wall_by_hand():
    """A particle pressed into the cylinder at +x spinning about the normal (x): its contact
    point does not slide, so the only torque is the rolling resistance
    -mu_r R* Fn_elastic w / |w|, with R* = r and the wall's mu_r."""
    from drumctl.dem.contact import P_DRUM_R, make_params
    from drumctl.scene import Scene

    scene = Scene().updated(material={"rolling_friction": 0.02})
    mat = scene.material
    prm = make_params(scene, skin=3e-4)
    delta, spin = 2e-5, 30.0
    a, r, _ = _one_particle([prm[P_DRUM_R] - 1.5e-3 + delta, 0.0, 0.006])
    a["omg"][0, 0] = spin
    _wall_call(make_force_kernels(True, True), a, prm, 0.0, 1e-6)
    args = (mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus, mat.poisson_ratio)
    fel = 4.0 / 3.0 * textbook_estar(*args) * math.sqrt(r) * delta**1.5
    np.testing.assert_allclose(a["trq"][:, 0], [-0.02 * r * fel, 0.0, 0.0], rtol=1e-9,
                               atol=1e-15)
    np.testing.assert_allclose(a["frc"][:, 0], [-fel, 0.0, 0.0], rtol=1e-9, atol=1e-12 * fel)


def _hand_pair_law(n, delta, vc, w_rel, ri, rj, mi, mj, E, G, e, mur, dt):
    """The contact law written out for the first step of a sticking contact (no spring yet):
    F_i = -(4/3 E* sqrt(R*) d^1.5 + gamma_n v_n) n - (S_t dt + gamma_t) v_t, and the torques
    r n x F_t +- M_r with M_r = -mu_r R* Fn_el w / |w|."""
    rstar, mstar = ri * rj / (ri + rj), mi * mj / (mi + mj)
    b = 2.0 * math.sqrt(5.0 / 6.0) * textbook_beta(e)
    vn = vc @ n
    vt = vc - vn * n
    fel = 4.0 / 3.0 * E * math.sqrt(rstar) * delta**1.5
    sn, st = 2.0 * E * math.sqrt(rstar * delta), 8.0 * G * math.sqrt(rstar * delta)
    fn = fel + b * math.sqrt(sn * mstar) * vn
    ft = -(st * dt + b * math.sqrt(st * mstar)) * vt
    mr = -mur * rstar * fel * w_rel / np.linalg.norm(w_rel)
    return -fn * n + ft, ri * np.cross(n, ft) + mr, rj * np.cross(n, ft) - mr, fn, ft


def test_several_pair_contacts_in_one_block_by_hand():
    """Five pairs of unequal particles, each in contact along its own direction, with sliding,
    approach, spins and rolling resistance, evaluated in one call of the pair kernel (so that
    every lane of the block is used, not only the first) with the scene's parameter vector."""
    from drumctl.dem.contact import make_params
    from drumctl.scene import Scene

    scene = Scene().updated(material={"rolling_friction": 0.02})
    mat = scene.material
    prm = make_params(scene, skin=3e-4)
    length = scene.drum.length
    rng = np.random.default_rng(5)
    P = 5
    n_all, pos, vel, omg, radius = [], np.zeros((3, 2 * P)), np.zeros((3, 2 * P)), \
        np.zeros((3, 2 * P)), np.zeros(2 * P)
    for p in range(P):
        ri, rj = rng.uniform(1e-3, 2e-3, 2)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        delta = rng.uniform(1e-5, 3e-5)
        ci = np.array([0.02 * (p - 2), 0.01 * (p % 2), 0.008])
        if p >= P - 2:  # two pairs across the periodic ends z = 0 and z = L
            n[2] = -abs(n[2]) if p == P - 1 else abs(n[2])
            ci[2] = 0.0005 if p == P - 1 else length - 0.0005
        pos[:, 2 * p], pos[:, 2 * p + 1] = ci, ci + (ri + rj - delta) * n
        pos[2, 2 * p + 1] %= length
        vel[:, 2 * p], vel[:, 2 * p + 1] = rng.normal(scale=1e-4, size=(2, 3))
        omg[:, 2 * p], omg[:, 2 * p + 1] = rng.normal(scale=0.1, size=(2, 3))
        radius[2 * p], radius[2 * p + 1] = ri, rj
        n_all.append((n, delta))
    mass = 2500.0 * 4.0 / 3.0 * math.pi * radius**3
    start = np.repeat(np.arange(P + 1), 2)[1:2 * P + 2]  # row 2p holds j = 2p + 1
    nbr = 2 * np.arange(P) + 1
    frc, trq = np.zeros((3, 2 * P)), np.zeros((3, 2 * P))
    dt = 1e-6
    k = make_force_kernels(True, True)
    springs = np.zeros((P, 3))
    worst = k.pair_forces(pos, vel, omg, radius, mass, start, nbr, springs,
                          np.zeros(P, np.int64), np.zeros(P, np.int64), new_block(), frc, trq,
                          prm, dt)
    # the largest overlap over the bed's smallest radius (the scene's, in prm)
    assert worst == pytest.approx(max(d for _, d in n_all) / scene.particles.radius, rel=1e-9)
    for T in (2, 3):  # the threaded kernel splits the list and adds the same forces
        f_t, t_t = np.zeros((3, 2 * P)), np.zeros((3, 2 * P))
        w_t = k.pair_forces_parallel(
            pos, vel, omg, radius, mass, start, nbr, np.zeros((P, 3)), np.zeros(P, np.int64),
            np.zeros(P, np.int64), np.stack([new_block()] * T), np.zeros((T - 1, 3, 2 * P)),
            np.zeros((T - 1, 3, 2 * P)), np.zeros(T), f_t, t_t, prm, dt)
        assert w_t == pytest.approx(worst, rel=1e-12)
        np.testing.assert_allclose(f_t, frc, rtol=1e-12, atol=1e-12 * np.abs(frc).max())
        np.testing.assert_allclose(t_t, trq, rtol=1e-12, atol=1e-12 * np.abs(trq).max())
    args = (mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus, mat.poisson_ratio)
    E, G = textbook_estar(*args), textbook_gstar(*args)
    for p, (n, delta) in enumerate(n_all):
        i, j = 2 * p, 2 * p + 1
        vc = vel[:, i] - vel[:, j] + np.cross(radius[i] * omg[:, i] + radius[j] * omg[:, j], n)
        f, ti, tj, fn, ft = _hand_pair_law(n, delta, vc, omg[:, i] - omg[:, j], radius[i],
                                           radius[j], mass[i], mass[j], E, G, mat.restitution,
                                           0.02, dt)
        assert np.linalg.norm(ft) < mat.friction * abs(fn)  # sticking
        # the spring starts from nothing and is stretched by the tangential slip v_t dt
        vt = vc - (vc @ n) * n
        np.testing.assert_allclose(springs[p], vt * dt, rtol=1e-9, atol=1e-12 * dt,
                                   err_msg=f"spring of pair {p}")
        scale = np.abs(f).max()
        np.testing.assert_allclose(frc[:, i], f, rtol=0, atol=1e-9 * scale, err_msg=f"pair {p}")
        np.testing.assert_allclose(frc[:, j], -f, rtol=0, atol=1e-9 * scale)
        tscale = np.abs(ti).max() + np.abs(tj).max()
        np.testing.assert_allclose(trq[:, i], ti, rtol=0, atol=1e-9 * tscale)
        np.testing.assert_allclose(trq[:, j], tj, rtol=0, atol=1e-9 * tscale)
