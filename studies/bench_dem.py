"""Speed of the numba DEM: particle-steps per second, neighbour-list share, memory, scaling.

Usage::

    python -m studies.bench_dem [--scene FILE.toml] [--steps 2000] [--repeat 5]
                                [--scaling] [--big] [--threads 2] [--json OUT.json]

For each variant it settles a bed and turns the drum at the scene's rpm for
``--flow-revolutions`` (default 1), so that the timed steps see the flowing bed a run spends its
time in: a bed just settled has fewer contacts, and it turns as a solid (rebuilding its list a
third as often) until its first avalanche, a third of a revolution in at 40 rpm. Periodic slices of
10x and 100x the particles are that bed tiled along the axis, which is the same physics. It
warms the kernels up (the first call's time in this process is ``first_call_seconds``; compile
time proper is measured in fresh processes, with an empty and with a filled numba cache), then
times ``--steps`` steps ``--repeat`` times and reports the best and the median. Variants:

* ``periodic`` / ``walls``: the scene with a periodic axis and with end walls (``walls`` is the
  set-up LIGGGHTS needs a mesh for);
* with ``--scaling``: 10x the particles (a 10x longer periodic slice), with ``--big`` also 100x;
* with ``--threads T`` (default 2): the paper drum with its end walls (unless ``--no-walls``)
  and the largest periodic size again, each on one thread and with the numba-parallel kernels
  on T threads, their repeats interleaved; the speed-up is their ratio.

It also reports a floor: what the square roots and divisions of the contact law cost at the
least on this CPU (their throughput in vectorised loops, times the 5 roots and 4 divisions of a
contact with rolling resistance, times the contacts per particle of the timed bed).

Speeds are quoted as ratios against the first variant measured in the same run (the machines
are shared and noisy). The neighbour-list share is (rebuilds x time of one rebuild) over the
time of the run; memory per particle is the simulation state's arrays over N.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from drumctl.testing import flowing_bed, tiled_bed

_FIRST_CALL = """
import time
t0 = time.perf_counter()
from drumctl.dem import fill
from drumctl.dem.engine import State
from drumctl.scene import Scene
scene = Scene.from_toml_string({toml!r})
state = State(scene, fill(scene))
state.advance(1, scene.time_step, 0.0, scene.run.omega, 0.0)
print(time.perf_counter() - t0)
"""


def first_call_times(scene) -> dict:
    """Seconds from import to the first step in a fresh process: cold cache, then warm.

    The cold run compiles every kernel of the scene's feature set into an empty numba cache;
    the warm run (a second process) only loads them (``cache=True``).
    """
    import os
    import subprocess
    import sys
    import tempfile

    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        code = _FIRST_CALL.format(toml=scene.to_toml())
        for key in ("cold_cache_seconds", "warm_cache_seconds"):
            res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True, check=True)
            out[key] = float(res.stdout.strip().splitlines()[-1])
    return out


_SQRT_DIV_COUNTS = {True: (5, 4), False: (4, 3)}
"""Square roots and divisions per contact, with and without rolling resistance: the distance
and its inverse, sqrt(R* delta), the damping's sqrt(S_n m*), the spring's length and the Coulomb
cut, the spin's length and its inverse, and the R*, m* of the pair (one division for both)."""


def divider_throughput(repeat: int = 5) -> dict:
    """Nanoseconds per float64 square root and per division, in vectorised loops (the best of
    ``repeat``): the rate at which this CPU can do them when nothing else limits it."""
    from numba import njit

    flags = {"contract": True, "arcp": True, "nsz": True}

    @njit(fastmath=flags, error_model="numpy")
    def roots(a, out, reps):
        for r in range(reps):
            for q in range(a.shape[0]):
                out[q] = math.sqrt(a[q] + r)

    @njit(fastmath=flags, error_model="numpy")
    def divisions(a, out, reps):
        for r in range(reps):
            for q in range(a.shape[0]):
                out[q] = 1.0 / (a[q] + r)

    a = np.linspace(1.0, 2.0, 512)
    out = np.empty_like(a)
    res = {}
    for name, fn in (("sqrt_ns", roots), ("div_ns", divisions)):
        fn(a, out, 1)
        best = math.inf
        for _ in range(repeat):
            t = time.perf_counter()
            fn(a, out, 20000)
            best = min(best, time.perf_counter() - t)
        res[name] = best / (20000 * a.size) * 1e9
    return res


def contacts_per_particle(state) -> float:
    """Pairs in contact (overlapping) per particle in ``state``."""
    used = state.list_size
    rows = np.repeat(np.arange(state.n), np.diff(state.start))
    j = state.nbr[:used]
    d = state.pos[:, j] - state.pos[:, rows]
    if state.periodic:
        length = state.scene.drum.length
        d[2] -= length * np.round(d[2] / length)
    reach = state.radius[rows] + state.radius[j]
    return float(np.count_nonzero(np.einsum("kn,kn->n", d, d) < reach * reach)) / state.n


def _threading_layer():
    import numba

    try:
        return numba.threading_layer()
    except ValueError:  # no parallel region has run yet
        return None


def measure(name, scene, bed, steps, repeat, threads=1):
    """One variant timed on its own (see :func:`measure_interleaved`)."""
    return measure_interleaved([(name, scene, bed, threads)], steps, repeat)[0]


def measure_interleaved(variants, steps, repeat):
    """Time several variants ``(name, scene, bed, threads)`` with their repeats interleaved.

    Each repeat runs every variant once in turn, so a burst of load on the shared machine hits
    all of them rather than one; ratios between them are then steadier.
    """
    from drumctl.dem.engine import State

    runs = []
    for name, scene, bed, threads in variants:
        t0 = time.perf_counter()
        state = State(scene, bed, threads=threads)
        dt, w = scene.time_step, scene.run.omega
        state.advance(1, dt, 0.0, w, 0.0)
        first = time.perf_counter() - t0
        state.advance(max(50, steps // 10), dt, 0.0, w, 0.0)  # leave the start transient
        state.sort()  # as a run keeps it (every SORT_INTERVAL steps): in cell order
        runs.append({"name": name, "scene": scene, "threads": threads, "state": state,
                     "first": first, "times": [], "rebuilds": []})
    for _ in range(repeat):
        for run in runs:
            state, scene = run["state"], run["scene"]
            r0 = state.rebuilds
            t = time.perf_counter()
            state.advance(steps, scene.time_step, 0.0, scene.run.omega, 0.0)
            run["times"].append(time.perf_counter() - t)
            run["rebuilds"].append(state.rebuilds - r0)
    return [_row(run, steps, repeat) for run in runs]


def _row(run, steps, repeat):
    state, scene, times, threads = run["state"], run["scene"], run["times"], run["threads"]
    # one rebuild, timed on the current state (the list it gives is the one it replaces, bar
    # the pairs that moved into the skin since the last build)
    tb = []
    for _ in range(5):
        t = time.perf_counter()
        state.rebuild()
        tb.append(time.perf_counter() - t)
    best = min(times)
    med = statistics.median(times)
    rebuilds = run["rebuilds"][times.index(best)]
    n = state.n
    return {
        "variant": run["name"], "particles": n, "axial": scene.drum.axial, "threads": threads,
        "steps": steps, "repeat": repeat,
        "particle_steps_per_second": n * steps / best,
        "particle_steps_per_second_median": n * steps / med,
        "ns_per_particle_step": best / (n * steps) * 1e9,
        "first_call_seconds": run["first"],
        "rebuilds_per_1000_steps": 1000.0 * rebuilds / steps,
        "rebuild_seconds": min(tb),
        "neighbour_share": min(1.0, rebuilds * min(tb) / best),
        "list_entries_per_particle": state.list_size / n,
        "contacts_per_particle": contacts_per_particle(state),
        "bytes_per_particle": state.nbytes() / n,
        "threading_layer": _threading_layer() if threads > 1 else None,
    }


def main(argv=None) -> int:
    from drumctl.scene import Scene

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", type=Path, default=None, help="scene TOML (default: paper drum)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--scaling", action="store_true", help="also 10x the particles")
    ap.add_argument("--big", action="store_true", help="also 100x the particles")
    ap.add_argument("--threads", type=int, default=2, help="threads for the parallel run "
                    "(0: skip it)")
    ap.add_argument("--no-walls", action="store_true", help="skip the end-walls variant")
    ap.add_argument("--no-compile", action="store_true",
                    help="skip timing compilation in fresh processes")
    ap.add_argument("--flow-revolutions", type=float, default=1.0,
                    help="revolutions of the drum before the timing (default 1)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    base = Scene.paper() if args.scene is None else Scene.from_toml(args.scene)
    periodic = base.updated(drum={"axial": "periodic"})
    rows = []
    t = time.perf_counter()
    bed = flowing_bed(periodic, args.flow_revolutions)
    print(f"settled {periodic.particles.count} particles and turned the drum "
          f"{args.flow_revolutions} revolutions in {time.perf_counter() - t:.1f} s")
    rows.append(measure("periodic", periodic, bed, args.steps, args.repeat))
    pairs = []  # (scene, bed, name, steps) timed again on one and on --threads threads
    if not args.no_walls:
        walls = base.updated(drum={"axial": "walls"})
        walls_bed = flowing_bed(walls, args.flow_revolutions)
        rows.append(measure("walls", walls, walls_bed, args.steps, args.repeat))
        pairs.append((walls, walls_bed, "walls", args.steps))
    def steps_for(k):
        # at least 200 steps, so that the timed run of a big bed includes list rebuilds (one
        # every ~100 steps): a 20-step run of 200 000 particles times no rebuild at all
        return max(200, args.steps // k)

    sizes = [10] if args.scaling else []
    if args.big:
        sizes.append(100)
    largest = (periodic, bed, "periodic")
    for k in sizes:
        sc = periodic.updated(drum={"length": periodic.drum.length * k},
                              particles={"count": periodic.particles.count * k})
        big_bed = tiled_bed(bed, periodic, k)
        steps = steps_for(k)
        rows.append(measure(f"periodic x{k}", sc, big_bed, steps, args.repeat))
        largest = (sc, big_bed, f"periodic x{k}")
    sc, b, name = largest
    pairs.append((sc, b, name, steps_for(sc.particles.count // periodic.particles.count)))
    for sc, b, name, steps in pairs if args.threads > 1 else []:
        # serial and parallel timed again, interleaved: the speed-up is their ratio
        serial, par = measure_interleaved(
            [(f"{name} (paired)", sc, b, 1), (f"{name} {args.threads} threads", sc, b,
                                              args.threads)], steps, args.repeat)
        par["parallel_speedup"] = (par["particle_steps_per_second"]
                                   / serial["particle_steps_per_second"])
        rows += [serial, par]

    compile_info = {}
    if not args.no_compile:
        for sc_name, sc in (("periodic", periodic),
                            ("walls", base.updated(drum={"axial": "walls"}))):
            compile_info[sc_name] = first_call_times(sc)
    divider = divider_throughput()
    roots, divs = _SQRT_DIV_COUNTS[periodic.material.rolling_friction > 0.0]
    floor_ns = rows[0]["contacts_per_particle"] * (roots * divider["sqrt_ns"]
                                                   + divs * divider["div_ns"])
    ref = rows[0]["particle_steps_per_second"]
    for r in rows:
        r["ratio_to_first"] = r["particle_steps_per_second"] / ref
        r["cost_ratio_to_first"] = ref / r["particle_steps_per_second"]
    head = (f"{'variant':<24} {'N':>7} {'thr':>3} {'M p-steps/s':>11} {'median':>7} "
            f"{'ratio':>6} {'ns/p-step':>9} {'list%':>6} {'reb/1k':>6} {'B/part':>7} "
            f"{'first s':>7}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['variant']:<24} {r['particles']:>7} {r['threads']:>3} "
              f"{r['particle_steps_per_second'] / 1e6:>11.2f} "
              f"{r['particle_steps_per_second_median'] / 1e6:>7.2f} "
              f"{r['ratio_to_first']:>6.2f} {r['ns_per_particle_step']:>9.1f} "
              f"{100 * r['neighbour_share']:>6.1f} {r['rebuilds_per_1000_steps']:>6.1f} "
              f"{r['bytes_per_particle']:>7.0f} {r['first_call_seconds']:>7.2f}")
        if "parallel_speedup" in r:
            print(f"{'':<24} parallel speed-up over one thread: {r['parallel_speedup']:.2f}x "
                  f"(numba threading layer: {r['threading_layer']})")
    for sc_name, info in compile_info.items():
        print(f"first step in a fresh process ({sc_name}): "
              f"{info['cold_cache_seconds']:.1f} s with an empty numba cache (compiling), "
              f"{info['warm_cache_seconds']:.1f} s with the cache")
    budget = 1e9 / 25e6
    print(f"floor: the contact law's {roots} square roots and {divs} divisions per contact cost "
          f"{divider['sqrt_ns']:.2f} and {divider['div_ns']:.2f} ns each at best here; at "
          f"{rows[0]['contacts_per_particle']:.2f} contacts per particle that is {floor_ns:.1f} ns "
          f"per particle-step ({100 * floor_ns / budget:.0f} % of the {budget:.0f} ns that "
          f"25 M particle-steps/s allow; measured: {rows[0]['ns_per_particle_step']:.1f} ns)")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            "scene": str(args.scene) if args.scene else "paper",
            "particle_steps_per_second": rows[0]["particle_steps_per_second"],
            "compile": compile_info, "divider": divider, "divider_floor_ns": floor_ns,
            "rows": rows}, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
