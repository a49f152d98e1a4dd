"""The DEM time step from evidence: the paper drum at several time-step fractions and seeds.

    python -m studies.timestep --out studies/out/timestep [--speeds 40,150,260]
        [--fractions 0.1,0.2,0.3,0.4,0.5] [--seeds 3] [--revolutions 12] [--warmup 2]
        [--workers 2]

The paper drum with end walls (``Scene.paper()``, every value but the time step), at a rolling,
a cataracting and a centrifuging speed. Every seed settles its own bed (its own random fill) at
the reference fraction (the smallest); each (seed, speed, fraction) run starts from that bed at
rest and is recorded from the start with velocities, ``--warmup`` revolutions then
``--revolutions`` learning revolutions. Measured per run, on the learning window:

* P (88 cells, lag one revolution) and its CDI (eq. 19);
* the occupancy of the cells (mean share of particles per cell);
* the dynamic angle of repose (mean over samples, :func:`drumctl.kinematics.surface_angle`);
* the lock-in revolution: the first revolution (from the start, warm-up included) whose mean
  co-rotating share is at least the centrifuging threshold (none if the bed never locks in).

Runs at two time steps follow different chaotic trajectories after a few revolutions, so a
fraction is compared with the reference by statistics, against the **seed spread** (the
differences between runs of different beds), as two samples of ``--seeds`` runs each:

* the CDI, the angle of repose and the lock-in revolution: the difference of the means over the
  seeds, against twice its standard error from the pooled seed-to-seed variance (for the lock-in
  at least one revolution; a bed that locks in at one time step and not at the other differs);
* P (column TV over the reference's columns with exits) and the occupancy (TV): the mean distance
  of the fraction's runs to the reference runs of the *other* seeds, against the mean distance
  between reference runs of different seeds; the excess must stay within twice its standard
  error.

A fraction is *indistinguishable* at a speed when every measure passes. Cost: CPU seconds per
simulated revolution, as a ratio to the reference's, from the same invocation.

Beside the bed, one closed-form check: a binary collision of two of the scene's particles
(:func:`drumctl.dem.impact.impact`, the drum's own kernels) at 0.3, 1 and 2 m/s each, at every
fraction; its normal restitution against the material's (the contact is resolved in fewer steps
as the time step grows, and the rebound becomes too elastic).

Runs are cached in ``--out/runs`` under names that hold every setting, so a re-run resumes.
"""

from __future__ import annotations

import os

# One core per run: BLAS threads must be fixed before numpy loads its BLAS.
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

MEASURES = ("col_tv", "cdi", "occupancy_tv", "angle", "lock_in")
DISTANCES = ("col_tv", "occupancy_tv")  # compared as distances between runs; the rest as means


def float_list(text: str) -> list[float]:
    try:
        vals = sorted({float(v) for v in text.split(",") if v.strip()})
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: comma-separated numbers") from None
    if not vals or vals[0] <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: positive numbers are required")
    return vals


def _scene(seed: int, fraction: float, rpm: float = 40.0):
    from drumctl.scene import Scene

    return Scene.paper().updated(run={"time_step_fraction": fraction, "seed": seed,
                                      "rpm": rpm})


def _bed_path(out: Path, seed: int, fraction: float) -> Path:
    return out / "runs" / f"bed_seed{seed}_f{fraction:g}.h5"


def _run_path(out: Path, job) -> Path:
    seed, rpm, frac, warm, revs = job
    return out / "runs" / f"run_seed{seed}_{rpm:g}rpm_f{frac:g}_w{warm}_r{revs}.h5"


def _settle(args):
    out, seed, fraction = args
    import warnings

    from drumctl import dem

    path = _bed_path(out, seed, fraction)
    if not path.exists():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # fractions above 0.3 warn; that is the point
            dem.settle(_scene(seed, fraction), progress=False).write(path)
    return str(path)


def _run(args):
    """One DEM run (cached); returns its CPU seconds per revolution."""
    out, job, ref_fraction = args
    import warnings

    import numba

    from drumctl import dem
    from drumctl.trajectory import Trajectory

    numba.set_num_threads(1)
    seed, rpm, frac, warm, revs = job
    path = _run_path(out, job)
    cost_path = path.with_suffix(".json")
    if path.exists() and cost_path.exists():
        try:
            Trajectory.read(path)
            return json.loads(cost_path.read_text())
        except Exception:  # noqa: BLE001 - a damaged cache entry is run again
            pass
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = _scene(seed, frac, rpm)
    bed = dem.Bed.read(_bed_path(out, seed, ref_fraction))
    c0, t0 = time.process_time(), time.perf_counter()
    dem.run(scene, bed=bed, warmup_revolutions=0, revolutions=warm + revs, velocities=True,
            output=path, progress=False)
    cost = {"cpu_per_rev": (time.process_time() - c0) / (warm + revs),
            "wall_per_rev": (time.perf_counter() - t0) / (warm + revs),
            "time_step": scene.time_step, "steps_per_revolution": scene.steps_per_revolution}
    cost_path.write_text(json.dumps(cost))
    return cost


def statistics(path: Path, warm: int) -> dict:
    """P, CDI, occupancy, angle of repose and lock-in revolution of one cached run."""
    from drumctl import analysis, markov
    from drumctl.cells import CellGrid
    from drumctl.kinematics import THRESHOLDS, sample_measures
    from drumctl.trajectory import Trajectory

    tr = Trajectory.read(path)
    spr = tr.samples_per_revolution
    grid = CellGrid.paper(tr.scene.drum.diameter)
    learn = tr.select(slice(warm * spr, None))
    cells = grid.assign(learn.cross_section, drop_outside=True)
    model = markov.estimate(cells, spr, rpm=float(tr.rpm[0]), grid=grid,
                            samples_per_revolution=spr, n_cells=grid.n_cells)
    occ = np.bincount(cells[cells >= 0].ravel(), minlength=grid.n_cells).astype(float)
    m = sample_measures(tr)
    revs = (tr.n_samples - 1) // spr
    co = m["co_rotating"][:revs * spr].reshape(revs, spr).mean(axis=1)
    locked = np.flatnonzero(co >= THRESHOLDS["co_rotating"])
    angle = m["angle_of_repose"][warm * spr:]
    return {"P": model.P, "exits": np.asarray(model.counts).sum(axis=0) > 0,
            "cdi": analysis.cdi(model.P), "occupancy": occ / occ.sum(),
            "angle": float(np.nanmean(angle)) if np.any(np.isfinite(angle)) else math.nan,
            "lock_in": int(locked[0]) + 1 if locked.size else None,
            "co_rotating_per_revolution": co}


def distances(a: dict, b: dict) -> dict:
    """Column TV of P (over ``b``'s columns with exits) and occupancy TV between two runs."""
    from drumctl.stochastic import tv_distance

    cols = np.flatnonzero(b["exits"])
    col_tv = float(np.mean(tv_distance(a["P"][:, cols], b["P"][:, cols], axis=0)))
    return {"col_tv": col_tv, "occupancy_tv": float(tv_distance(a["occupancy"], b["occupancy"]))}


def compare(runs: list, refs: list) -> dict:
    """``{measure: (difference, allowed)}`` of a fraction's runs against the reference runs
    (one per seed, in the same seed order); see the module docstring for the tests."""
    out = {}
    others = [distances(a, b) for i, a in enumerate(runs) for j, b in enumerate(refs) if i != j]
    spread = [distances(a, b) for a, b in itertools.combinations(refs, 2)]
    for k in DISTANCES:
        x, y = np.array([d[k] for d in others]), np.array([d[k] for d in spread])
        se = math.sqrt(np.var(x, ddof=1) / x.size + np.var(y, ddof=1) / y.size)
        out[k] = (float(x.mean() - y.mean()), 2.0 * se)
    n = len(runs)
    for k in ("cdi", "angle", "lock_in"):
        a, b = [r[k] for r in runs], [r[k] for r in refs]
        if k == "lock_in" and (None in a or None in b):
            same = all(v is None for v in a + b)
            out[k] = (0.0 if same else math.inf, 0.0)
            continue
        a, b = np.asarray(a, float), np.asarray(b, float)
        sp = math.sqrt(0.5 * (np.var(a, ddof=1) + np.var(b, ddof=1)))
        allow = 2.0 * sp * math.sqrt(2.0 / n)
        out[k] = (float(abs(a.mean() - b.mean())), max(allow, 1.0) if k == "lock_in" else allow)
    return out


def collision_restitution(fractions, speeds=(0.3, 1.0, 2.0)) -> list[dict]:
    """Normal restitution of a binary collision of the scene's particles at each fraction."""
    from drumctl.dem.contact import effective_moduli
    from drumctl.dem.impact import hertz_contact_time, impact

    scene = _scene(0, fractions[0])
    p, m = scene.particles, scene.material
    estar, _ = effective_moduli(m.youngs_modulus, m.poisson_ratio)
    out = []
    for v in speeds:
        # two spheres approaching each other at v each: m* = m/2, R* = R/2, closing speed 2v
        tc = hertz_contact_time(0.5 * p.mass, 0.5 * p.radius, estar, 2.0 * v)
        steps = [max(3, round(tc / (f * scene.rayleigh_time_step))) for f in fractions]
        e = [impact(p.radius, p.density, m.youngs_modulus, m.poisson_ratio, v,
                    restitution=m.restitution, steps_per_contact=n).normal_restitution
             for n in steps]
        out.append({"speed": v, "contact_time": tc, "steps_per_contact": steps,
                    "restitution": e})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("studies/out/timestep"))
    ap.add_argument("--speeds", type=float_list, default=[40.0, 150.0, 260.0])
    ap.add_argument("--fractions", type=float_list, default=[0.1, 0.2, 0.3, 0.4, 0.5],
                    help="time step / Rayleigh step; the smallest is the reference")
    ap.add_argument("--seeds", type=int, default=3, help="beds (random fills) per setting")
    ap.add_argument("--revolutions", type=int, default=12, help="learning revolutions")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args(argv)
    if args.seeds < 2:
        ap.error("--seeds must be at least 2 (the yardstick is the seed spread)")
    out = args.out
    (out / "runs").mkdir(parents=True, exist_ok=True)
    ref = args.fractions[0]
    seeds = [101 + k for k in range(args.seeds)]
    jobs = [(s, rpm, f, args.warmup, args.revolutions)
            for rpm in args.speeds for f in args.fractions for s in seeds]
    # the most expensive first (slow drum, small step), so the pool ends evenly
    jobs.sort(key=lambda j: -(60.0 / j[1]) / j[2])
    t0 = time.perf_counter()
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")  # no forked numba or thread state
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=ctx) as pool:
        list(pool.map(_settle, [(out, s, ref) for s in seeds]))
        costs = dict(zip(jobs, pool.map(_run, [(out, j, ref) for j in jobs])))
    wall = time.perf_counter() - t0

    import warnings

    from drumctl.scene import SceneWarning

    warnings.simplefilter("ignore", SceneWarning)  # the large fractions warn, by design
    stats = {j: statistics(_run_path(out, j), args.warmup) for j in jobs}
    rows, verdicts = [], {}
    for rpm in args.speeds:
        refs = [stats[(s, rpm, ref, args.warmup, args.revolutions)] for s in seeds]
        ref_cost = np.mean([costs[(s, rpm, ref, args.warmup, args.revolutions)]["cpu_per_rev"]
                            for s in seeds])
        for f in args.fractions:
            runs = [(s, rpm, f, args.warmup, args.revolutions) for s in seeds]
            row = {"rpm": rpm, "fraction": f, "time_step": costs[runs[0]]["time_step"],
                   "cost_ratio": float(np.mean([costs[j]["cpu_per_rev"] for j in runs])
                                       / ref_cost),
                   "cdi_mean": float(np.mean([stats[j]["cdi"] for j in runs])),
                   "angle_mean": float(np.mean([stats[j]["angle"] for j in runs])),
                   "lock_in": [stats[j]["lock_in"] for j in runs]}
            if f != ref:
                test = compare([stats[j] for j in runs], refs)
                ok = {k: test[k][0] <= test[k][1] for k in MEASURES}
                row.update({f"{k}_difference": test[k][0] for k in MEASURES})
                row.update({f"{k}_allowed": test[k][1] for k in MEASURES})
                row["indistinguishable"] = all(ok.values())
                row["failing"] = [k for k in MEASURES if not ok[k]]
                verdicts.setdefault(f, []).append(row["indistinguishable"])
            rows.append(row)
    largest = max([f for f, v in verdicts.items() if all(v)] + [ref])
    collisions = collision_restitution(args.fractions)
    _print(rows)
    print("\nbinary collision, normal restitution (material: "
          f"{_scene(seeds[0], ref).material.restitution:g}):")
    for c in collisions:
        print(f"  {c['speed']:g} m/s: " + ", ".join(
            f"{f:g}: {e:.3f} ({n} steps)" for f, e, n in zip(
                args.fractions, c["restitution"], c["steps_per_contact"])))
    print(f"\nlargest fraction indistinguishable from {ref:g} at every speed: {largest:g}")
    print(f"wall time of this invocation: {wall:.0f} s on {args.workers} workers")
    payload = {"speeds": args.speeds, "fractions": args.fractions, "seeds": seeds,
               "revolutions": args.revolutions, "warmup": args.warmup, "reference": ref,
               "rows": rows, "largest_indistinguishable": largest, "wall_time": wall,
               "collisions": collisions}
    from drumctl.store import atomic_write_text

    atomic_write_text(out / "timestep.json", json.dumps(payload, indent=1, default=_plain))
    _plot(rows, args, out / "timestep.png")
    return 0


def _plain(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if x == math.inf:
        return "inf"
    raise TypeError(type(x).__name__)


def _print(rows) -> None:
    head = (f"{'rpm':>5} {'frac':>5} {'dt s':>9} {'cost':>5} {'CDI':>6} {'angle':>6} "
            f"{'colTV':>13} {'dCDI':>11} {'occTV':>13} {'dangle':>11} {'lock-in':>14}  verdict")
    print(head)
    print("-" * len(head))
    def pair(r, k, fmt):
        if f"{k}_difference" not in r:
            return "-"
        return f"{format(r[f'{k}_difference'], fmt)}/{format(r[f'{k}_allowed'], fmt)}"

    for r in rows:
        verdict = ("reference" if "indistinguishable" not in r else
                   "same" if r["indistinguishable"] else "differs: " + ",".join(r["failing"]))
        print(f"{r['rpm']:5g} {r['fraction']:5g} {r['time_step']:9.3g} {r['cost_ratio']:5.2f} "
              f"{r['cdi_mean']:6.2f} {r['angle_mean']:6.1f} {pair(r, 'col_tv', '.3f'):>13} "
              f"{pair(r, 'cdi', '.2f'):>11} {pair(r, 'occupancy_tv', '.3f'):>13} "
              f"{pair(r, 'angle', '.1f'):>11} {str(r['lock_in']):>14}  {verdict}")
    print("(difference to the reference / allowed by the seed spread; TV columns: the excess of "
          "the distance to other seeds' reference runs over the reference runs' own)")


def _plot(rows, args, path: Path) -> None:
    from drumctl import plots

    keys = [("col_tv", "column TV of P: excess"), ("cdi", "|delta mean CDI|"),
            ("occupancy_tv", "occupancy TV: excess"), ("angle", "|delta mean angle| (deg)")]
    fig, axes = plots.new_figure(1, len(keys), figsize=(4.0 * len(keys), 3.4))
    for ax, (k, label) in zip(axes, keys):
        for c, rpm in enumerate(args.speeds):
            sel = [r for r in rows if r["rpm"] == rpm and f"{k}_difference" in r]
            x = [r["fraction"] for r in sel]
            ax.plot(x, [r[f"{k}_difference"] for r in sel], "o-", color=f"C{c}",
                    label=f"{rpm:g} rpm")
            ax.plot(x, [r[f"{k}_allowed"] for r in sel], ":", color=f"C{c}", lw=1)
        ax.set_xlabel("time step / Rayleigh step")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7, title="dotted: allowed by the seed spread", title_fontsize=7)
    fig.suptitle(f"paper drum, {args.revolutions} learning revolutions, {len(rows) and args.seeds}"
                 f" seeds: difference to the {args.fractions[0]:g} reference", fontsize=9)
    plots.save(fig, path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
