"""Speed (and, with --accuracy, CDI accuracy) of cell assignment, transition counting and
posterior sampling.

Usage::

    python -m studies.bench_markov [--json OUT.json] [--repeat 5] [--accuracy]

Speed is reported as the best of ``--repeat`` runs and as a ratio against a plain-NumPy
baseline measured in the same run (machines are shared and noisy). BLAS is pinned to one thread
before NumPy loads, so "one core" targets are measured on one core.

Targets from issue 4: counting 2000 particles x 2000 samples < 0.1 s; 1000 posterior samples of
the CDI (88 cells) < 5 s on one core; assigning 1e6 points well under 1 s.

``--accuracy`` simulates walkers on a known drum-like 88-cell operator (a rotation plus Gaussian
spreading on the paper grid) and compares the true CDI with the estimate, the posterior
interval and the bias-corrected value, for several amounts of data.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from drumctl import analysis as an  # noqa: E402
from drumctl import markov as mk  # noqa: E402
from drumctl.cells import CellGrid  # noqa: E402


def best_of(fn, repeat):
    fn()  # warm-up (numba compile / caches)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def drum_like_P(grid, theta, width):
    """Rotate each cell centre by ``theta`` and spread it with a Gaussian of ``width`` m."""
    c = grid.centres
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    target = c @ rot.T
    d2 = ((c[:, None, :] - target[None, :, :]) ** 2).sum(axis=-1)  # [to, from]
    K = np.exp(-d2 / (2 * width**2))
    K[K < 1e-3 * K.max(axis=0)] = 0.0
    return K / K.sum(axis=0)


def simulate(P, n_particles, n_samples, rng):
    cum = np.cumsum(P, axis=0)
    n = P.shape[0]
    x = np.empty((n_samples, n_particles), dtype=np.int64)
    x[0] = rng.integers(0, n, n_particles)
    for t in range(1, n_samples):
        u = rng.random(n_particles)
        x[t] = np.minimum((u[None, :] > cum[:, x[t - 1]]).sum(axis=0), n - 1)
    return x


def numpy_counts(traj, lag, n):
    a, b = traj[:-lag].ravel(), traj[lag:].ravel()
    ok = (a >= 0) & (b >= 0)
    return np.bincount(b[ok] * n + a[ok], minlength=n * n).reshape(n, n)


def numpy_assign(grid, xy):
    # square grid: floor to the 10 x 10 squares, then look the squares up
    h = grid.diameter / grid.shape[0]
    i = np.clip(np.floor((xy[:, 0] + grid.radius) / h).astype(int), 0, grid.shape[0] - 1)
    j = np.clip(np.floor((xy[:, 1] + grid.radius) / h).astype(int), 0, grid.shape[1] - 1)
    return grid._square_table[j, i]


def speed(repeat):
    rng = np.random.default_rng(0)
    grid = CellGrid.paper(0.1)
    rows = []

    r = 0.05 * np.sqrt(rng.random(10**6))
    t = rng.random(10**6) * 2 * np.pi
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    assert np.array_equal(grid.assign(xy), numpy_assign(grid, xy))
    rows.append(("assign 1e6 points (paper grid)", best_of(lambda: grid.assign(xy), repeat),
                 best_of(lambda: numpy_assign(grid, xy), repeat), 1.0))

    traj = rng.integers(0, 88, size=(2000, 2000))
    lag = 10
    assert np.array_equal(mk.count_transitions(traj, lag), numpy_counts(traj, lag, 88))
    rows.append(("count 2000 particles x 2000 samples, sliding lag 10",
                 best_of(lambda: mk.count_transitions(traj, lag, n_cells=88), repeat),
                 best_of(lambda: numpy_counts(traj, lag, 88), repeat), 0.1))

    P = drum_like_P(grid, 1.2, 0.012)
    cells = simulate(P, 2000, 100, rng)
    model = mk.estimate(cells, 1, n_cells=88)
    rows.append(("1000 posterior CDI samples (88 cells, drum-like P)",
                 best_of(lambda: model.cdi_samples(1000, 1), max(1, repeat // 2)),
                 best_of(lambda: [an.cdi(p) for p in model.sample_P(1000, 1)],
                         max(1, repeat // 2)), 5.0))
    return rows


def accuracy(rng_seed=0, reps=4, n_post=300):
    grid = CellGrid.paper(0.1)
    rng = np.random.default_rng(rng_seed)
    out = []
    for label, theta, width in (("slow bed (rolling-like)", 0.3, 0.02),
                                ("moderate", 1.2, 0.012),
                                ("fast turnover", 2.5, 0.008)):
        P = drum_like_P(grid, theta, width)
        true = an.cdi(P)
        for n_p, n_s in ((300, 30), (2000, 30), (2000, 200)):
            vals = []
            for rep in range(reps):
                m = mk.estimate(simulate(P, n_p, n_s, rng), 1, n_cells=88)
                s = m.cdi_summary(0.95, n_post, rep)
                vals.append((s.value, s.low, s.high, s.corrected, s.corrected_low,
                             s.corrected_high, s.low <= true <= s.high,
                             s.corrected_low <= true <= s.corrected_high, s.resolved,
                             s.resolved_low, s.resolved_high,
                             s.resolved_low <= true <= s.resolved_high, s.noise_radius))
            v = np.array(vals, dtype=float)
            out.append({"case": label, "true_cdi": true, "particles": n_p,
                        "revolutions": n_s - 1, "cdi_estimate": v[:, 0].mean(),
                        "posterior_low": v[:, 1].mean(), "posterior_high": v[:, 2].mean(),
                        "corrected": v[:, 3].mean(), "corrected_low": v[:, 4].mean(),
                        "corrected_high": v[:, 5].mean(), "posterior_covers": v[:, 6].mean(),
                        "corrected_covers": v[:, 7].mean(), "resolved": v[:, 8].mean(),
                        "resolved_low": v[:, 9].mean(), "resolved_high": v[:, 10].mean(),
                        "resolved_covers": v[:, 11].mean(), "noise_radius": v[:, 12].mean(),
                        "reps": reps})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", metavar="OUT", default=None)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--accuracy", action="store_true", help="also run the CDI accuracy study")
    args = ap.parse_args(argv)
    rows = speed(args.repeat)
    print(f"{'task':<55} {'drumctl s':>10} {'numpy s':>10} {'speed-up':>9} {'target s':>9}")
    for name, ours, base, target in rows:
        ok = "ok" if ours < target else "MISSED"
        print(f"{name:<55} {ours:10.4f} {base:10.4f} {base / ours:9.1f} {target:9.2f} {ok}")
    result = {"speed": [{"task": n, "drumctl_s": o, "baseline_s": b, "speedup": b / o,
                         "target_s": t} for n, o, b, t in rows]}
    if args.accuracy:
        acc = accuracy()
        print("\nCDI accuracy on known drum-like operators (means over reps; intervals 95 %)")
        print(f"{'case':<24} {'N x rev':>10} {'true':>7} {'est.':>7} {'posterior':>16} "
              f"{'cov':>4} {'corr.':>7} {'interval':>16} {'cov':>4} {'resolved':>8} "
              f"{'interval':>16} {'cov':>4}")
        for r in acc:
            print(f"{r['case']:<24} {r['particles']:>5}x{r['revolutions']:<4} "
                  f"{r['true_cdi']:7.3f} {r['cdi_estimate']:7.3f} "
                  f"{r['posterior_low']:7.3f}..{r['posterior_high']:7.3f} "
                  f"{r['posterior_covers']:4.2f} {r['corrected']:7.3f} "
                  f"{r['corrected_low']:7.3f}..{r['corrected_high']:7.3f} "
                  f"{r['corrected_covers']:4.2f} {r['resolved']:8.3f} "
                  f"{r['resolved_low']:7.3f}..{r['resolved_high']:7.3f} "
                  f"{r['resolved_covers']:4.2f}")
        result["accuracy"] = acc
    if args.json:
        from drumctl.store import atomic_write_text

        atomic_write_text(args.json, json.dumps(result, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
