"""Contact forces: Hertz-Mindlin with history, restitution damping, rolling resistance, drum wall.

The contact law is the one LIGGGHTS (``hertz`` + ``tangential history`` + ``rolling_friction
cdt``) and EDEM use, the paper's eqs. 1-2. For an overlap ``delta`` with effective radius ``R*``,
mass ``m*``, Young's modulus ``E*`` and shear modulus ``G*``:

* normal: ``Fn = 4/3 E* sqrt(R*) delta^1.5 + gamma_n v_n`` with ``S_n = 2 E* sqrt(R* delta)``,
  ``gamma_n = 2 sqrt(5/6) |beta| sqrt(S_n m*)``, ``beta = ln e / sqrt(ln^2 e + pi^2)`` (this gives
  the restitution ``e`` exactly for the Hertz spring, independent of the impact speed);
* tangential: a spring ``S_t = 8 G* sqrt(R* delta)`` on the accumulated tangential displacement
  ``xi`` (history, kept per contact, projected onto the contact plane each step), damping
  ``gamma_t`` like ``gamma_n`` with ``S_t``; when ``S_t |xi| > mu |Fn|`` the contact slips:
  ``xi`` is cut back so the force equals the Coulomb limit (``|Fn|`` with its damping part, as
  LIGGGHTS does);
* rolling resistance (constant torque): ``M = -mu_r R* Fn_elastic w_rel / |w_rel|``.

The wall of the drum is an analytic cylinder: the contact of particle ``i`` is at distance
``r = sqrt(x^2 + y^2)`` from the axis, overlap ``r_i + r - R``, the wall moving with ``Omega x``.
End walls (``axial = "walls"``) are the planes ``z = 0`` and ``z = L`` turning with the drum.

Kernels are specialised per feature set by :func:`make_force_kernels` (rolling resistance on/off,
periodic axis / end walls): the flags are compile-time constants of the generated functions, so a
scene pays nothing for physics it does not use.
"""

from __future__ import annotations

import math
from functools import cache, partial

import numpy as np
from numba import njit, prange

from drumctl.scene import GRAVITY

# Indices into the float64 parameter vector ``prm`` shared by all kernels.
P_E_PP, P_G_PP, P_B_PP, P_MU_PP, P_MUR_PP = 0, 1, 2, 3, 4
P_E_W, P_G_W, P_B_W, P_MU_W, P_MUR_W = 5, 6, 7, 8, 9
P_DRUM_R, P_LENGTH, P_GRAVITY, P_SKIN, P_INV_RMIN = 10, 11, 12, 13, 14
P_MU_END = 15
N_PARAMS = 16

FASTMATH = {"contract": True, "arcp": True, "nsz": True}
"""LLVM fast-math flags of the force kernels: fused multiply-adds and reciprocal
multiplication only. No ``nnan``/``ninf``, so NaN checks stay valid; results stay deterministic
(same code, same order), merely not identical to an unfused evaluation. A dict, not a set: the
flags are part of the kernels' on-disk cache key, and a set of strings pickles in an order that
changes from process to process (so the cache would miss)."""

# Contacts are evaluated in blocks of BLOCK, field-major in one scratch vector (see pair_forces).
BLOCK = 64
(F_DX, F_DY, F_DZ, F_RI, F_RJ, F_RSTAR, F_MSTAR, F_VX, F_VY, F_VZ, F_AX, F_AY, F_AZ, F_WX, F_WY,
 F_WZ, F_HX, F_HY, F_HZ, F_FX, F_FY, F_FZ, F_TIX, F_TIY, F_TIZ, F_TJX, F_TJY, F_TJZ,
 F_DELTA) = range(29)
N_FIELDS = 29


def new_block() -> np.ndarray:
    """Scratch for :func:`pair_forces`, filled with harmless values (a padded lane must not
    produce floating-point traps; NaNs there are never read back)."""
    blk = np.zeros(N_FIELDS * BLOCK)
    blk[F_DX * BLOCK:(F_DX + 1) * BLOCK] = 1.0
    return blk


DAMPING_FACTOR = 2.0 * math.sqrt(5.0 / 6.0)


def damping_coefficient(restitution: float) -> float:
    """``2 sqrt(5/6) |beta|`` for a coefficient of restitution in (0, 1].

    Parameters
    ----------
    restitution : float
        Normal coefficient of restitution, (0, 1].
    """
    if restitution >= 1.0:
        return 0.0
    le = math.log(restitution)
    return DAMPING_FACTOR * (-le) / math.sqrt(le * le + math.pi * math.pi)


def effective_moduli(E1, nu1, E2=None, nu2=None):
    """Hertz ``E*`` and Mindlin ``G*`` of two bodies (``E2 = inf`` for a rigid body).

    ``1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2`` and
    ``1/G* = 2 (2 - nu1)(1 + nu1)/E1 + 2 (2 - nu2)(1 + nu2)/E2``.

    Parameters
    ----------
    E1, nu1 : float
        Young's modulus (Pa) and Poisson ratio of the first body.
    E2, nu2 : float, optional
        The same of the second body (default: the first's; ``E2 = inf``: rigid).
    """
    if E2 is None:
        E2, nu2 = E1, nu1
    inv_e = (1.0 - nu1 * nu1) / E1 + ((1.0 - nu2 * nu2) / E2 if math.isfinite(E2) else 0.0)
    inv_g = 2.0 * (2.0 - nu1) * (1.0 + nu1) / E1 + (
        2.0 * (2.0 - nu2) * (1.0 + nu2) / E2 if math.isfinite(E2) else 0.0)
    return 1.0 / inv_e, 1.0 / inv_g


def make_params(scene, skin: float, *, wall_youngs_modulus=None, wall_poisson_ratio=None,
                gravity: float | None = None) -> np.ndarray:
    """The ``prm`` vector of a scene. The drum wall is of the particles' material unless given.

    Parameters
    ----------
    scene : Scene
        The drum and its material.
    skin : float
        Verlet skin, m.
    wall_youngs_modulus, wall_poisson_ratio : float, optional
        The wall's material (default: the particles').
    gravity : float, optional
        m/s^2 (default :data:`drumctl.scene.GRAVITY`).
    """
    mat = scene.material
    prm = np.zeros(N_PARAMS)
    e_pp, g_pp = effective_moduli(mat.youngs_modulus, mat.poisson_ratio)
    e_w, g_w = effective_moduli(
        mat.youngs_modulus, mat.poisson_ratio,
        mat.youngs_modulus if wall_youngs_modulus is None else wall_youngs_modulus,
        mat.poisson_ratio if wall_poisson_ratio is None else wall_poisson_ratio)
    beta = damping_coefficient(mat.restitution)
    prm[P_E_PP], prm[P_G_PP], prm[P_B_PP] = e_pp, g_pp, beta
    prm[P_MU_PP], prm[P_MUR_PP] = mat.friction, mat.rolling_friction
    prm[P_E_W], prm[P_G_W], prm[P_B_W] = e_w, g_w, beta
    prm[P_MU_W], prm[P_MUR_W] = scene.drum.wall_friction, mat.rolling_friction
    prm[P_MU_END] = scene.drum.end_friction
    prm[P_DRUM_R], prm[P_LENGTH] = scene.drum.radius, scene.drum.length
    prm[P_GRAVITY] = GRAVITY if gravity is None else gravity
    prm[P_SKIN] = skin
    prm[P_INV_RMIN] = 1.0 / scene.particles.radius
    return prm


def _source_hash() -> str:
    """Hash of the DEM sources: part of every stable id, so that a kernel cached on disk is
    never reused against other versions of the kernels it calls (numba re-validates a cached
    function against its own file only, not against the files of the kernels it links)."""
    import hashlib
    from pathlib import Path

    h = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


SOURCE_HASH = _source_hash()
"""Hash of the DEM's source files: a result of the DEM is reproducible only by the same sources
(cache keys of DEM runs include it)."""


def factory_njit(tag: str, **options):
    """``njit(cache=True, **options)`` for a kernel built inside a factory, feature set ``tag``.

    numba caches closures on disk, but two things must hold for that to be right and useful:

    * Each feature set gets its own qualified name (``..._walls_r1p0``), hence its own cache
      index file. numba numbers the entries of one index file without a lock, so two processes
      compiling two feature sets of one closure at the same time (a test run beside a sweep)
      can both write entry ``n``; one feature set then loads the other's machine code. This
      happened here: a drum with end walls ran the periodic kernels, and particles left it.
    * Each kernel gets a fixed uuid. numba keys the cache of a closure by a pickle of its
      cells, and a dispatcher pickles with a random uuid, so a kernel that calls another
      factory-made kernel (inlined ones included: use this decorator for them too) would
      miss the cache in every new process. The uuid includes a hash
      of the DEM sources: numba re-validates a cached function against its own file only, not
      against the files of the kernels it links. ``_set_uuid`` is private numba API; without
      it the kernels still work and merely compile once per process.

    Parameters
    ----------
    tag : str
        The feature set, part of the kernel's name.
    **options
        Passed to :func:`numba.njit`.
    """
    options.setdefault("cache", True)

    def wrap(fn):
        fn.__qualname__ = f"{fn.__qualname__}_{tag}"
        disp = njit(**options)(fn)
        try:
            disp._set_uuid(f"drumctl.dem.{SOURCE_HASH}.{fn.__qualname__}")
        except (AttributeError, AssertionError):  # pragma: no cover - other numba versions
            pass
        return disp

    return wrap


@cache
def make_force_kernels(rolling: bool, periodic: bool):
    """Build (once per feature set) the njit contact law and force kernels.

    Parameters
    ----------
    rolling : bool
        Include the rolling-resistance torque.
    periodic : bool
        Periodic axis (minimum image along z) or flat end walls at ``z = 0`` and ``z = L``.

    Returns
    -------
    namespace with ``contact``, ``pair_forces``, ``wall_forces``, ``plane_forces``.
    """
    kernel = partial(factory_njit, f"r{int(rolling)}p{int(periodic)}")

    @kernel(inline="always", fastmath=FASTMATH, error_model="numpy")
    def contact(nx, ny, nz, delta, vx, vy, vz, wx, wy, wz, rstar, mstar, E, G, gtr, bcoef, mu,
                mur, hist, k, dt):
        # n points from the particle to the other body; v is the velocity of the particle's
        # contact point relative to the other body's; w the relative angular velocity.
        # Written without data-dependent branches (selects instead), so that the CPU can
        # overlap the long sqrt/divide chains of consecutive contacts.
        vn = vx * nx + vy * ny + vz * nz              # > 0: approaching
        tx = vx - vn * nx
        ty = vy - vn * ny
        tz = vz - vn * nz
        sq = math.sqrt(rstar * delta)
        fel = (4.0 / 3.0) * E * sq * delta
        gn = bcoef * math.sqrt(2.0 * E * sq * mstar)
        fn = fel + gn * vn
        st = 8.0 * G * sq
        # project the spring onto the current tangent plane (as LIGGGHTS does; the length
        # lost to the projection is second order in the contact's rotation per step)
        hx = hist[k, 0]
        hy = hist[k, 1]
        hz = hist[k, 2]
        hn = hx * nx + hy * ny + hz * nz
        hx = hx - hn * nx + tx * dt
        hy = hy - hn * ny + ty * dt
        hz = hz - hn * nz + tz * dt
        fmax = mu * abs(fn)
        fs2 = st * st * (hx * hx + hy * hy + hz * hz)
        slip = fs2 > fmax * fmax
        # gross slip: the spring is cut back to the Coulomb limit, no damping
        c = fmax / math.sqrt(fs2 + 1e-300)
        c = c if slip else 1.0
        gt = 0.0 if slip else gn * gtr
        hx *= c
        hy *= c
        hz *= c
        ftx = -st * hx - gt * tx
        fty = -st * hy - gt * ty
        ftz = -st * hz - gt * tz
        hist[k, 0] = hx
        hist[k, 1] = hy
        hist[k, 2] = hz
        mrx = 0.0
        mry = 0.0
        mrz = 0.0
        if rolling:
            w = math.sqrt(wx * wx + wy * wy + wz * wz)
            if w > 0.0:
                s = -mur * rstar * fel / w
                mrx = s * wx
                mry = s * wy
                mrz = s * wz
        return (-fn * nx + ftx, -fn * ny + fty, -fn * nz + ftz, ftx, fty, ftz, mrx, mry, mrz)

    @kernel(fastmath=FASTMATH, error_model="numpy")
    def _block_contacts(blk, E, G, gtr, bcoef, mu, mur, dt):
        # The contact law on BLOCK contacts held field-major in ``blk`` (see pair_forces). A
        # fixed trip count, constant field offsets, no branches and no division checks
        # (error_model="numpy") let LLVM turn this loop into SIMD code.
        for q in range(BLOCK):
            dx = blk[F_DX * BLOCK + q]
            dy = blk[F_DY * BLOCK + q]
            dz = blk[F_DZ * BLOCK + q]
            ri = blk[F_RI * BLOCK + q]
            rj = blk[F_RJ * BLOCK + q]
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            inv = 1.0 / d
            nx = dx * inv
            ny = dy * inv
            nz = dz * inv
            rs = ri + rj
            delta = rs - d
            rstar = blk[F_RSTAR * BLOCK + q]
            mstar = blk[F_MSTAR * BLOCK + q]
            ax = blk[F_AX * BLOCK + q]
            ay = blk[F_AY * BLOCK + q]
            az = blk[F_AZ * BLOCK + q]
            # contact-point velocity of i relative to j: v_i - v_j + (r_i w_i + r_j w_j) x n
            vx = blk[F_VX * BLOCK + q] + ay * nz - az * ny
            vy = blk[F_VY * BLOCK + q] + az * nx - ax * nz
            vz = blk[F_VZ * BLOCK + q] + ax * ny - ay * nx
            vn = vx * nx + vy * ny + vz * nz              # > 0: approaching
            tx = vx - vn * nx
            ty = vy - vn * ny
            tz = vz - vn * nz
            sq = math.sqrt(rstar * delta)
            fel = (4.0 / 3.0) * E * sq * delta
            gn = bcoef * math.sqrt(2.0 * E * sq * mstar)
            fn = fel + gn * vn
            st = 8.0 * G * sq
            # project the spring onto the tangent plane, then stretch it by v_t dt
            hx = blk[F_HX * BLOCK + q]
            hy = blk[F_HY * BLOCK + q]
            hz = blk[F_HZ * BLOCK + q]
            hn = hx * nx + hy * ny + hz * nz
            hx = hx - hn * nx + tx * dt
            hy = hy - hn * ny + ty * dt
            hz = hz - hn * nz + tz * dt
            fmax = mu * abs(fn)
            fs = st * math.sqrt(hx * hx + hy * hy + hz * hz)
            # c < 1: gross slip, the spring is cut back to the Coulomb limit, no damping
            c = min(1.0, fmax / (fs + 1e-300))
            gt = gn * gtr * (c >= 1.0)
            hx *= c
            hy *= c
            hz *= c
            ftx = -st * hx - gt * tx
            fty = -st * hy - gt * ty
            ftz = -st * hz - gt * tz
            blk[F_HX * BLOCK + q] = hx
            blk[F_HY * BLOCK + q] = hy
            blk[F_HZ * BLOCK + q] = hz
            blk[F_FX * BLOCK + q] = -fn * nx + ftx
            blk[F_FY * BLOCK + q] = -fn * ny + fty
            blk[F_FZ * BLOCK + q] = -fn * nz + ftz
            cx = ny * ftz - nz * fty
            cy = nz * ftx - nx * ftz
            cz = nx * fty - ny * ftx
            if rolling:
                wx = blk[F_WX * BLOCK + q]
                wy = blk[F_WY * BLOCK + q]
                wz = blk[F_WZ * BLOCK + q]
                s = -mur * rstar * fel / (math.sqrt(wx * wx + wy * wy + wz * wz) + 1e-200)
                mrx = s * wx
                mry = s * wy
                mrz = s * wz
            else:
                mrx = 0.0
                mry = 0.0
                mrz = 0.0
            # torque on i: r_i n x F_t + M_r; on j: (-r_j n) x (-F_t) - M_r
            blk[F_TIX * BLOCK + q] = ri * cx + mrx
            blk[F_TIY * BLOCK + q] = ri * cy + mry
            blk[F_TIZ * BLOCK + q] = ri * cz + mrz
            blk[F_TJX * BLOCK + q] = rj * cx - mrx
            blk[F_TJY * BLOCK + q] = rj * cy - mry
            blk[F_TJZ * BLOCK + q] = rj * cz - mrz
            blk[F_DELTA * BLOCK + q] = delta

    @kernel(fastmath=FASTMATH, error_model="numpy")
    def _collect(i0, i1, base, pos, radius, start, nbr, hist, buf_k, buf_i, prm):
        # Walk rows i0..i1 of the Verlet list without branches; the entries in contact go to
        # buf_k/buf_i from ``base`` on, the others get their history cleared. Returns the count.
        length = prm[P_LENGTH]
        half = 0.5 * length
        nc = base
        for i in range(i0, i1):
            xi = pos[0, i]
            yi = pos[1, i]
            zi = pos[2, i]
            ri = radius[i]
            for k in range(start[i], start[i + 1]):
                j = nbr[k]
                dx = pos[0, j] - xi
                dy = pos[1, j] - yi
                dz = pos[2, j] - zi
                if periodic:
                    dz = dz - length if dz > half else dz
                    dz = dz + length if dz < -half else dz
                rs = ri + radius[j]
                touch = dx * dx + dy * dy + dz * dz < rs * rs
                keep = 1.0 if touch else 0.0
                hist[k, 0] *= keep
                hist[k, 1] *= keep
                hist[k, 2] *= keep
                buf_k[nc] = k
                buf_i[nc] = i
                nc += 1 if touch else 0
        return nc - base

    @kernel(fastmath=FASTMATH, error_model="numpy")
    def _contacts(base, nc, pos, vel, omg, radius, mass, nbr, hist, buf_k, buf_i, blk, frc,
                  trq, prm, dt):
        # Evaluate the contacts buf[base:base+nc] block by block; returns the largest overlap.
        E = prm[P_E_PP]
        G = prm[P_G_PP]
        gtr = math.sqrt(4.0 * G / E)  # sqrt(S_t m*) / sqrt(S_n m*)
        bcoef = prm[P_B_PP]
        mu = prm[P_MU_PP]
        mur = prm[P_MUR_PP]
        length = prm[P_LENGTH]
        half = 0.5 * length
        worst = 0.0
        for b0 in range(base, base + nc, BLOCK):
            m = min(BLOCK, base + nc - b0)
            for q in range(m):
                k = buf_k[b0 + q]
                i = buf_i[b0 + q]
                j = nbr[k]
                dz = pos[2, j] - pos[2, i]
                if periodic:
                    dz = dz - length if dz > half else dz
                    dz = dz + length if dz < -half else dz
                blk[F_DX * BLOCK + q] = pos[0, j] - pos[0, i]
                blk[F_DY * BLOCK + q] = pos[1, j] - pos[1, i]
                blk[F_DZ * BLOCK + q] = dz
                ri = radius[i]
                rj = radius[j]
                mi = mass[i]
                mj = mass[j]
                ms = mi + mj
                rs = ri + rj
                qq = 1.0 / (rs * ms)  # one division for both R* and m*
                blk[F_RI * BLOCK + q] = ri
                blk[F_RJ * BLOCK + q] = rj
                blk[F_RSTAR * BLOCK + q] = ri * rj * ms * qq
                blk[F_MSTAR * BLOCK + q] = mi * mj * rs * qq
                blk[F_VX * BLOCK + q] = vel[0, i] - vel[0, j]
                blk[F_VY * BLOCK + q] = vel[1, i] - vel[1, j]
                blk[F_VZ * BLOCK + q] = vel[2, i] - vel[2, j]
                blk[F_AX * BLOCK + q] = ri * omg[0, i] + rj * omg[0, j]
                blk[F_AY * BLOCK + q] = ri * omg[1, i] + rj * omg[1, j]
                blk[F_AZ * BLOCK + q] = ri * omg[2, i] + rj * omg[2, j]
                if rolling:
                    blk[F_WX * BLOCK + q] = omg[0, i] - omg[0, j]
                    blk[F_WY * BLOCK + q] = omg[1, i] - omg[1, j]
                    blk[F_WZ * BLOCK + q] = omg[2, i] - omg[2, j]
                blk[F_HX * BLOCK + q] = hist[k, 0]
                blk[F_HY * BLOCK + q] = hist[k, 1]
                blk[F_HZ * BLOCK + q] = hist[k, 2]
            _block_contacts(blk, E, G, gtr, bcoef, mu, mur, dt)
            for q in range(m):
                k = buf_k[b0 + q]
                i = buf_i[b0 + q]
                j = nbr[k]
                hist[k, 0] = blk[F_HX * BLOCK + q]
                hist[k, 1] = blk[F_HY * BLOCK + q]
                hist[k, 2] = blk[F_HZ * BLOCK + q]
                fx = blk[F_FX * BLOCK + q]
                fy = blk[F_FY * BLOCK + q]
                fz = blk[F_FZ * BLOCK + q]
                frc[0, i] += fx
                frc[1, i] += fy
                frc[2, i] += fz
                frc[0, j] -= fx
                frc[1, j] -= fy
                frc[2, j] -= fz
                trq[0, i] += blk[F_TIX * BLOCK + q]
                trq[1, i] += blk[F_TIY * BLOCK + q]
                trq[2, i] += blk[F_TIZ * BLOCK + q]
                trq[0, j] += blk[F_TJX * BLOCK + q]
                trq[1, j] += blk[F_TJY * BLOCK + q]
                trq[2, j] += blk[F_TJZ * BLOCK + q]
                worst = max(worst, blk[F_DELTA * BLOCK + q])
        return worst

    @kernel(fastmath=FASTMATH, error_model="numpy")
    def pair_forces(pos, vel, omg, radius, mass, start, nbr, hist, buf_k, buf_i, blk, frc, trq,
                    prm, dt):
        """Add particle-particle forces and torques; returns the largest overlap over the
        smallest radius of the bed (``prm[P_INV_RMIN]``).

        Three stages: (1) walk the Verlet list without branches, collecting the entries in
        contact into ``buf_k``/``buf_i`` and clearing the history of the others; (2) per block
        of :data:`BLOCK` contacts, gather their data into the scratch ``blk`` (length
        ``N_FIELDS * BLOCK``) and evaluate the contact law in SIMD; (3) scatter the forces.
        """
        n = pos.shape[1]
        nc = _collect(0, n, 0, pos, radius, start, nbr, hist, buf_k, buf_i, prm)
        worst = _contacts(0, nc, pos, vel, omg, radius, mass, nbr, hist, buf_k, buf_i, blk, frc,
                          trq, prm, dt)
        return worst * prm[P_INV_RMIN]

    @kernel()
    def zero_forces(f, tq):
        """Set the forces ``f`` and torques ``tq`` of every particle to zero."""
        for i in range(f.shape[1]):
            f[0, i] = 0.0
            f[1, i] = 0.0
            f[2, i] = 0.0
            tq[0, i] = 0.0
            tq[1, i] = 0.0
            tq[2, i] = 0.0

    @kernel()
    def _pair_share(c, T, pos, vel, omg, radius, mass, start, nbr, hist, buf_k, buf_i, blk, f,
                    tq, prm, dt):
        # thread c of T: set f/tq to the pair forces of its rows, the c-th of T ranges holding
        # equal shares of the list; returns the largest overlap over the smallest radius
        n = pos.shape[1]
        total = start[n]
        i0 = np.searchsorted(start[:n + 1], (c * total) // T)
        i1 = n if c == T - 1 else np.searchsorted(start[:n + 1], ((c + 1) * total) // T)
        i0 = min(i0, n)
        i1 = min(max(i1, i0), n)
        zero_forces(f, tq)
        base = start[i0]
        nc = _collect(i0, i1, base, pos, radius, start, nbr, hist, buf_k, buf_i, prm)
        return _contacts(base, nc, pos, vel, omg, radius, mass, nbr, hist, buf_k, buf_i, blk,
                         f, tq, prm, dt) * prm[P_INV_RMIN]

    @kernel()
    def add_thread_forces(i0, i1, frc, trq, frc_t, trq_t):
        """Add the other threads' buffers ``frc_t``/``trq_t`` to ``frc``/``trq`` for particles
        i0..i1, in a fixed order (so a run is reproducible for a given thread count)."""
        for i in range(i0, i1):
            for t in range(frc_t.shape[0]):
                frc[0, i] += frc_t[t, 0, i]
                frc[1, i] += frc_t[t, 1, i]
                frc[2, i] += frc_t[t, 2, i]
                trq[0, i] += trq_t[t, 0, i]
                trq[1, i] += trq_t[t, 1, i]
                trq[2, i] += trq_t[t, 2, i]

    @kernel(parallel=True)
    def pair_forces_parallel(pos, vel, omg, radius, mass, start, nbr, hist, buf_k, buf_i,
                             blk_t, frc_t, trq_t, red, frc, trq, prm, dt):
        """:func:`pair_forces` on ``T = red.shape[0]`` threads; sets ``frc``/``trq``.

        The particles are cut into T ranges holding equal shares of the list. Thread 0 puts
        its forces in ``frc``/``trq``, thread ``c > 0`` in its own buffers
        ``frc_t[c - 1]``/``trq_t[c - 1]``, which are then added by :func:`add_thread_forces`.
        """
        n = pos.shape[1]
        T = red.shape[0]
        for c in prange(T):
            f = frc if c == 0 else frc_t[c - 1]
            tq = trq if c == 0 else trq_t[c - 1]
            red[c] = _pair_share(c, T, pos, vel, omg, radius, mass, start, nbr, hist, buf_k,
                                 buf_i, blk_t[c], f, tq, prm, dt)
        chunk = (n + T - 1) // T
        for c in prange(T):
            add_thread_forces(c * chunk, min(n, (c + 1) * chunk), frc, trq, frc_t, trq_t)
        worst = 0.0
        for c in range(T):
            worst = max(worst, red[c])
        return worst

    @kernel(inline="always")
    def _wall_contact(i, nx, ny, nz, delta, wvx, wvy, wvz, wall_w, pos, vel, omg, radius, mass,
                      hist, frc, trq, E, G, bcoef, mu, mur, dt):
        ri = radius[i]
        ax = ri * omg[0, i]
        ay = ri * omg[1, i]
        az = ri * omg[2, i]
        vx = vel[0, i] + ay * nz - az * ny - wvx
        vy = vel[1, i] + az * nx - ax * nz - wvy
        vz = vel[2, i] + ax * ny - ay * nx - wvz
        (gx, gy, gz, tx, ty, tz, rx, ry, rz) = contact(
            nx, ny, nz, delta, vx, vy, vz, omg[0, i], omg[1, i], omg[2, i] - wall_w,
            ri, mass[i], E, G, math.sqrt(4.0 * G / E), bcoef, mu, mur, hist, i, dt)
        frc[0, i] += gx
        frc[1, i] += gy
        frc[2, i] += gz
        trq[0, i] += ri * (ny * tz - nz * ty) + rx
        trq[1, i] += ri * (nz * tx - nx * tz) + ry
        trq[2, i] += ri * (nx * ty - ny * tx) + rz

    @kernel()
    def plane_forces(i, side, pos, vel, omg, radius, mass, hist, frc, trq, prm, wall_w, dt):
        """Contact of particle ``i`` with the end wall ``z = 0`` (side 0) or ``z = L`` (side 1).

        Returns the overlap / radius (0 without contact; the history is then cleared).
        """
        ri = radius[i]
        if side == 0:
            delta = ri - pos[2, i]
            nz = -1.0
            zw = 0.0
        else:
            zw = prm[P_LENGTH]
            delta = pos[2, i] + ri - zw
            nz = 1.0
        if delta <= 0.0:
            hist[i, 0] = 0.0
            hist[i, 1] = 0.0
            hist[i, 2] = 0.0
            return 0.0
        # the wall point under the particle moves with the drum: Omega z x (x, y)
        _wall_contact(i, 0.0, 0.0, nz, delta, -wall_w * pos[1, i], wall_w * pos[0, i], 0.0,
                      wall_w, pos, vel, omg, radius, mass, hist, frc, trq, prm[P_E_W],
                      prm[P_G_W], prm[P_B_W], prm[P_MU_END], prm[P_MUR_W], dt)
        return delta / ri

    @kernel()
    def _walls(i0, i1, pos, vel, omg, radius, mass, hist_c, hist_lo, hist_hi, frc, trq, prm,
               wall_w, dt):
        # drum-wall forces on particles i0..i1; returns the largest overlap / radius
        R = prm[P_DRUM_R]
        length = prm[P_LENGTH]
        E = prm[P_E_W]
        G = prm[P_G_W]
        bcoef = prm[P_B_W]
        mu = prm[P_MU_W]
        mur = prm[P_MUR_W]
        worst = 0.0
        for i in range(i0, i1):
            ri = radius[i]
            x = pos[0, i]
            y = pos[1, i]
            r2 = x * x + y * y
            lim = R - ri
            if r2 > lim * lim:
                r = math.sqrt(r2)
                delta = r + ri - R
                nx = x / r
                ny = y / r
                ov = delta / ri
                if ov > worst:
                    worst = ov
                _wall_contact(i, nx, ny, 0.0, delta, -wall_w * R * ny, wall_w * R * nx, 0.0,
                              wall_w, pos, vel, omg, radius, mass, hist_c, frc, trq, E, G,
                              bcoef, mu, mur, dt)
            else:
                hist_c[i, 0] = 0.0
                hist_c[i, 1] = 0.0
                hist_c[i, 2] = 0.0
            if not periodic:
                # most particles touch neither end wall: a cheap test before the call
                z = pos[2, i]
                if z < ri:
                    ov = plane_forces(i, 0, pos, vel, omg, radius, mass, hist_lo, frc, trq,
                                      prm, wall_w, dt)
                    worst = max(worst, ov)
                else:
                    hist_lo[i, 0] = 0.0
                    hist_lo[i, 1] = 0.0
                    hist_lo[i, 2] = 0.0
                if z > length - ri:
                    ov = plane_forces(i, 1, pos, vel, omg, radius, mass, hist_hi, frc, trq,
                                      prm, wall_w, dt)
                    worst = max(worst, ov)
                else:
                    hist_hi[i, 0] = 0.0
                    hist_hi[i, 1] = 0.0
                    hist_hi[i, 2] = 0.0
        return worst

    @kernel()
    def wall_forces(pos, vel, omg, radius, mass, hist_c, hist_lo, hist_hi, frc, trq, prm,
                    wall_w, dt):
        """Add drum-wall forces (cylinder, and end walls unless periodic).

        Returns the largest overlap / radius.
        """
        return _walls(0, pos.shape[1], pos, vel, omg, radius, mass, hist_c, hist_lo, hist_hi,
                      frc, trq, prm, wall_w, dt)

    @kernel(parallel=True)
    def wall_forces_parallel(pos, vel, omg, radius, mass, hist_c, hist_lo, hist_hi, frc, trq,
                             prm, wall_w, dt, red):
        """:func:`wall_forces` on ``red.shape[0]`` threads (each particle is its own)."""
        n = pos.shape[1]
        T = red.shape[0]
        chunk = (n + T - 1) // T
        for c in prange(T):
            red[c] = _walls(c * chunk, min(n, (c + 1) * chunk), pos, vel, omg, radius, mass,
                            hist_c, hist_lo, hist_hi, frc, trq, prm, wall_w, dt)
        worst = 0.0
        for c in range(T):
            worst = max(worst, red[c])
        return worst

    @kernel(parallel=True)
    def forces_parallel(pos, vel, omg, radius, mass, start, nbr, hist, buf_k, buf_i, hist_c,
                        hist_lo, hist_hi, blk_t, frc_t, trq_t, red, frc, trq, prm, wall_w, dt):
        """Pair and wall forces on ``T = red.shape[0]`` threads in one parallel region.

        Thread ``c`` takes the pairs of its share of the list (as :func:`pair_forces_parallel`)
        and the walls of the c-th of T equal particle ranges, all into its own buffer (thread
        0: ``frc``/``trq``). The buffers are left for the caller to add with
        :func:`add_thread_forces` in the region that uses the forces next, so that a step
        opens as few parallel regions as it can. Returns the largest overlap over the radius.
        """
        n = pos.shape[1]
        T = red.shape[0]
        chunk = (n + T - 1) // T
        for c in prange(T):
            f = frc if c == 0 else frc_t[c - 1]
            tq = trq if c == 0 else trq_t[c - 1]
            w = _pair_share(c, T, pos, vel, omg, radius, mass, start, nbr, hist, buf_k, buf_i,
                            blk_t[c], f, tq, prm, dt)
            red[c] = max(w, _walls(c * chunk, min(n, (c + 1) * chunk), pos, vel, omg, radius,
                                   mass, hist_c, hist_lo, hist_hi, f, tq, prm, wall_w, dt))
        worst = 0.0
        for c in range(T):
            worst = max(worst, red[c])
        return worst

    class Kernels:
        pass

    ns = Kernels()
    ns.contact = contact
    ns.pair_forces = pair_forces
    ns.wall_forces = wall_forces
    ns.pair_forces_parallel = pair_forces_parallel
    ns.forces_parallel = forces_parallel
    ns.add_thread_forces = add_thread_forces
    ns.zero_forces = zero_forces
    ns.wall_forces_parallel = wall_forces_parallel
    ns.plane_forces = plane_forces
    ns.collect = _collect  # the stages of pair_forces, for studies/bench_stages.py
    ns.contacts = _contacts
    ns.rolling = rolling
    ns.periodic = periodic
    return ns
