"""Speed of schedule design: SCP over 50 revolutions, the exact level search over 6 speeds and
15 revolutions, and the cvxpy MILP on short horizons.

Usage::

    python -m studies.bench_schedule [--repeat 3] [--milp-horizons 3,4] [--milp-time 60]
                                     [--json OUT.json]

Surrogate: :func:`drumctl.testing.synthetic_surrogate` (88 cells of the paper's grid, 6
identified speeds 40..240 rpm; drifting rotation-like stochastic matrices with speed-dependent
mixing, not DEM data). Problem: from the steady bed at 40 rpm to the cataracting regime
(stationary bed at 200 rpm), ramp limit 20 rpm per revolution for SCP-50 and 40 rpm (one level
step) for the level programs.

Timings are wall seconds (best and median of ``--repeat``) and, because the machines are shared
and noisy, also ratios to a baseline measured in the same run: ``simulate``, one propagation of
the 50-revolution schedule through the surrogate (``model.simulate``). The issue's targets are
absolute (SCP-50 < 5 s, 6 levels x 15 revolutions < 60 s) and are checked on the best time.

Costs are compared on the same problem: SCP (continuous speeds, local) against the level
optimum (global over the identified speeds), for both norms; and the tree search against the
cvxpy/HiGHS MILP where the MILP finishes.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path


def timed(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, min(times), statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--milp-horizons", default="3,4",
                    help="horizons for the cvxpy MILP (comma separated; empty: skip)")
    ap.add_argument("--milp-time", type=float, default=60.0, help="MILP time limit, s")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    import numpy as np

    from drumctl import schedule as sch
    from drumctl.testing import synthetic_surrogate

    model = synthetic_surrogate()
    target = sch.regime_target(model, "cataracting")
    rows, record = [], {"surrogate": "synthetic_surrogate() (88 cells, 6 speeds 40..240 rpm)",
                        "target": target.description}

    p50 = sch.make_problem(model, target, from_rpm=40.0, horizon=50, max_ramp=20.0)
    sched50 = sch.initial_schedule(p50)
    _, base, base_med = timed(lambda: model.simulate(p50.X0, sched50), max(args.repeat, 20))
    rows.append(("simulate (baseline), K=50", base, base_med, 1.0, "", ""))
    record["baseline_simulate_s"] = base

    for norm in ("sq", "l1"):
        p = sch.make_problem(model, target, from_rpm=40.0, horizon=50, max_ramp=20.0,
                             norm=norm)
        r, best, med = timed(lambda p=p: sch.solve_scp(p), args.repeat)
        rows.append((f"SCP K=50 ramp 20 ({norm})", best, med, best / base,
                     f"{r.cost:.6g}", f"reached {r.reached_at}, {r.iterations} it"))
        record[f"scp50_{norm}"] = {"best_s": best, "median_s": med, "cost": r.cost,
                                   "reached_at": r.reached_at, "iterations": r.iterations,
                                   "target_s": 5.0, "meets_target": best < 5.0}

    for norm in ("sq", "l1"):
        p = sch.make_problem(model, target, from_rpm=40.0, horizon=15, max_ramp=40.0,
                             norm=norm)
        lv, best, med = timed(lambda p=p: sch.solve_milp(p), args.repeat)
        sc, sbest, smed = timed(lambda p=p: sch.solve_scp(p), args.repeat)
        rows.append((f"levels 6x15 tree search ({norm})", best, med, best / base,
                     f"{lv.cost:.6g}", f"proved {lv.converged}, {lv.iterations} nodes"))
        rows.append((f"SCP K=15 same problem ({norm})", sbest, smed, sbest / base,
                     f"{sc.cost:.6g}", f"SCP/level cost {sc.cost / lv.cost:.3f}"))
        record[f"levels15_{norm}"] = {"best_s": best, "median_s": med, "cost": lv.cost,
                                      "proved": lv.converged, "nodes": lv.iterations,
                                      "rpm": lv.rpm.tolist(), "target_s": 60.0,
                                      "meets_target": best < 60.0 and lv.converged}
        record[f"scp15_{norm}"] = {"best_s": sbest, "cost": sc.cost,
                                   "cost_ratio_to_level_optimum": sc.cost / lv.cost}

    hs = [int(h) for h in args.milp_horizons.split(",") if h.strip()]
    record["cvxpy_milp"] = []
    for K in hs:
        p = sch.make_problem(model, target, from_rpm=40.0, horizon=K, max_ramp=40.0,
                             norm="l1")
        t0 = time.perf_counter()
        m = sch.solve_milp(p, engine="cvxpy", time_limit=args.milp_time)
        tm = time.perf_counter() - t0
        t0 = time.perf_counter()
        b = sch.solve_milp(p)
        tb = time.perf_counter() - t0
        rows.append((f"cvxpy MILP 6x{K} (l1)", tm, tm, tm / base, f"{m.cost:.6g}",
                     f"proved {m.converged}; tree search {b.cost:.6g} in {tb:.3f} s"))
        record["cvxpy_milp"].append({"horizon": K, "seconds": tm, "cost": m.cost,
                                     "proved": m.converged, "bound": m.bound,
                                     "tree_cost": b.cost, "tree_seconds": tb,
                                     "same_optimum": bool(np.isclose(m.cost, b.cost,
                                                                     rtol=1e-6))})

    w = max(len(r[0]) for r in rows)
    print(f"{'case':<{w}}  {'best s':>8}  {'median s':>8}  {'x simulate':>10}  {'cost':>10}  note")
    for name, best, med, ratio, cost, note in rows:
        print(f"{name:<{w}}  {best:8.3f}  {med:8.3f}  {ratio:10.0f}  {cost:>10}  {note}")
    print(f"\ntargets: SCP-50 < 5 s: {record['scp50_sq']['meets_target']} (sq), "
          f"{record['scp50_l1']['meets_target']} (l1); levels 6x15 < 60 s: "
          f"{record['levels15_sq']['meets_target']} (sq), "
          f"{record['levels15_l1']['meets_target']} (l1)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(record, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
