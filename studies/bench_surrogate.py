"""Benchmark: the surrogate over 1000 revolutions x 1000 initial distributions on one core.

Target (issue 8): under 0.1 s on one core with the paper's 88 cells. Every case is timed in this
run against a naive per-step, per-distribution loop (the baseline), so the ratios hold on a
noisy shared machine; the absolute seconds are for this machine only.

Cases
-----
naive            for each revolution: P(w_k) interpolated; for each distribution: P @ S
per-step P       for each revolution: P(w_k) interpolated, one (88 x 88) @ (88 x m) product
simulate states  model.simulate(S0, schedule): all K+1 states, shape (K+1, 88, m)
simulate groups  model.simulate(S0, schedule, outputs=C): 4 cell groups per revolution,
                 (K+1, 4, m), via the propagator path (products of P formed once)
steps, path      model.simulate on the same model with step responses (every pair of speeds
                 stepped, 4 revolutions each), by the path rule (``step_rule="path"``)
steps, nearest   the same by the nearest-bed rule with one record per revolution, which
                 chooses records revolution by revolution and builds one operator per distinct
                 choice
steps, 2 records the same blending the two records whose beds are nearest (``bed_records=2``)
write floor      allocate the (K+1, n, m) float64 array of all states and write every entry
                 once: no computation, the least any full-state simulation costs (the states
                 of 1000 x 1000 x 88 cells are 0.7 GB)

Run:  python -m studies.bench_surrogate [--revolutions 1000] [--distributions 1000]
      [--repeat 3] [--json OUT.json]
"""

from __future__ import annotations

import os

# One core: BLAS threads must be fixed before numpy loads its BLAS.
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from drumctl.surrogate import SpeedScheduledModel  # noqa: E402

TARGET_S = 0.1


def make_model(n: int, rng) -> SpeedScheduledModel:
    """Five speeds with sparse, bed-like random columns (about 15 reachable cells each)."""
    rpms = [40.0, 90.0, 140.0, 190.0, 240.0]
    Ps = np.zeros((len(rpms), n, n))
    for q in range(len(rpms)):
        for j in range(n):
            to = (j + rng.integers(-7, 8, size=15)) % n
            np.add.at(Ps[q][:, j], to, rng.dirichlet(np.ones(15)))
    return SpeedScheduledModel.from_matrices(rpms, Ps)


def with_steps(model, rng, revolutions: int = 4) -> SpeedScheduledModel:
    """Every pair of the model's speeds stepped, with random counts near each column's own
    cell (a bed that moves a little in each recorded revolution)."""
    n = model.n_cells
    pairs = [(float(a), float(b)) for a in model.rpms for b in model.rpms if a != b]
    counts = np.zeros((len(pairs), revolutions, n, n))
    for m in range(len(pairs)):
        for j in range(revolutions):
            for c in range(n):
                np.add.at(counts[m, j, :, c], (c + rng.integers(-3, 4, size=20)) % n, 1.0)
    return model.with_steps(pairs, counts)


def schedule(K: int, rng) -> np.ndarray:
    """Steps and ramps across the range, a new speed every 1 to 10 revolutions."""
    out = []
    while len(out) < K:
        w = rng.uniform(40.0, 240.0)
        out.extend([round(w, 1)] * int(rng.integers(1, 11)))
    return np.asarray(out[:K])


def naive(model, S0, sched):
    S = S0.copy()
    out = [S.copy()]
    for w in sched:
        P = model.P(float(w))
        for j in range(S.shape[1]):
            S[:, j] = P @ S[:, j]
        out.append(S.copy())
    return np.array(out)


def per_step(model, S0, sched):
    out = np.empty((sched.size + 1,) + S0.shape)
    out[0] = S0
    for k, w in enumerate(sched):
        out[k + 1] = model.P(float(w)) @ out[k]
    return out


def write_floor(shape):
    out = np.empty(shape)
    out.fill(0.5)
    return out


def best_of(fn, repeat):
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return min(times), result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--revolutions", type=int, default=1000)
    ap.add_argument("--distributions", type=int, default=1000)
    ap.add_argument("--cells", type=int, default=88)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", metavar="OUT.json")
    args = ap.parse_args(argv)

    try:  # belt and braces: also limit threads of an already loaded BLAS
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover
        pass
    rng = np.random.default_rng(args.seed)
    n, K, m = args.cells, args.revolutions, args.distributions
    model = make_model(n, rng)
    sched = schedule(K, rng)
    S0 = rng.dirichlet(np.ones(n) * 0.2, size=m).T
    groups = np.zeros((4, n))
    groups[np.arange(n) % 4, np.arange(n)] = 1.0

    t_naive, ref = best_of(lambda: naive(model, S0, sched), 1)
    cases = [("naive", t_naive, 0.0)]
    t, res = best_of(lambda: per_step(model, S0, sched), args.repeat)
    cases.append(("per-step P", t, float(np.abs(res - ref).max())))
    t, res = best_of(lambda: model.simulate(S0, sched), args.repeat)
    cases.append(("simulate states", t, float(np.abs(res - ref).max())))
    del res
    t, res = best_of(lambda: model.simulate(S0, sched, outputs=groups), args.repeat)
    cases.append(("simulate groups", t, float(np.abs(res - np.matmul(groups, ref)).max())))
    del ref, res
    stepped = with_steps(model, rng)
    for label, rule, k in (("steps, path", "path", 1), ("steps, nearest", "nearest-bed", 1),
                           ("steps, 2 records", "nearest-bed", 2)):
        t, _ = best_of(lambda rule=rule, k=k: stepped.simulate(S0, sched, step_rule=rule,
                                                               bed_records=k), args.repeat)
        cases.append((label, t, float("nan")))
    t, _ = best_of(lambda: write_floor((K + 1, n, m)), args.repeat)
    cases.append(("write floor", t, float("nan")))

    print(f"surrogate benchmark: {K} revolutions x {m} distributions, {n} cells, one core; "
          f"best of {args.repeat} (naive: 1 run)")
    print(f"{'case':<16} {'time (s)':>10} {'speed-up vs naive':>18} {'max |diff|':>11} "
          f"{'< 0.1 s':>8}")
    rows = []
    for name, t, diff in cases:
        ok = t < TARGET_S
        mark = "yes" if ok else "no"
        print(f"{name:<16} {t:>10.4f} {t_naive / t:>18.1f} {diff:>11.2e} {mark:>8}")
        rows.append({"case": name, "seconds": t, "speedup_vs_naive": t_naive / t,
                     "max_abs_diff": diff, "under_target": ok})
    floor = cases[-1][1]
    t_states = dict((c[0], c[1]) for c in cases)["simulate states"]
    print(f"all states are {(K + 1) * n * m * 8 / 1e9:.2f} GB of float64; writing them once "
          f"takes {floor:.3f} s here; 'simulate states' takes {t_states / floor:.1f}x that")
    if args.json:
        from drumctl.store import atomic_write_text

        atomic_write_text(args.json, json.dumps({
            "revolutions": K, "distributions": m, "cells": n, "repeat": args.repeat,
            "target_seconds": TARGET_S, "machine": platform.processor() or platform.machine(),
            "python": platform.python_version(), "numpy": np.__version__, "cases": rows},
            indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
