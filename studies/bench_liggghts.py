"""drumctl's DEM against LIGGGHTS 3.8 on the same drum: speed, angle of repose, P and CDI.

    python studies/bench_liggghts.py --rpm 40 --revolutions 3 --json studies/out/liggghts.json

Both codes run the paper's drum with end walls turning with the drum (``axial = "walls"``: a
LIGGGHTS mesh cannot cross a periodic boundary), the same contact law, time step and sampling.
LIGGGHTS reads the deck and STL written by ``drumctl export liggghts``; its dump is read back
with drumctl's LIGGGHTS reader and identified with the same code as drumctl's own trajectory.
Speed is quoted as particle-steps per second of the rotating phase, measured in the same run
(LIGGGHTS' own "Loop time" line; drumctl timed after a compile warm-up), and as their ratio.
Needs the Debian package ``liggghts`` (``apt-get install liggghts``).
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
from pathlib import Path

import numpy as np

from drumctl import analysis, dem, markov
from drumctl.cells import CellGrid
from drumctl.export import export_liggghts
from drumctl.kinematics import surface_angle
from drumctl.scene import Scene
from drumctl.trajectory import read_liggghts_dump


def _angle(traj, scene) -> float:
    angles = [surface_angle(traj.positions[k], scene.particles.diameter, scene.drum.radius)[0]
              for k in range(traj.n_samples)]
    return float(np.nanmean(angles))


def _occupancy(grid, traj) -> np.ndarray:
    cells = grid.assign(traj.cross_section, drop_outside=True)
    counts = np.bincount(cells[cells >= 0], minlength=grid.n_cells).astype(float)
    return counts / counts.sum()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rpm", type=float, default=40.0)
    ap.add_argument("--revolutions", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--particles", type=int, default=2000)
    ap.add_argument("--min-counts", type=int, default=200,
                    help="columns of P compared: at least this many counted exits in both")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--keep", type=Path, help="keep the LIGGGHTS case in this folder")
    args = ap.parse_args(argv)
    exe = shutil.which("liggghts")
    if exe is None:
        print("liggghts not found: apt-get install liggghts", file=sys.stderr)
        return 2
    scene = Scene.paper().updated(
        drum={"axial": "walls"}, particles={"count": args.particles},
        run={"rpm": args.rpm, "revolutions": args.revolutions,
             "warmup_revolutions": args.warmup})
    spr = scene.run.samples_per_revolution
    grid = CellGrid.paper(scene.drum.diameter)

    # --- LIGGGHTS
    case = args.keep or Path(tempfile.mkdtemp(prefix="drumctl-liggghts-"))
    export_liggghts(scene, case)
    t = time.perf_counter()
    proc = subprocess.run([exe, "-in", "in.drum"], cwd=case, capture_output=True, text=True)
    lig_wall = time.perf_counter() - t
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-3000:], file=sys.stderr)
        return 1
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps with (\d+) atoms",
                       proc.stdout)
    lig_sec, lig_steps, lig_atoms = float(loops[-1][0]), int(loops[-1][1]), int(loops[-1][2])
    lig_rate = lig_steps * lig_atoms / lig_sec
    lig_traj = read_liggghts_dump(case / "dump.drum", spr, rpm=args.rpm,
                                  time_step=scene.time_step)
    lig_traj = lig_traj.select(slice(args.warmup * spr, None))
    lig_model = markov.estimate(grid.assign(lig_traj.cross_section, drop_outside=True), spr,
                                rpm=args.rpm, grid=grid, samples_per_revolution=spr)

    # --- drumctl (compile first, so the timing is the kernels)
    warm = scene.updated(particles={"count": 200})
    dem.run(warm, bed=dem.settle(warm, progress=False), revolutions=1, warmup_revolutions=0,
            progress=False)
    bed = dem.settle(scene, progress=False)
    t = time.perf_counter()
    traj = dem.run(scene, bed=bed, progress=False)
    dc_sec = time.perf_counter() - t
    n_steps = (args.warmup + args.revolutions) * scene.steps_per_revolution
    dc_rate = n_steps * scene.particles.count / dc_sec
    dc_model = markov.estimate_from_trajectory(traj, grid=grid)

    # Short runs leave rarely visited cells with no counted exit (absorbing self-loops), which
    # makes a stationary distribution meaningless: compare the observed bed (cell occupancy
    # averaged over samples) and the columns of P that both codes sampled well.
    occ_lig = _occupancy(grid, lig_traj)
    occ_dc = _occupancy(grid, traj)
    out_lig, out_dc = lig_model.counts.sum(axis=0), dc_model.counts.sum(axis=0)
    well = (out_lig >= args.min_counts) & (out_dc >= args.min_counts)
    col_tv = 0.5 * np.abs(lig_model.P[:, well] - dc_model.P[:, well]).sum(axis=0)
    result = {
        "scene": {"rpm": args.rpm, "particles": scene.particles.count, "axial": "walls",
                  "time_step": scene.time_step, "revolutions": args.revolutions,
                  "warmup": args.warmup},
        "liggghts_particle_steps_per_second": lig_rate,
        "drumctl_particle_steps_per_second": dc_rate,
        "speed_ratio_drumctl_over_liggghts": dc_rate / lig_rate,
        "liggghts_atoms": lig_atoms,
        "liggghts_wall_seconds": lig_wall,
        "drumctl_wall_seconds": dc_sec,
        "angle_of_repose_deg": {"liggghts": _angle(lig_traj, scene),
                                "drumctl": _angle(traj, scene)},
        "cdi": {"liggghts": analysis.cdi(lig_model.P), "drumctl": analysis.cdi(dc_model.P)},
        "cdi_bias_corrected": {"liggghts": lig_model.cdi_summary(n=200, rng=0).corrected,
                               "drumctl": dc_model.cdi_summary(n=200, rng=0).corrected},
        "sigma1": {"liggghts": float(analysis.singular_values(lig_model.P)[0]),
                   "drumctl": float(analysis.singular_values(dc_model.P)[0])},
        "occupancy_tv": float(0.5 * np.abs(occ_lig - occ_dc).sum()),
        "well_sampled_columns": int(well.sum()),
        "P_column_tv_mean": float(col_tv.mean()) if col_tv.size else float("nan"),
        "P_column_tv_max": float(col_tv.max()) if col_tv.size else float("nan"),
        "visited_cells": {"liggghts": int(lig_model.visited.sum()),
                          "drumctl": int(dc_model.visited.sum()),
                          "both": int((lig_model.visited & dc_model.visited).sum())},
    }
    width = max(len(k) for k in result)
    for key, value in result.items():
        print(f"{key:<{width}}  {value}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
