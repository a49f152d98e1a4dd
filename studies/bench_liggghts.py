"""drumctl's DEM against LIGGGHTS 3.8 on the same drum at several speeds: speed, bed, P, CDI.

    python -m studies.bench_liggghts --rpm-list 40,150,210,260 --revolutions 20 --warmup 2 \\
        --json docs/peer/liggghts.json
    python -m studies.bench_liggghts --rpm-list 210 --seeds 1,2 --segments 384 --json FILE

Both codes run the paper's drum with end walls turning with the drum (the default scene; a
LIGGGHTS mesh cannot cross a periodic boundary), the same contact law, time step and sampling.
LIGGGHTS reads the deck and STL files written by ``drumctl export liggghts``; its dump
(positions and velocities) is read back with drumctl's LIGGGHTS reader and identified and
labelled with the same code as drumctl's own trajectory. Each speed compares:

* the cell occupancy of the bed (TV distance), the CDI (eq. 19), sigma1 of P - I, the dynamic
  angle of repose, and the columns of P both codes sampled well (mean column TV);
* the co-rotating share per revolution from the start (warm-up included): how the bed locks in
  when it centrifuges, and the regime each code's bed shows over the learning window.

Speed is quoted as particle-steps per second of the rotating phase (LIGGGHTS' own "Loop time";
drumctl timed after its kernels are loaded) and as their ratio. The LIGGGHTS and drumctl runs of
all speeds are spread over ``--workers`` processes (longest first), so the two codes share the
machine's load alike. Needs the Debian package ``liggghts`` (``apt-get install liggghts``).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def _scene(rpm: float, args, seed: int | None = None):
    from drumctl.scene import Scene

    scene = Scene.paper()
    run = {"rpm": rpm, "revolutions": args.revolutions, "warmup_revolutions": args.warmup,
           "seed": scene.run.seed if seed is None else seed}
    if args.time_step is not None:  # the scene checks it
        run.update(time_step=args.time_step, time_step_fraction=None)
    return scene.updated(particles={"count": args.particles}, run=run)


def _run_liggghts(task):
    """Run LIGGGHTS on one speed; returns the case folder and its speed."""
    rpm, seed, args, exe = task
    from drumctl.export import export_liggghts

    scene = _scene(rpm, args, seed)
    case = (args.keep / f"{rpm:g}rpm_seed{seed}") if args.keep else Path(
        tempfile.mkdtemp(prefix=f"drumctl-liggghts-{rpm:g}-{seed}-"))
    info = export_liggghts(scene, case, segments=args.segments)
    t = time.perf_counter()
    proc = subprocess.run([exe, "-in", "in.drum"], cwd=case, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"LIGGGHTS failed at {rpm:g} rpm:\n{proc.stdout[-2000:]}\n"
                           f"{proc.stderr[-2000:]}")
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps with (\d+) "
                       r"atoms", proc.stdout)
    sec, steps, atoms = float(loops[-1][0]), int(loops[-1][1]), int(loops[-1][2])
    return {"code": "liggghts", "rpm": rpm, "seed": seed, "case": str(case), "atoms": atoms,
            "rate": steps * atoms / sec, "wall": wall, "time_step": info["time_step"]}


def _run_drumctl(task):
    """Run drumctl on one speed (one thread); returns the trajectory file and its speed."""
    rpm, seed, args, out = task
    import numba

    from drumctl import dem

    numba.set_num_threads(1)
    scene = _scene(rpm, args, seed)
    bed = dem.settle(scene, progress=False)  # loads the kernels before the timing
    path = out / f"drumctl_{rpm:g}rpm_seed{seed}.h5"
    t = time.perf_counter()
    dem.run(scene, bed=bed, warmup_revolutions=0,
            revolutions=args.warmup + args.revolutions, velocities=True, output=path,
            progress=False)
    sec = time.perf_counter() - t
    steps = (args.warmup + args.revolutions) * scene.steps_per_revolution
    return {"code": "drumctl", "rpm": rpm, "seed": seed, "path": str(path),
            "rate": steps * scene.particles.count / sec, "wall": sec,
            "time_step": scene.time_step}


def _compare(rpm, lig, dc, args) -> dict:
    from drumctl import analysis, markov
    from drumctl.cells import CellGrid
    from drumctl.kinematics import regime_meta, sample_measures
    from drumctl.stochastic import tv_distance
    from drumctl.trajectory import Trajectory, read_liggghts_dump

    scene = _scene(rpm, args)
    spr = scene.run.samples_per_revolution
    grid = CellGrid.paper(scene.drum.diameter)
    # The dump's time step is the deck's (shortened so that dumps fall on the revolution grid).
    full = {"liggghts": read_liggghts_dump(Path(lig["case"]) / "dump.drum", spr, rpm=rpm,
                                           time_step=lig["time_step"], scene=scene),
            "drumctl": Trajectory.read(dc["path"])}
    # LIGGGHTS dumps the warm-up too, from the end of the settling; so does our drumctl run.
    res = {}
    for code, tr in full.items():
        learn = tr.select(slice(args.warmup * spr, None))
        model = markov.estimate_from_trajectory(learn, grid=grid)
        cells = grid.assign(learn.cross_section, drop_outside=True)
        occ = np.bincount(cells[cells >= 0], minlength=grid.n_cells).astype(float)
        m = sample_measures(tr)
        revs = (tr.n_samples - 1) // spr
        co = m["co_rotating"][:revs * spr].reshape(revs, spr).mean(axis=1)
        angle = m["angle_of_repose"][args.warmup * spr:]
        res[code] = {"model": model, "occupancy": occ / occ.sum(),
                     "co_rotating_per_revolution": co.tolist(),
                     "regime": regime_meta(learn)["regime"],
                     "angle": float(np.nanmean(angle)) if np.any(np.isfinite(angle))
                     else float("nan")}
    a, b = res["liggghts"], res["drumctl"]
    out_a, out_b = a["model"].counts.sum(axis=0), b["model"].counts.sum(axis=0)
    well = (out_a >= args.min_counts) & (out_b >= args.min_counts)
    col_tv = tv_distance(a["model"].P[:, well], b["model"].P[:, well], axis=0)
    cdi = {c: analysis.cdi(r["model"].P) for c, r in res.items()}
    return {
        "rpm": rpm,
        "seed": lig["seed"],
        "time_step": {"liggghts": lig["time_step"], "drumctl": dc["time_step"]},
        "particle_steps_per_second": {"liggghts": lig["rate"], "drumctl": dc["rate"]},
        "speed_ratio_drumctl_over_liggghts": dc["rate"] / lig["rate"],
        "cdi": cdi,
        "cdi_difference": abs(cdi["liggghts"] - cdi["drumctl"]),
        "cdi_relative_difference": (abs(cdi["liggghts"] - cdi["drumctl"]) / cdi["liggghts"]
                                    if cdi["liggghts"] > 0 else float("nan")),
        "sigma1": {c: float(analysis.singular_values(r["model"].P)[0]) for c, r in res.items()},
        "angle_of_repose_deg": {c: r["angle"] for c, r in res.items()},
        "occupancy_tv": float(tv_distance(a["occupancy"], b["occupancy"])),
        "well_sampled_columns": int(well.sum()),
        "P_column_tv_mean": float(col_tv.mean()) if col_tv.size else float("nan"),
        "regime": {c: r["regime"] for c, r in res.items()},
        "co_rotating_per_revolution": {c: r["co_rotating_per_revolution"]
                                       for c, r in res.items()},
    }


def _seed_summary(rows, speeds) -> list[dict]:
    """Per speed over the seeds: each code's mean CDI and its spread between seeds."""
    out = []
    for rpm in speeds:
        these = [r for r in rows if r["rpm"] == rpm]
        cdi = {c: np.array([r["cdi"][c] for r in these]) for c in ("liggghts", "drumctl")}
        out.append({"rpm": rpm, "seeds": len(these),
                    "cdi_mean": {c: float(v.mean()) for c, v in cdi.items()},
                    "cdi_sd": {c: float(v.std(ddof=1)) for c, v in cdi.items()},
                    "cdi_difference_of_means": float(abs(cdi["liggghts"].mean()
                                                         - cdi["drumctl"].mean())),
                    "occupancy_tv_mean": float(np.mean([r["occupancy_tv"] for r in these]))})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rpm-list", default="40,150,210,260", help="speeds, comma-separated")
    ap.add_argument("--revolutions", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--particles", type=int, default=2000)
    ap.add_argument("--min-counts", type=int, default=200,
                    help="columns of P compared: at least this many counted exits in both")
    ap.add_argument("--seeds", default="",
                    help="run seeds, comma-separated: each speed runs once per seed in both "
                         "codes (default: the scene's seed)")
    ap.add_argument("--segments", type=int, default=384,
                    help="facets of LIGGGHTS' cylinder mesh (drumctl's wall is an exact "
                         "cylinder; at 96 facets the few particles that still slip in a "
                         "centrifuging bed slip differently)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--time-step", type=float, default=None,
                    help="time step of both codes, s (default: the scene's, 0.4 of the "
                         "Rayleigh step; the paper's 2e-5 s is 0.154 of it)")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--keep", type=Path, help="keep the LIGGGHTS cases in this folder")
    args = ap.parse_args(argv)
    exe = shutil.which("liggghts")
    if exe is None:
        print("liggghts not found: apt-get install liggghts", file=sys.stderr)
        return 2
    speeds = [float(v) for v in args.rpm_list.split(",") if v.strip()]
    seeds = [int(v) for v in args.seeds.split(",") if v.strip()] or [_scene(1.0, args).run.seed]
    cases = [(r, seed) for r in speeds for seed in seeds]
    work = Path(tempfile.mkdtemp(prefix="drumctl-peer-"))
    # LIGGGHTS first and slowest speed first: the pool then ends evenly
    tasks = sorted([("liggghts",) + c for c in cases] + [("drumctl",) + c for c in cases],
                   key=lambda t: (t[0] != "liggghts", t[1]))
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    t0 = time.perf_counter()
    done = {}
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=ctx) as pool:
        futures = {t: pool.submit(_run_liggghts, (t[1], t[2], args, exe))
                   if t[0] == "liggghts" else pool.submit(_run_drumctl, (t[1], t[2], args, work))
                   for t in tasks}
        for t, f in futures.items():
            done[t] = f.result()
    rows = [_compare(r, done[("liggghts", r, seed)], done[("drumctl", r, seed)], args)
            for r, seed in cases]
    wall = time.perf_counter() - t0
    print(f"{'rpm':>5} {'seed':>6} {'regime L/D':>27} {'CDI L':>6} {'CDI D':>6} {'sig1 L':>6} "
          f"{'sig1 D':>6} {'angle L':>7} {'angle D':>7} {'occ TV':>6} {'P col TV':>8} "
          f"{'speed x':>7}")
    for r in rows:
        regimes = r['regime']['liggghts'] + '/' + r['regime']['drumctl']
        print(f"{r['rpm']:5g} {r['seed']:6d} {regimes:>27} "
              f"{r['cdi']['liggghts']:6.2f} {r['cdi']['drumctl']:6.2f} "
              f"{r['sigma1']['liggghts']:6.3f} {r['sigma1']['drumctl']:6.3f} "
              f"{r['angle_of_repose_deg']['liggghts']:7.1f} "
              f"{r['angle_of_repose_deg']['drumctl']:7.1f} {r['occupancy_tv']:6.3f} "
              f"{r['P_column_tv_mean']:8.3f} {r['speed_ratio_drumctl_over_liggghts']:7.2f}")
        for code in ("liggghts", "drumctl"):
            co = r["co_rotating_per_revolution"][code]
            print(f"      co-rotating share per revolution, {code:>8}: "
                  + " ".join(f"{c:.2f}" for c in co))
    summary = _seed_summary(rows, speeds) if len(seeds) > 1 else []
    for m in summary:
        print(f"{m['rpm']:5g} over {m['seeds']} seeds: CDI LIGGGHTS {m['cdi_mean']['liggghts']:.2f}"
              f" +- {m['cdi_sd']['liggghts']:.2f}, drumctl {m['cdi_mean']['drumctl']:.2f} +- "
              f"{m['cdi_sd']['drumctl']:.2f} (sd between seeds); mean occupancy TV "
              f"{m['occupancy_tv_mean']:.3f}")
    print(f"wall time: {wall:.0f} s on {args.workers} workers")
    if args.json:
        from drumctl.store import atomic_write_text

        payload = {"scene": _scene(speeds[0], args).to_dict(), "speeds": rows,
                   "seeds": seeds, "seed_summary": summary,
                   "revolutions": args.revolutions, "warmup": args.warmup, "wall_time": wall}
        atomic_write_text(args.json, json.dumps(payload, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
