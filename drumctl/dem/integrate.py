"""Velocity-Verlet time stepping of translation and rotation, many steps per kernel call.

One step (``dt`` may differ between steps; the last step of a call may be shorter so that a
sample falls exactly on its drum angle)::

    v += dt/2 (F/m + g);  w += dt/2 T/I;  x += dt v         (kick, drift)
    rebuild the Verlet list if a particle moved more than skin/2 since the last build
    F, T = contacts(x, v, w)                                (wall moving at Omega(t + dt))
    v += dt/2 (F/m + g);  w += dt/2 T/I                     (kick)

The drum speed changes linearly in time within a call, ``Omega(t) = omega0 + alpha t``, which is
how speed ramps are followed. Nothing is allocated inside the loop: the caller owns every array
(see :class:`drumctl.dem.engine.State`). If a rebuild needs more list capacity than the caller
gave, the call stops *between* the drift and the force evaluation and returns
:data:`STATUS_CAPACITY`; the caller grows the arrays and calls again with ``resume=True``,
which continues exactly there (no step is lost or repeated).
"""

from __future__ import annotations

from functools import cache, partial

import numpy as np
from numba import prange

from drumctl.dem.contact import P_GRAVITY, P_LENGTH, P_SKIN, factory_njit, make_force_kernels
from drumctl.dem.neighbours import build_list, build_list_parallel

STATUS_OK = 0
STATUS_CAPACITY = 1
STATUS_NAN = 2

# stats vector written by ``advance``
S_STEPS, S_WORST, S_REBUILDS, S_ANGLE, S_NEED = 0, 1, 2, 3, 4
N_STATS = 5


@cache
def make_stepper(rolling: bool, periodic: bool, parallel: bool = False):
    """The ``advance`` kernel for one feature set (built and compiled once, cached on disk).

    With ``parallel`` the force evaluation and the kicks run on ``T`` threads, where ``T`` is
    the length of the scratch vector ``red`` the caller passes (one thread: the serial code).
    """
    k = make_force_kernels(rolling, periodic)
    kernel = partial(factory_njit, f"r{int(rolling)}p{int(periodic)}t{int(parallel)}")
    pair_forces = k.pair_forces
    wall_forces = k.wall_forces
    forces_parallel = k.forces_parallel
    add_thread_forces = k.add_thread_forces
    zero_forces = k.zero_forces

    @kernel(error_model="numpy")
    def compute_forces(pos, vel, omg, radius, mass, start, nbr, hist, buf_k, buf_i, blk, hist_c,
                       hist_lo, hist_hi, frc, trq, prm, wall_w, dt):
        # the serial forces; returns the largest overlap over the radius
        zero_forces(frc, trq)
        w1 = pair_forces(pos, vel, omg, radius, mass, start, nbr, hist, buf_k, buf_i, blk, frc,
                         trq, prm, dt)
        w2 = wall_forces(pos, vel, omg, radius, mass, hist_c, hist_lo, hist_hi, frc, trq, prm,
                         wall_w, dt)
        return max(w1, w2)

    @kernel(error_model="numpy")
    def _kick_drift(i0, i1, pos, vel, omg, frc, trq, inv_mass, inv_inertia, x_ref, g, h,
                    length):
        # half kick and drift of particles i0..i1; returns the largest squared displacement
        # since the last list build
        half = 0.5 * length
        hh = 0.5 * h
        move2 = 0.0
        for i in range(i0, i1):
            im = inv_mass[i]
            ii = inv_inertia[i]
            vx = vel[0, i] + hh * frc[0, i] * im
            vy = vel[1, i] + hh * (frc[1, i] * im - g)
            vz = vel[2, i] + hh * frc[2, i] * im
            vel[0, i] = vx
            vel[1, i] = vy
            vel[2, i] = vz
            omg[0, i] += hh * trq[0, i] * ii
            omg[1, i] += hh * trq[1, i] * ii
            omg[2, i] += hh * trq[2, i] * ii
            x = pos[0, i] + h * vx
            y = pos[1, i] + h * vy
            z = pos[2, i] + h * vz
            if periodic:
                if z >= length:
                    z -= length
                elif z < 0.0:
                    z += length
            pos[0, i] = x
            pos[1, i] = y
            pos[2, i] = z
            dx = x - x_ref[0, i]
            dy = y - x_ref[1, i]
            dz = z - x_ref[2, i]
            if periodic:
                if dz > half:
                    dz -= length
                elif dz < -half:
                    dz += length
            m2 = dx * dx + dy * dy + dz * dz
            if not (m2 <= move2):  # also propagates NaN
                move2 = m2
        return move2

    @kernel(error_model="numpy")
    def _kick(i0, i1, vel, omg, frc, trq, inv_mass, inv_inertia, g, h):
        hh = 0.5 * h
        for i in range(i0, i1):
            im = inv_mass[i]
            ii = inv_inertia[i]
            vel[0, i] += hh * frc[0, i] * im
            vel[1, i] += hh * (frc[1, i] * im - g)
            vel[2, i] += hh * frc[2, i] * im
            omg[0, i] += hh * trq[0, i] * ii
            omg[1, i] += hh * trq[1, i] * ii
            omg[2, i] += hh * trq[2, i] * ii

    @kernel(error_model="numpy", parallel=parallel)
    def advance(pos, vel, omg, frc, trq, radius, mass, inv_mass, inv_inertia,
                start, nbr, hist, buf_k, buf_i, blk, hist_c, hist_lo, hist_hi, x_ref,
                grid, cell_start, pcell, cpos, rank, cell_order, tmp_start, tmp_end, tmp_nbr,
                tmp_hist, prm, n_steps, dt, dt_last, omega0, alpha, resume, stats,
                blk_t, frc_t, trq_t, red):
        """Advance ``n_steps`` steps of ``dt`` then one of ``dt_last`` (if > 0).

        ``stats`` receives steps done, the largest overlap / radius, rebuilds, the drum angle
        turned and (on STATUS_CAPACITY) the list size needed. Returns a STATUS_* code.
        """
        n = pos.shape[1]
        T = red.shape[0]
        chunk = (n + T - 1) // T
        ends = np.zeros(T, dtype=np.int64)  # scratch of the parallel list build
        g = prm[P_GRAVITY]
        length = prm[P_LENGTH]
        skin = prm[P_SKIN]
        lim2 = 0.25 * skin * skin
        total = n_steps + (1 if dt_last > 0.0 else 0)
        done = int(stats[S_STEPS]) if resume else 0
        if not resume:
            stats[S_WORST] = 0.0
            stats[S_REBUILDS] = 0.0
            stats[S_ANGLE] = 0.0
        t = 0.0
        for s in range(done):
            t += dt if s < n_steps else dt_last
        while done < total:
            h = dt if done < n_steps else dt_last
            rebuild = resume
            if not resume:
                if parallel:
                    for c in prange(T):
                        red[c] = _kick_drift(c * chunk, min(n, (c + 1) * chunk), pos, vel, omg,
                                             frc, trq, inv_mass, inv_inertia, x_ref, g, h,
                                             length)
                    move2 = 0.0
                    for c in range(T):
                        if not (red[c] <= move2):
                            move2 = red[c]
                else:
                    move2 = _kick_drift(0, n, pos, vel, omg, frc, trq, inv_mass, inv_inertia,
                                        x_ref, g, h, length)
                if not (move2 < 1e300):  # NaN or inf positions
                    stats[S_STEPS] = done
                    return STATUS_NAN
                rebuild = move2 > lim2
            resume = False
            if rebuild:
                if parallel:
                    cnt = build_list_parallel(pos, radius, skin, grid, periodic, length,
                                              cell_start, pcell, cpos, rank, cell_order, start,
                                              nbr, hist, tmp_start, tmp_end, tmp_nbr, tmp_hist,
                                              ends)
                else:
                    cnt = build_list(pos, radius, skin, grid, periodic, length, cell_start,
                                     pcell, cpos, rank, cell_order, start, nbr, hist,
                                     tmp_start, tmp_end, tmp_nbr, tmp_hist)
                if cnt < 0:
                    stats[S_STEPS] = done
                    stats[S_NEED] = 2 * nbr.shape[0]
                    return STATUS_CAPACITY
                for i in prange(n):
                    x_ref[0, i] = pos[0, i]
                    x_ref[1, i] = pos[1, i]
                    x_ref[2, i] = pos[2, i]
                stats[S_REBUILDS] += 1.0
            w_old = omega0 + alpha * t
            t += h
            w_new = omega0 + alpha * t
            if parallel:
                worst = forces_parallel(pos, vel, omg, radius, mass, start, nbr, hist, buf_k,
                                        buf_i, hist_c, hist_lo, hist_hi, blk_t, frc_t, trq_t,
                                        red, frc, trq, prm, w_new, h)
            else:
                worst = compute_forces(pos, vel, omg, radius, mass, start, nbr, hist, buf_k,
                                       buf_i, blk, hist_c, hist_lo, hist_hi, frc, trq, prm,
                                       w_new, h)
            if worst > stats[S_WORST]:
                stats[S_WORST] = worst
            stats[S_ANGLE] += 0.5 * h * (w_old + w_new)
            if parallel:
                for c in prange(T):  # the threads' forces are added where they are used
                    i0 = c * chunk
                    i1 = min(n, (c + 1) * chunk)
                    add_thread_forces(i0, i1, frc, trq, frc_t, trq_t)
                    _kick(i0, i1, vel, omg, frc, trq, inv_mass, inv_inertia, g, h)
            else:
                _kick(0, n, vel, omg, frc, trq, inv_mass, inv_inertia, g, h)
            done += 1
        stats[S_STEPS] = done
        return STATUS_OK

    @kernel()
    def initial_build(pos, radius, grid, cell_start, pcell, cpos, rank, cell_order, start, nbr,
                      hist, tmp_start, tmp_end, tmp_nbr, tmp_hist, x_ref, prm):
        """First build of the list, in place from the list it holds (e.g. the contacts of a
        checkpoint, whose springs it carries over); returns the count (-1: capacity)."""
        cnt = build_list(pos, radius, prm[P_SKIN], grid, periodic, prm[P_LENGTH], cell_start,
                         pcell, cpos, rank, cell_order, start, nbr, hist, tmp_start, tmp_end,
                         tmp_nbr, tmp_hist)
        if cnt >= 0:
            for i in range(pos.shape[1]):
                x_ref[0, i] = pos[0, i]
                x_ref[1, i] = pos[1, i]
                x_ref[2, i] = pos[2, i]
        return cnt

    class Stepper:
        pass

    ns = Stepper()
    ns.advance = advance
    ns.compute_forces = compute_forces
    ns.initial_build = initial_build
    ns.kick_drift = _kick_drift  # stages, for studies/bench_stages.py
    ns.kick = _kick
    ns.kernels = k
    return ns
