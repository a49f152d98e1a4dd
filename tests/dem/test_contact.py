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
    closure = inspect.getclosurevars(k.pair_forces.py_func).nonlocals
    block = inspect.getclosurevars(closure["_contacts"].py_func).nonlocals["_block_contacts"]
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
