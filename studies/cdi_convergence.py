"""How the CDI converges: long runs of the paper drum, several seeds, every candidate estimator.

    python studies/cdi_convergence.py --out studies/out/cdi [--speeds 40,150,260]
        [--seeds 3] [--revolutions 100] [--warmup 5] [--warmup-at 260=60] [--workers 2]
    python studies/cdi_convergence.py --out DIR --analyse-only     # estimates again, no DEM
    python studies/cdi_convergence.py --out DIR --report DIR/cdi_convergence.json  # tables

Each (speed, seed) is one long DEM run of the paper drum (``Scene.paper()``, its own settled
bed per seed), ``--warmup`` revolutions (``--warmup-at RPM=N`` for one speed) then
``--revolutions`` learning revolutions, recorded
with positions only, cached in ``--out/runs`` under a name that holds every setting and the DEM
source hash.

From each run the one-revolution transitions (sliding starts) are counted once per (particle
group, revolution block): ``G`` groups of randomly drawn particles and one block per learning
revolution (the revolution a transition starts in). Every estimator below works on sums of those
counts, so a window of N revolutions and any resample of particle groups cost a sum, not a DEM run.

Estimators of the CDI from a window of N revolutions (``N`` in ``--windows``; all disjoint
windows of that length in the run are used, so short windows give many cases):

* ``headline``: drumctl's own, :func:`drumctl.markov.cdi_estimate` on the window's counts
  merged into its revolution blocks (bias extrapolated away in particles and revolutions; the
  variance over groups plus that over blocks, at the finer or coarser blocking level, less
  that over single cells, with Student's t);
* ``particles_only``: the same, extrapolated in particles only;
* ``components``: no extrapolation (eq. 19), the headline's interval;
* ``raw``: eq. 19 on P of the window's counts;
* ``posterior``: the Dirichlet-posterior bias correction and 95 % interval of
  :meth:`drumctl.markov.TransitionModel.cdi_summary` (the former headline);
* ``resolved``: eq. 19 over the modes above the posterior noise radius;
* ``bootstrap``: raw +- 1.96 sd over resamples of particle groups;
* ``twoway``: raw +- 1.96 sd over resamples of particle groups and revolutions at once (the
  pigeonhole bootstrap).

The exponent of the bias in particles is fitted per run from the CDI of all revolutions with
1/8 .. all of the particle groups (``CDI(f) = c + b f^-a``) and printed.

Calibration: the long-run CDI of a seed is its headline CDI over all ``--revolutions`` (and,
separately, its eq. 19). For every window of every seed, an estimator's interval *covers* when
it holds the long-run CDI of each *other* seed; the coverage is the share of (window, other
seed) cases that do. The report gives it for every window length, speed and estimator, with the
share of intervals that hold their own estimate, the mean and rms error against the long-run
values and the mean half-width, and for the headline the revolutions it needs for +-5 %. The
figure: CDI against learning revolutions (eq. 19 of the first N, the headline of every window)
and against particles, per speed and seed.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

ESTIMATORS = ("headline", "particles_only", "components", "raw", "posterior", "resolved",
              "bootstrap", "twoway")


def int_list(text: str) -> list[int]:
    return sorted({int(v) for v in text.split(",") if v.strip()})


def float_list(text: str) -> list[float]:
    return sorted({float(v) for v in text.split(",") if v.strip()})


def _scene(seed: int, rpm: float, args):
    from drumctl.scene import Scene

    run = {"seed": seed, "rpm": rpm}
    if args.time_step_fraction is not None:
        run["time_step_fraction"] = args.time_step_fraction
    return Scene.paper().updated(run=run)


def warmup_at(text: str) -> dict[float, int]:
    """``"260=50,210=20"`` as {260.0: 50, 210.0: 20}."""
    out = {}
    for part in filter(None, text.split(",")):
        rpm, _, revs = part.partition("=")
        try:
            out[float(rpm)] = int(revs)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"--warmup-at {text!r}: give RPM=REVOLUTIONS pairs, e.g. 260=50") from None
    return out


def _warmup(rpm: float, args) -> int:
    return args.warmup_at.get(float(rpm), args.warmup)


def _run_path(out: Path, rpm: float, seed: int, args) -> Path:
    from drumctl.dem import SOURCE_HASH

    dt = "" if args.time_step_fraction is None else f"_f{args.time_step_fraction:g}"
    return out / "runs" / (f"run_{rpm:g}rpm_seed{seed}_w{_warmup(rpm, args)}_"
                           f"r{args.revolutions}{dt}_{SOURCE_HASH}.h5")


def _run(task):
    """One long DEM run (cached); returns its path and wall seconds."""
    out, rpm, seed, args = task
    import numba

    from drumctl import dem
    from drumctl.errors import StoreError
    from drumctl.trajectory import Trajectory

    numba.set_num_threads(1)
    path = _run_path(out, rpm, seed, args)
    if path.exists():
        try:
            Trajectory.read(path)
            return str(path), 0.0
        except StoreError:
            pass
    scene = _scene(seed, rpm, args)
    t0 = time.perf_counter()
    bed = dem.settle(scene, progress=False)
    dem.run(scene, bed=bed, warmup_revolutions=_warmup(rpm, args), revolutions=args.revolutions,
            output=path, progress=False)
    return str(path), time.perf_counter() - t0


@njit(cache=True)
def _group_block_counts(cells, group, lag, spr, out):
    # out[g, b, to, from] += 1 for every particle p (group g = group[p]) and start sample s
    # (block b = s // spr) with both ends in a cell
    S, N = cells.shape
    for s in range(S - lag):
        b = s // spr
        for p in range(N):
            a = cells[s, p]
            c = cells[s + lag, p]
            if a >= 0 and c >= 0:
                out[group[p], b, c, a] += 1


def group_block_counts(path: str, groups: int, rng) -> tuple[np.ndarray, object]:
    """Counts (G, B, n, n) of one run's learning window, its grid, and the bed's slip per
    revolution (:func:`slip_per_revolution`)."""
    from drumctl.cells import CellGrid
    from drumctl.trajectory import Trajectory

    tr = Trajectory.read(path)
    spr = tr.samples_per_revolution
    grid = CellGrid.paper(tr.scene.drum.diameter)
    cells = grid.assign(tr.cross_section, drop_outside=True).astype(np.int32)
    n_p = cells.shape[1]
    group = rng.permutation(np.arange(n_p) % groups).astype(np.int32)
    blocks = (cells.shape[0] - 1 - spr) // spr + 1
    out = np.zeros((groups, blocks, grid.n_cells, grid.n_cells), dtype=np.int32)
    _group_block_counts(cells, group, spr, spr, out)
    return out, grid, slip_per_revolution(tr.cross_section, spr)


def slip_per_revolution(cross_section, spr: int) -> np.ndarray:
    """How far the bed falls behind the drum in each revolution, degrees: 360 less the mean
    angle the particles turn through about the axis (a ring turning with the wall: its slip; a
    flowing bed: about 360)."""
    xs = np.asarray(cross_section, dtype=float)
    # unwrapped sample by sample: a whole turn between two samples would not be seen
    turned = np.unwrap(np.arctan2(xs[:, :, 1], xs[:, :, 0]), axis=0)[::spr]
    return 360.0 - np.abs(np.degrees(np.diff(turned, axis=0)).mean(axis=1))


def _P(C: np.ndarray) -> np.ndarray:
    from drumctl.stochastic import counts_to_P

    return counts_to_P(np.asarray(C, dtype=float)[None])[0]


def _cdi(C) -> float:
    from drumctl.analysis import cdi

    return cdi(_P(C))


def _batch_cdi(stack: np.ndarray) -> np.ndarray:
    from drumctl.markov.resampling import _cdis

    return _cdis(np.asarray(stack, dtype=float))


def estimates(Cgb: np.ndarray, spr: int, grid, args, rng) -> dict:
    """Every estimator on one window: ``Cgb`` (G, N, n, n) counts per particle group and
    revolution of the window."""
    from drumctl.markov import cdi_estimate, estimate_from_counts
    from drumctl.markov.resampling import BLOCKS, _merged

    G, N = Cgb.shape[:2]
    Cg = Cgb.sum(axis=1)
    raw = _batch_cdi(Cg.sum(axis=0)[None])[0]
    model = estimate_from_counts(Cg.sum(axis=0), lag=spr, samples_per_revolution=spr,
                                 grid=grid)
    post = model.cdi_summary(n=args.posterior, rng=rng)
    draws = {"g": [], "t": []}
    for _ in range(args.bootstrap):
        by_group = Cg[rng.integers(0, G, size=G)]
        # particle groups and revolutions resampled at once (the pigeonhole bootstrap)
        both = Cgb[:, rng.integers(0, N, size=N)].sum(axis=1)[rng.integers(0, G, size=G)]
        draws["g"].append(_batch_cdi(by_group.sum(axis=0)[None])[0])
        draws["t"].append(_batch_cdi(both.sum(axis=0)[None])[0])
    sd = {k: float(np.std(v, ddof=1)) for k, v in draws.items()}
    units = _merged(Cgb, min(BLOCKS, N))

    def headline(over):
        e = cdi_estimate(units, n=args.bootstrap, rng=rng, halves=args.halves,
                         exponent=args.exponent, extrapolate=over)
        return (e.value, e.low, e.high)

    return {
        "headline": headline(("particles", "revolutions")),
        "particles_only": headline(("particles",)),
        "components": headline(()),
        "raw": (raw, math.nan, math.nan),
        "posterior": (post.corrected, post.corrected_low, post.corrected_high),
        "resolved": (post.resolved, post.resolved_low, post.resolved_high),
        "bootstrap": (raw, raw - 1.96 * sd["g"], raw + 1.96 * sd["g"]),
        "twoway": (raw, raw - 1.96 * sd["t"], raw + 1.96 * sd["t"]),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("studies/out/cdi"))
    ap.add_argument("--speeds", type=float_list, default=[40.0, 150.0, 260.0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--revolutions", type=int, default=100)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--warmup-at", type=warmup_at, default={}, metavar="RPM=N[,RPM=N]",
                    help="other warm-up revolutions at these speeds")
    ap.add_argument("--time-step-fraction", type=float, default=None,
                    help="of the Rayleigh step (default: the scene's own time step)")
    ap.add_argument("--windows", type=int_list, default=[5, 10, 20, 50],
                    help="window lengths N in learning revolutions")
    ap.add_argument("--particles", type=int_list, default=[250, 500, 1000, 2000],
                    help="particles kept for the CDI against particles (20 revolutions)")
    ap.add_argument("--groups", type=int, default=20, help="particle groups for resampling")
    ap.add_argument("--bootstrap", type=int, default=40, help="resamples per interval")
    ap.add_argument("--halves", type=int, default=1,
                    help="random splits into two halves per extrapolation")
    ap.add_argument("--exponent", type=float, default=1.0,
                    help="the bias falls as data^-exponent (extrapolated estimator)")
    ap.add_argument("--posterior", type=int, default=100, help="posterior samples per CDI")
    ap.add_argument("--max-windows", type=int, default=10, help="windows per length and run")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--seed", type=int, default=0, help="seed of the resampling")
    ap.add_argument("--report", type=Path, default=None, metavar="JSON",
                    help="no DEM, no estimates: coverage, tables and figure again from the "
                         "estimates in this cdi_convergence.json")
    ap.add_argument("--analyse-only", action="store_true",
                    help="no DEM: analyse the runs already in --out/runs")
    args = ap.parse_args(argv)
    out = args.out
    if args.report is not None:
        return _report_again(args)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    seeds = [201 + k for k in range(args.seeds)]
    tasks = sorted([(out, r, s, args) for r in args.speeds for s in seeds], key=lambda t: t[1])
    import multiprocessing

    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=ctx) as pool:
        if args.analyse_only:
            tasks = [t for t in tasks if _run_path(out, t[1], t[2], args).exists()]
            runs = {(t[1], t[2]): (str(_run_path(out, t[1], t[2], args)), 0.0) for t in tasks}
        else:
            runs = dict(zip([(t[1], t[2]) for t in tasks], pool.map(_run, tasks)))
        t_dem = time.perf_counter() - t0
        done = list(pool.map(_analyse, [(runs[(t[1], t[2])][0], t[1], t[2], args)
                                        for t in tasks]))
    report = {"speeds": {}, "args": {k: v for k, v in vars(args).items() if k != "out"},
              "dem_wall_time": t_dem}
    for rpm in args.speeds:
        per_seed = {s: d for r, s, d in done if r == rpm}
        if len(per_seed) < 2:
            continue
        report["speeds"][rpm] = {"seeds": per_seed, "coverage": _coverage(per_seed, args),
                                 "warmup": _warmup(rpm, args)}
        _print_coverage(rpm, report["speeds"][rpm]["coverage"])
    _finish(report, args)
    print(f"DEM wall time {t_dem:.0f} s; total {time.perf_counter() - t0:.0f} s")
    return 0


def _analyse(task):
    """Every estimate of one run: (rpm, seed, results)."""
    path, rpm, seed, args = task
    rng = np.random.default_rng([args.seed, seed, int(rpm)])
    Cgb, grid, slip = group_block_counts(path, args.groups, rng)
    spr = 10
    B = Cgb.shape[1]
    long_raw = _cdi(Cgb.sum(axis=(0, 1)))
    long_est = estimates(Cgb, spr, grid, args, rng)
    windows = {}
    for N in args.windows:
        if N > B:
            continue
        starts = list(range(0, B - N + 1, N))[:args.max_windows]
        windows[N] = [estimates(Cgb[:, b:b + N], spr, grid, args, rng) for b in starts]
    against_particles = {}
    for n_keep in args.particles:
        g_keep = max(1, round(args.groups * n_keep / 2000))
        N = min(20, B)
        against_particles[n_keep] = [
            _cdi(Cgb[rng.permutation(args.groups)[:g_keep], :N].sum(axis=(0, 1)))
            for _ in range(5)]
    fracs, curve, a_fit = _data_curve(Cgb, rng)
    print(f"{rpm:g} rpm seed {seed}: long-run CDI {long_est['headline'][0]:.3f} (eq. 19 "
          f"{long_raw:.3f}); bias exponent in particles fitted {a_fit:.2f}", flush=True)
    return rpm, seed, {
        "data_fractions": fracs, "data_curve": curve, "bias_exponent": a_fit,
        "long_raw": long_raw,
        "long": long_est, "windows": windows, "against_particles": against_particles,
        "slip_deg_per_revolution": slip,
        "per_revolution_revs": _grid_revs(B),
        "per_revolution_raw": [_cdi(Cgb[:, :k].sum(axis=(0, 1))) for k in _grid_revs(B)]}


def _data_curve(Cgb: np.ndarray, rng, picks: int = 4):
    """CDI of all revolutions with a fraction f of the particle groups, and the exponent ``a``
    of ``CDI(f) = c + b f^-a`` fitted to it (least squares in c, b for each a of a grid)."""
    G = Cgb.shape[0]
    Cg = Cgb.sum(axis=1)
    fracs = [1 / 8, 1 / 4, 1 / 2, 1.0]
    curve = [float(np.mean([_cdi(Cg[rng.permutation(G)[:max(1, round(f * G))]].sum(axis=0))
                            for _ in range(picks if f < 1 else 1)])) for f in fracs]
    f, y = np.array(fracs), np.array(curve)
    best = (math.inf, math.nan)
    for a in np.linspace(0.1, 2.0, 39):
        X = np.column_stack([np.ones_like(f), f ** -a])
        res = y - X @ np.linalg.lstsq(X, y, rcond=None)[0]
        best = min(best, (float(res @ res), float(a)))
    return fracs, curve, best[1]


def _grid_revs(B: int) -> list[int]:
    revs = sorted({1, 2, 3, 5, 7, 10, 15, 20, 30, 50, 70, 100, B})
    return [k for k in revs if k <= B]


def _coverage(per_seed: dict, args) -> dict:
    """Coverage of every estimator's interval, per window length, against two references."""
    cov = {}
    for N in args.windows:
        for ref in ("long_raw", "long_headline"):
            for est in ESTIMATORS:
                hit = tot = own = n_own = 0
                err, half = [], []
                for s, d in per_seed.items():
                    for w in d["windows"].get(N, []):
                        value, lo, hi = w[est]
                        if math.isfinite(lo):
                            n_own += 1
                            own += lo <= value <= hi
                            half.append(0.5 * (hi - lo))
                        for s2, d2 in per_seed.items():
                            if s2 == s:
                                continue
                            target = (d2["long_raw"] if ref == "long_raw"
                                      else d2["long"]["headline"][0])
                            err.append(value - target)
                            if math.isfinite(lo):
                                tot += 1
                                hit += lo <= target <= hi
                if err:
                    cov[f"{N}|{ref}|{est}"] = {
                        "coverage": hit / tot if tot else math.nan, "cases": tot,
                        "holds_own_estimate": own / n_own if n_own else math.nan,
                        "mean_error": float(np.mean(err)),
                        "rms_error": float(np.sqrt(np.mean(np.square(err)))),
                        "mean_halfwidth": float(np.mean(half)) if half else math.nan}
    return cov


def _print_coverage(rpm: float, cov: dict) -> None:
    print(f"\n{rpm:g} rpm: coverage of the other seeds' long-run CDI (raw | headline), "
          "mean error against it, share of intervals holding their own estimate")
    print(f"{'N':>4} {'estimator':>23} {'cover raw':>9} {'cover ext':>9} {'err raw':>8} "
          f"{'err ext':>8} {'rms raw':>8} {'halfw':>7} {'own':>5} {'cases':>5}")
    keys = sorted({(int(k.split('|')[0]), k.split('|')[2]) for k in cov})
    for N, est in keys:
        a, b = cov[f"{N}|long_raw|{est}"], cov[f"{N}|long_headline|{est}"]
        print(f"{N:4d} {est:>23} {a['coverage']:9.2f} {b['coverage']:9.2f} "
              f"{a['mean_error']:8.3f} {b['mean_error']:8.3f} {a['rms_error']:8.3f} "
              f"{a['mean_halfwidth']:7.3f} {a['holds_own_estimate']:5.2f} {a['cases']:5d}")


def _report_again(args) -> int:
    report = json.loads(args.report.read_text())
    for rpm, d in report["speeds"].items():
        for v in d["seeds"].values():
            v["windows"] = {int(n): w for n, w in v["windows"].items()}
        d["coverage"] = _coverage(d["seeds"], args)
        _print_coverage(float(rpm), d["coverage"])
    _finish(report, args)
    return 0


def _finish(report: dict, args) -> None:
    """The headline table printed, the report and its figure written to ``--out``."""
    from drumctl.store import atomic_write_text

    report["headline"] = headline_table(report)
    print(_format_headline(report["headline"]))
    atomic_write_text(args.out / "cdi_convergence.json", json.dumps(report, indent=1,
                                                                    default=_plain))
    atomic_write_text(args.out / "table.md", markdown_headline(report["headline"]))
    _plot(report, args, args.out / "cdi_convergence.png")


def headline_table(report: dict, share: float = 0.05) -> list[dict]:
    """Per speed and window length: the headline CDI's calibration and the revolutions it needs
    for +- ``share`` of the CDI.

    ``revolutions_for_share`` projects them from the interval: its half-width falls as
    ``N^-1/2`` with the learning revolutions N, so ``N * (halfwidth / (share * CDI))**2``.
    ``within_share`` says whether the measured error already is that small: 1.96 times the rms
    error against the other seeds' long-run CDI at most ``share`` of the CDI.
    """
    rows = []
    for rpm, d in report["speeds"].items():
        seeds = d["seeds"]
        cdi = float(np.mean([v["long"]["headline"][0] for v in seeds.values()]))
        spread = float(np.std([v["long"]["headline"][0] for v in seeds.values()], ddof=1))
        for N in sorted({int(n) for v in seeds.values() for n in v["windows"]}):
            c = d["coverage"].get(f"{N}|long_raw|headline")
            h = d["coverage"].get(f"{N}|long_headline|headline")
            if c is None:
                continue
            r = d["coverage"][f"{N}|long_headline|raw"]
            rows.append({"rpm": float(rpm), "warmup": d.get("warmup"), "N": N,
                         "long_run_cdi": cdi,
                         "raw_mean_error": r["mean_error"],
                         "long_run_spread": spread, "coverage": h["coverage"],
                         "coverage_raw_reference": c["coverage"], "cases": h["cases"],
                         "mean_error": h["mean_error"], "rms_error": h["rms_error"],
                         "mean_halfwidth": h["mean_halfwidth"],
                         "holds_own_estimate": h["holds_own_estimate"],
                         "revolutions_for_share": N * (h["mean_halfwidth"] / (share * cdi)) ** 2
                         if cdi > 0 else math.inf,
                         "within_share": 1.96 * h["rms_error"] <= share * cdi})
    return rows


def _format_headline(rows: list[dict]) -> str:
    head = (f"\nheadline CDI: coverage of the other seeds' long-run CDI, its error, half-width, "
            f"and revolutions projected for +-5 %\n{'rpm':>5} {'N':>4} {'long-run':>8} "
            f"{'cover':>6} {'(raw)':>6} {'error':>7} {'eq.19':>7} {'rms':>6} {'halfw':>6} "
            f"{'own':>4} {'N(5%)':>7} {'rms ok':>6}")
    lines = [head]
    for r in rows:
        lines.append(f"{r['rpm']:5g} {r['N']:4d} {r['long_run_cdi']:8.3f} {r['coverage']:6.2f} "
                     f"{r['coverage_raw_reference']:6.2f} {r['mean_error']:7.3f} "
                     f"{r['raw_mean_error']:7.3f} "
                     f"{r['rms_error']:6.3f} {r['mean_halfwidth']:6.3f} "
                     f"{r['holds_own_estimate']:4.2f} {r['revolutions_for_share']:7.0f} "
                     f"{'yes' if r['within_share'] else 'no':>6}")
    return "\n".join(lines)


def markdown_headline(rows: list[dict]) -> str:
    """The headline table (:func:`headline_table`) as Markdown."""
    lines = ["| rpm | warm-up | N | long-run CDI (mean of the seeds) | coverage | mean error | "
             "eq. 19 mean error | rms error | mean half-width |", "|---" * 9 + "|"]
    for r in rows:
        lines.append(f"| {r['rpm']:g} | {r['warmup']} | {r['N']} | {r['long_run_cdi']:.3f} | "
                     f"{r['coverage']:.2f} | {r['mean_error']:+.3f} | "
                     f"{r['raw_mean_error']:+.3f} | {r['rms_error']:.3f} | "
                     f"{r['mean_halfwidth']:.3f} |")
    return "\n".join(lines) + "\n"


def _plain(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x).__name__)


def _plot(report, args, path: Path) -> None:
    from drumctl import plots

    speeds = list(report["speeds"])
    fig, axes = plots.new_figure(2, len(speeds), figsize=(4.2 * len(speeds), 7.0), squeeze=False)
    for c, rpm in enumerate(speeds):
        ax, bx = axes[0, c], axes[1, c]
        seeds = report["speeds"][rpm]["seeds"]
        for k, (s, d) in enumerate(seeds.items()):
            ax.plot(d["per_revolution_revs"], d["per_revolution_raw"], "-", lw=1, color=f"C{k}",
                    label=f"seed {s}: eq. 19, first N revolutions")
            ax.axhline(d["long"]["headline"][0], color=f"C{k}", ls=":", lw=1)
            for N, ws in d["windows"].items():
                x = float(N) * (1.0 + 0.06 * (k - 1)) * (1.0 + 0.012 * np.arange(len(ws)))
                v = np.array([w["headline"] for w in ws])
                ax.errorbar(x, v[:, 0], yerr=[v[:, 0] - v[:, 1], v[:, 2] - v[:, 0]], fmt="o",
                            ms=2, lw=0.6, color=f"C{k}",
                            label=f"seed {s}: headline, 95 %, per window" if N == min(
                                d["windows"], key=int) else None)
            ns = sorted(d["against_particles"], key=int)
            bx.plot([int(n) for n in ns], [np.mean(d["against_particles"][n]) for n in ns],
                    "o-", color=f"C{k}", ms=3, label=f"seed {s}")
        ax.set_xscale("log")
        ax.set_xlabel("learning revolutions N")
        ax.set_ylabel("CDI")
        warm = report["speeds"][rpm].get("warmup")
        ax.set_title(f"{float(rpm):g} rpm" + (f", {warm} warm-up revolutions" if warm else "")
                     + f"\n(dotted: each seed's headline CDI from all "
                     f"{max(d['per_revolution_revs'])} revolutions)", fontsize=8)
        bx.set_xscale("log")
        bx.set_xlabel("particles sampled (20 revolutions)")
        bx.set_ylabel("raw CDI")
    axes[0, 0].legend(fontsize=6)
    plots.save(fig, path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
