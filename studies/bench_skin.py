"""The Verlet skin against the step's cost, on the flowing bed, timed in one process.

Usage::

    python -m studies.bench_skin [--rpm 40] [--fractions 0.1,0.2,0.3,0.4,0.5,0.7]
                                 [--steps 1000] [--repeat 5]

A larger skin rebuilds the neighbour list less often but makes every step's distance pass
longer. The paper drum (its end walls, the default time step) is settled and turned for one
revolution at ``--rpm``; from that one bed, ``--steps`` steps are timed for each skin (a fraction
of the particle diameter) in turn, ``--repeat`` times, so the machine's drift hits every skin
alike. It prints the median time, the speed against the default skin
(``drumctl.dem.engine.SKIN_FRACTION``) as a ratio of medians, the rebuilds and the list size.
"""

from __future__ import annotations

import argparse
import statistics
import time


def main(argv=None) -> int:
    from drumctl.dem.engine import SKIN_FRACTION, State
    from drumctl.scene import Scene
    from drumctl.testing import flowing_bed

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rpm", type=float, default=40.0)
    ap.add_argument("--fractions", type=lambda t: [float(x) for x in t.split(",")],
                    default=[0.1, 0.2, 0.3, 0.4, 0.5, 0.7], help="skins, of the diameter")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    fracs = sorted(set(args.fractions) | {SKIN_FRACTION})
    scene = Scene.paper().updated(run={"rpm": args.rpm})
    bed = flowing_bed(scene, 1.0)
    d = scene.particles.diameter
    dt, omega = scene.time_step, scene.run.omega
    State(scene, bed).advance(10, dt, 0.0, omega, 0.0)  # compile or load the kernels
    times = {f: [] for f in fracs}
    last = {}
    for _ in range(args.repeat):
        for f in fracs:
            state = State(scene, bed, skin=f * d)
            t0 = time.perf_counter()
            state.advance(args.steps, dt, 0.0, omega, 0.0)
            times[f].append(time.perf_counter() - t0)
            last[f] = state
    base = statistics.median(times[SKIN_FRACTION])
    n = len(bed.radii)
    print(f"paper drum, {args.rpm:g} rpm, {n} particles, {args.steps} steps x {args.repeat}")
    for f in fracs:
        med = statistics.median(times[f])
        print(f"skin {f:.2f} d: {n * args.steps / med / 1e6:5.2f} M particle-steps/s, "
              f"{base / med:.3f}x the default's speed, {last[f].rebuilds} rebuilds, "
              f"list {last[f].list_size}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
