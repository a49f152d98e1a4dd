"""Where a DEM step's time goes, stage by stage, on one and two threads, and what two cores give.

Usage::

    python -m studies.bench_stages [--rpm 40] [--threads 2] [--calls 200] [--repeat 5]
                                   [--ceiling-seconds 8] [--json OUT.json]

On the paper drum with its end walls, flowing at ``--rpm`` (settled, then turned one
revolution), it times each stage of a step by calling its kernel ``--calls`` times,
``--repeat`` rounds (best round kept), the one-thread and the ``--threads`` kernels in turn:

* **list rebuild**: one rebuild of the Verlet list times the rebuilds per step of a run on that
  bed (so it is the rebuild's cost per step);
* **distance pass**: the walk over the list that finds the entries in contact (one thread only:
  the parallel kernel runs it fused with the next stage);
* **contact law**: gather, law and scatter of the contacts found (one thread only, likewise);
* **pair forces**: the two stages above together; on several threads also the reduction of the
  per-thread force buffers;
* **walls**: the cylinder and the end walls;
* **kick + drift** and **kick** (one thread only: on several threads they run inside the step's
  own parallel regions): the half kick, the drift and the largest displacement since the last
  build; the second half kick;
* **step**: a whole step (``State.advance``); *kicks + rest* is the step less the rebuild, the
  pair forces and the walls: the kicks, the parallel regions' start and end, and the force
  buffers' zeroing. On several threads the step runs the pair forces and the walls in one
  parallel region and adds the threads' buffers in its kick (``forces_parallel``), while the
  stages above time their own kernels apart, so there *kicks + rest* also holds what that
  fusion saves (it can come out smaller than on one thread).

Each stage is called from Python, so a few microseconds of the call itself are in every figure.
Figures are ns per particle-step (time over the 2000 particles) and the speed-up of the threaded
kernel over the one-thread kernel timed beside it.

**The ceiling**: steps per second of one process alone, and of two one-thread processes at once
(``--ceiling-seconds`` each, three rounds): how much two cores of this machine give two jobs
that share nothing, the most that two threads of one job could give.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from drumctl.testing import flowing_bed

_CEILING = """
import sys, time
from drumctl.dem import Bed
from drumctl.dem.engine import State
from drumctl.scene import Scene
scene = Scene.from_toml_string(open(sys.argv[1]).read())
st = State(scene, Bed.read(sys.argv[2]))
dt, w = scene.time_step, scene.run.omega
st.advance(200, dt, 0.0, w, 0.0)
start, seconds = float(sys.argv[3]), float(sys.argv[4])
while time.time() < start:
    time.sleep(0.0005)
t0, n = time.perf_counter(), 0
while time.perf_counter() - t0 < seconds:
    st.advance(100, dt, 0.0, w, 0.0)
    n += 100
print(n / (time.perf_counter() - t0))
"""


def _stage_calls(st, dt: float, w: float) -> dict:
    """Zero-argument callables, one per stage, on the arrays of state ``st`` (its forces,
    springs and list change; its positions and velocities do not)."""
    from drumctl.dem.contact import P_GRAVITY, P_LENGTH, P_SKIN
    from drumctl.dem.neighbours import build_list, build_list_parallel

    s, k = st.stepper, st.stepper.kernels
    T, n = st.threads, st.n
    pos, vel, omg = st.pos.copy(), st.vel.copy(), st.omg.copy()  # the kicks' own copies
    ends = np.zeros(T, dtype=np.int64)
    grav, length, skin = st.prm[P_GRAVITY], st.prm[P_LENGTH], st.prm[P_SKIN]

    def kick_drift():
        pos[:] = st.pos
        s.kick_drift(0, n, pos, vel, omg, st.frc, st.trq, st.inv_mass, st.inv_inertia,
                     st.x_ref, grav, dt, length)

    def kick():
        s.kick(0, n, vel, omg, st.frc, st.trq, st.inv_mass, st.inv_inertia, grav, dt)

    def rebuild():
        args = (st.pos, st.radius, skin, st.grid, st.periodic, length, st.cell_start, st.pcell,
                st.cpos, st.rank, st.cell_order, st.start, st.nbr, st.hist, st.tmp_start,
                st.tmp_end, st.tmp_nbr, st.tmp_hist)
        if T == 1:
            build_list(*args)
        else:
            build_list_parallel(*args, ends)

    def distance_pass():
        k.collect(0, n, 0, st.pos, st.radius, st.start, st.nbr, st.hist, st.buf_k, st.buf_i,
                  st.prm)

    def contact_law():
        nc = k.collect(0, n, 0, st.pos, st.radius, st.start, st.nbr, st.hist, st.buf_k,
                       st.buf_i, st.prm)
        st.frc[:] = 0.0
        st.trq[:] = 0.0
        t0 = time.perf_counter()
        k.contacts(0, nc, st.pos, st.vel, st.omg, st.radius, st.mass, st.nbr, st.hist,
                   st.buf_k, st.buf_i, st.blk, st.frc, st.trq, st.prm, dt)
        return time.perf_counter() - t0

    def pair_forces():
        st.frc[:] = 0.0
        st.trq[:] = 0.0
        if T == 1:
            k.pair_forces(st.pos, st.vel, st.omg, st.radius, st.mass, st.start, st.nbr, st.hist,
                          st.buf_k, st.buf_i, st.blk, st.frc, st.trq, st.prm, dt)
        else:
            k.pair_forces_parallel(st.pos, st.vel, st.omg, st.radius, st.mass, st.start,
                                   st.nbr, st.hist, st.buf_k, st.buf_i, st.blk_t, st.frc_t,
                                   st.trq_t, st.red, st.frc, st.trq, st.prm, dt)

    def walls():
        st.frc[:] = 0.0
        st.trq[:] = 0.0
        if T == 1:
            k.wall_forces(st.pos, st.vel, st.omg, st.radius, st.mass, st.hist_c, st.hist_lo,
                          st.hist_hi, st.frc, st.trq, st.prm, w, dt)
        else:
            k.wall_forces_parallel(st.pos, st.vel, st.omg, st.radius, st.mass, st.hist_c,
                                   st.hist_lo, st.hist_hi, st.frc, st.trq, st.prm, w, dt,
                                   st.red)

    calls = {"list rebuild": rebuild, "pair forces": pair_forces, "walls": walls}
    if T == 1:  # on several threads these run inside the step's own parallel regions
        calls.update({"kick + drift": kick_drift, "kick": kick, "distance pass": distance_pass,
                      "contact law": contact_law})
    return calls


SELF_TIMED = ("contact law",)
"""Stages whose callable returns the seconds of its own timed part (the rest prepares it)."""


def _time(fn, calls: int, self_timed: bool = False) -> float:
    """Seconds per call of ``fn`` (with ``self_timed``, the sum of what it returns)."""
    total = 0.0
    for _ in range(calls):
        t0 = time.perf_counter()
        part = fn()
        total += part if self_timed else time.perf_counter() - t0
    return total / calls


def stage_table(scene, bed, threads: int, calls: int, repeat: int) -> dict:
    """ns per particle-step of every stage, one thread and ``threads`` threads."""
    from drumctl.dem.engine import State

    dt, w = scene.time_step, scene.run.omega
    states = {t: State(scene, bed, threads=t) for t in (1, threads)}
    per_step_rebuilds = {}
    for t, st in states.items():
        r0, s0 = st.rebuilds, st.steps
        st.advance(1000, dt, 0.0, w, 0.0)  # also compiles; a step's rebuild frequency
        per_step_rebuilds[t] = (st.rebuilds - r0) / (st.steps - s0)
    # the stages are timed on copies of one bed (the flowing one as it is now)
    now = states[1].to_bed()
    fresh = {t: State(scene, now, threads=t) for t in states}
    stage_fns = {t: _stage_calls(st, dt, w) for t, st in fresh.items()}
    best: dict = {t: {} for t in states}
    for _ in range(repeat):
        for t in states:
            for name, fn in stage_fns[t].items():
                sec = _time(fn, calls, name in SELF_TIMED)
                best[t][name] = min(best[t].get(name, np.inf), sec)
            sec = _time(lambda st=states[t]: st.advance(10, dt, 0.0, w, 0.0), calls // 10 + 1)
            best[t]["step"] = min(best[t].get("step", np.inf), sec / 10)
    n = states[1].n
    out = {}
    for t in states:
        ns = {name: sec / n * 1e9 for name, sec in best[t].items()}
        ns["list rebuild"] *= per_step_rebuilds[t]
        ns["kicks + rest"] = ns["step"] - sum(ns[p] for p in ("list rebuild", "pair forces",
                                                               "walls"))
        out[t] = {"ns_per_particle_step": ns, "rebuilds_per_step": per_step_rebuilds[t]}
    return out


def ceiling(scene, bed, seconds: float, rounds: int = 3) -> list[dict]:
    """Steps per second of one process alone and of two at once, per round."""
    from drumctl.store import atomic_write_text

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        scene_file = atomic_write_text(Path(tmp) / "scene.toml", scene.to_toml())
        bed_file = Path(tmp) / "bed.h5"
        bed.write(bed_file)

        def run(count):
            start = time.time() + 4.0  # both processes import and compile first
            procs = [subprocess.Popen([sys.executable, "-c", _CEILING, str(scene_file),
                                       str(bed_file), str(start), str(seconds)],
                                      stdout=subprocess.PIPE, text=True)
                     for _ in range(count)]
            return [float(p.communicate()[0]) for p in procs]

        for _ in range(rounds):
            alone, both = run(1)[0], run(2)
            rows.append({"alone": alone, "two_processes": both,
                         "ratio": sum(both) / alone})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rpm", type=float, default=40.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--ceiling-seconds", type=float, default=8.0,
                    help="seconds per process and round of the two-process ceiling (0: skip)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.threads < 2:
        ap.error(f"--threads {args.threads}: at least 2 (one thread is always measured)")

    from drumctl.scene import Scene

    scene = Scene.paper().updated(run={"rpm": args.rpm})
    bed = flowing_bed(scene, 1.0)
    table = stage_table(scene, bed, args.threads, args.calls, args.repeat)
    one, many = table[1]["ns_per_particle_step"], table[args.threads]["ns_per_particle_step"]
    print(f"paper drum, end walls, {bed.positions.shape[0]} particles flowing at {args.rpm:g} "
          f"rpm; rebuilds per step {table[1]['rebuilds_per_step']:.3f}")
    print(f"{'stage':>14} {'1 thread ns':>12} {f'{args.threads} threads ns':>13} "
          f"{'speed-up':>9}")
    for name in ("list rebuild", "distance pass", "contact law", "pair forces", "walls",
                 "kick + drift", "kick", "kicks + rest", "step"):
        t = many.get(name)
        right = (f"{t:13.1f} {one[name] / t:9.2f}x" if t is not None and t > 0
                 else f"{'-' if t is None else f'{t:.1f}':>13} {'':>9}")
        print(f"{name:>14} {one[name]:12.1f} {right}")
    result = {"rpm": args.rpm, "threads": args.threads, "stages": table}
    if args.ceiling_seconds > 0:
        rows = ceiling(scene, bed, args.ceiling_seconds)
        result["ceiling"] = rows
        print("two one-thread processes at once over one alone (steps/s): "
              + ", ".join(f"{r['ratio']:.2f}x" for r in rows))
    if args.json:
        from drumctl.store import atomic_write_text

        atomic_write_text(args.json, json.dumps(result, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
