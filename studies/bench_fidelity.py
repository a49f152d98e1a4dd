"""DEM fidelity: time step, Young's modulus and size ratio against the error of P and CDI.

Usage::

    python -m studies.bench_fidelity [--rpm 60] [--revolutions 16]
        [--fractions 0.05,0.1,0.2,0.3,0.4] [--moduli 1e6,1e7,1e8] [--size-ratio]
        [--json OUT.json] [--plot OUT.png]

All runs use the small study scene (the paper's drum, 35 % fill, 250 particles of 6 mm; see
``drumctl.testing.small_scene``) at ``--rpm``, ``--warmup`` revolutions then ``--revolutions``
learning revolutions sampled ``--spr`` times per revolution. Three axes, each against its own
high-fidelity reference:

* **time step** as a fraction of the Rayleigh step (E = 1e7 Pa); reference: the smallest
  fraction. All runs start from one bed settled at the reference's time step.
* **Young's modulus** (the time step stays a fixed fraction, ``--modulus-fraction``, of the
  Rayleigh step, which shrinks like ``E^-1/2``); reference: the stiffest modulus. Each modulus
  settles its own bed (same seed, so the same filling) because overlaps depend on E.
* **size ratio** (with ``--size-ratio``): the drum against its particle diameter, D/d = 16.7
  (250 particles) against the paper's 33 (3 mm particles, 1000 of them in a periodic slice of
  the same length in diameters, so four times the particles), same drum, rpm and cell grid;
  reference: the paper's ratio.

Different time steps or moduli give different chaotic trajectories, so the comparison is of
statistics: P (mean total-variation distance over the reference's columns with exits),
the CDI (raw and bias-corrected), the stationary distribution (TV) and the dynamic angle of
repose (``drumctl.kinematics.surface_angle``, mean over samples; its +- is the standard error
of that mean over revolutions, which ignores correlation within a revolution).

The noise floor is the same comparison between two seeds (two settled beds) at the time-step
reference's settings: any error at or below it is "no detectable difference" with this much
data. The floor is itself one draw of a noisy quantity, so the table gives each row's largest P
or CDI error in units of the floor (``max err/floor``); up to about 2 reads as no detectable
difference. The angle of repose is judged by ``z_angle``, its difference over the combined
standard error, instead. Runs on the time-step axis share one bed, the floor's two runs do not,
so the floor also holds the bed-to-bed difference. It is measured at one setting only; it is the
sampling noise of ``--revolutions`` revolutions of this bed, which the other settings share up
to their own dynamics (on the size-ratio axis the reference has four times the particles, so
less noise, and the floor is generous there).

Cost: CPU seconds (this process, one thread; wall seconds are in the JSON but on a shared
machine they measure the other jobs too) per simulated revolution of each run (warm-up and
learning), as a ratio against its axis's reference measured in the same invocation. Runs are
serial on one core; the settle of each bed (not counted) loads the numba kernels first.
"""

from __future__ import annotations

import os

# One core: BLAS threads must be fixed before numpy loads its BLAS.
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from drumctl import markov as mk  # noqa: E402
from drumctl.analysis import connected_stationary  # noqa: E402
from drumctl.cells import CellGrid  # noqa: E402
from drumctl.runcache import timed_run, timed_settle  # noqa: E402
from drumctl.stochastic import tv_distance  # noqa: E402
from drumctl.testing import small_scene  # noqa: E402
from studies import _common as cm  # noqa: E402

BASE_E = 1e7  # Pa, the paper's modulus (the time-step axis runs at it)
# errors measured against the two-seed floor (the angle is judged by its z instead)
FLOOR_KEYS = ("col_tv", "cdi_err_raw", "cdi_err_corrected", "stat_tv")


def float_list(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a comma-separated list of numbers is "
                                         "required") from None
    if not vals or min(vals) <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: positive numbers are required")
    return sorted(set(vals))


def statistics_of(tr, grid, spr, posterior, rng):
    """P, CDI summary, stationary distribution and angle of repose of one run."""
    from drumctl.kinematics import surface_angle

    cells = grid.assign(tr.cross_section, drop_outside=True)
    model = mk.estimate(cells, spr, rpm=float(tr.rpm[0]), grid=grid,
                        samples_per_revolution=spr, n_cells=grid.n_cells)
    summ = model.cdi_summary(0.95, posterior, rng)
    pi = connected_stationary(model.P, model.counts, mk.occupancy(cells, grid.n_cells))
    d = 2.0 * float(np.mean(tr.radii))
    R = grid.radius
    ang = np.array([surface_angle(p, d, R)[0] for p in tr.positions[1:]])
    # standard error over revolutions: samples within one revolution are strongly correlated
    per_rev = np.array([np.nanmean(a) for a in ang.reshape(-1, spr)])
    per_rev = per_rev[np.isfinite(per_rev)]
    se = float(np.std(per_rev, ddof=1) / math.sqrt(per_rev.size)) if per_rev.size > 1 \
        else math.nan
    return {"model": model, "summary": summ, "pi": pi, "angle": float(np.nanmean(ang)),
            "angle_se": se, "angle_nan": float(np.mean(~np.isfinite(ang)))}


def compare(st, ref) -> dict:
    """Errors of one run's statistics against a reference run's."""
    return {
        "col_tv": cm.column_tv(st["model"].P, ref["model"].P, ref["model"].exits),
        "cdi_err_raw": abs(st["summary"].value - ref["summary"].value),
        "cdi_err_corrected": abs(st["summary"].corrected - ref["summary"].corrected),
        "stat_tv": float(tv_distance(st["pi"], ref["pi"])),
        "angle_err": abs(st["angle"] - ref["angle"]),
        # the angle has its own error bar (standard errors over revolutions), steadier than
        # one two-seed draw
        "angle_z": (st["angle"] - ref["angle"]) / math.hypot(st["angle_se"], ref["angle_se"]),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rpm", type=float, default=60.0)
    ap.add_argument("--revolutions", type=int, default=16, help="learning revolutions per run")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--spr", type=int, default=10, help="samples per revolution")
    ap.add_argument("--fractions", type=float_list, default=[0.05, 0.1, 0.2, 0.3, 0.4],
                    help="time step / Rayleigh step")
    ap.add_argument("--moduli", type=float_list, default=[1e6, 1e7, 1e8],
                    help="Young's modulus, Pa")
    ap.add_argument("--modulus-fraction", type=float, default=0.2,
                    help="time step / Rayleigh step on the modulus axis")
    ap.add_argument("--size-ratio", action="store_true",
                    help="also the paper's D/d = 33 (1000 particles; about 8x the cost)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--floor-seed", type=int, default=8)
    ap.add_argument("--posterior", type=int, default=300, help="posterior samples per CDI")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--plot", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.revolutions < 2:
        ap.error("--revolutions must be at least 2")

    t_start = time.perf_counter()
    rng = np.random.default_rng(0)
    spr = args.spr
    runs = {}  # (axis, value) -> dict(stats, s_per_rev, dt)

    def run(key, scene, bed):
        tr, cost = timed_run(scene, bed, warmup_revolutions=args.warmup,
                             revolutions=args.revolutions)
        st = statistics_of(tr, grid, spr, args.posterior, rng)
        runs[key] = {"stats": st, "s_per_rev": cost.cpu_per_rev,
                     "wall_per_rev": cost.wall_per_rev, "dt": scene.time_step,
                     "fraction": scene.time_step_fraction,
                     "E": scene.material.youngs_modulus,
                     "particles": scene.particles.count,
                     "D_over_d": scene.drum.diameter / scene.particles.diameter}
        print(f"  {key[0]:>9} {key[1]:<8g} dt {scene.time_step:.3g} s, "
              f"{cost.cpu_per_rev:.3f} CPU s/rev, "
              f"CDI {st['summary'].value:.3f}, angle {st['angle']:.1f} deg", flush=True)
        return runs[key]

    def scene_for(fraction, E, seed=args.seed, **extra):
        return small_scene(args.rpm, seed, spr, run={"time_step_fraction": fraction},
                              material={"youngs_modulus": E}, **extra)

    # time step axis (and the noise floor at its reference) --------------------------------
    f_ref = min(args.fractions)
    ref_scene = scene_for(f_ref, BASE_E)
    grid = CellGrid.paper(ref_scene.drum.diameter)
    bed, _ = timed_settle(ref_scene)
    print(f"time step axis (E = {BASE_E:g} Pa, one bed settled at {f_ref:g} Rayleigh):")
    for f in sorted(args.fractions):
        run(("fraction", f), scene_for(f, BASE_E), bed)
    floor_scene = scene_for(f_ref, BASE_E, seed=args.floor_seed)
    floor_bed, _ = timed_settle(floor_scene)
    print(f"noise floor: seed {args.floor_seed} at the reference settings:")
    run(("floor", f_ref), floor_scene, floor_bed)

    # modulus axis -------------------------------------------------------------------------
    print(f"modulus axis (time step {args.modulus_fraction:g} of each modulus' Rayleigh step):")
    for E in sorted(args.moduli):
        if E == BASE_E and ("fraction", args.modulus_fraction) in runs:
            runs[("E", E)] = runs[("fraction", args.modulus_fraction)]  # the same run
            print(f"  {'E':>9} {E:<8g} (same run as fraction {args.modulus_fraction:g})")
            continue
        sc = scene_for(args.modulus_fraction, E)
        b, _ = timed_settle(sc)
        run(("E", E), sc, b)

    # size ratio ---------------------------------------------------------------------------
    if args.size_ratio:
        base = ref_scene.particles.diameter
        d = 0.003
        k = base / d
        n = int(round(ref_scene.particles.count * k * k))
        print(f"size ratio axis (time step {args.modulus_fraction:g} Rayleigh, E = {BASE_E:g}):")
        sc = scene_for(args.modulus_fraction, BASE_E, particles={"count": n, "diameter": d},
                       drum={"length": ref_scene.drum.length / k})
        b, _ = timed_settle(sc)
        run(("D/d", sc.drum.diameter / d), sc, b)
        key_small = ("fraction", args.modulus_fraction)
        if key_small in runs:
            runs[("D/d", ref_scene.drum.diameter / base)] = runs[key_small]

    # errors against each axis's reference -------------------------------------------------
    floor = compare(runs[("floor", f_ref)]["stats"], runs[("fraction", f_ref)]["stats"])
    axes = {"fraction": ("fraction", f_ref), "E": ("E", max(args.moduli))}
    if args.size_ratio:
        axes["D/d"] = ("D/d", max(k for a, k in runs if a == "D/d"))
    rows = []
    for (axis, value), r in runs.items():
        if axis == "floor":
            continue
        ref = runs[axes[axis]]
        st = r["stats"]
        rows.append({"axis": axis, "value": value, "reference": axis_ref_label(axes[axis]),
                     "dt": r["dt"], "fraction": r["fraction"], "E": r["E"],
                     "particles": r["particles"], "s_per_rev": r["s_per_rev"],
                     "wall_per_rev": r["wall_per_rev"],
                     "cost_ratio": r["s_per_rev"] / ref["s_per_rev"],
                     "cdi": st["summary"].value, "cdi_corrected": st["summary"].corrected,
                     "angle": st["angle"], "angle_se": st["angle_se"],
                     **compare(st, ref["stats"])})
    rows.sort(key=lambda r: (r["axis"], r["value"]))
    fr = runs[("floor", f_ref)]
    rows.append({"axis": "floor", "value": f_ref, "reference": axis_ref_label(axes["fraction"]),
                 "dt": fr["dt"], "fraction": fr["fraction"], "E": fr["E"],
                 "particles": fr["particles"], "s_per_rev": fr["s_per_rev"],
                 "wall_per_rev": fr["wall_per_rev"],
                 "cost_ratio": fr["s_per_rev"] / runs[axes["fraction"]]["s_per_rev"],
                 "cdi": fr["stats"]["summary"].value,
                 "cdi_corrected": fr["stats"]["summary"].corrected,
                 "angle": fr["stats"]["angle"], "angle_se": fr["stats"]["angle_se"], **floor})
    for r in rows:
        # the largest error in units of the two-seed floor (one draw of a noisy quantity, so
        # ratios up to about 2 read as "no detectable difference")
        r["err_over_floor"] = (None if r["axis"] == "floor" or (r["axis"], r["value"]) ==
                               axes[r["axis"]] else
                               max(r[k] / floor[k] if floor[k] > 0 else math.inf
                                   for k in FLOOR_KEYS))

    cols = [("axis", "axis", "s"), ("value", "value", "g"), ("dt", "dt s", ".2e"),
            ("s_per_rev", "cpu s/rev", ".2f"), ("cost_ratio", "cost/ref", ".2f"),
            ("col_tv", "col_tv", ".3f"), ("cdi", "CDI", ".3f"),
            ("cdi_err_raw", "|dCDI|", ".3f"), ("cdi_err_corrected", "|dCDIc|", ".3f"),
            ("stat_tv", "stat_tv", ".3f"), ("angle", "angle", ".1f"),
            ("angle_se", "+-", ".1f"), ("angle_err", "|dangle|", ".1f"),
            ("angle_z", "z_angle", "+.1f"),
            ("err_over_floor", "max err/floor", ".2f")]
    print()
    print(cm.fmt_table(rows, cols))
    print(f"\nreferences: time step {f_ref:g} Rayleigh (E {BASE_E:g} Pa); modulus "
          f"{max(args.moduli):g} Pa at {args.modulus_fraction:g} Rayleigh"
          + ("; size ratio D/d 33" if args.size_ratio else "")
          + f". floor = seed {args.floor_seed} vs seed {args.seed} at the time-step reference: "
          + ", ".join(f"{k} {v:.3f}" for k, v in floor.items())
          + "; 'max err/floor' is the largest of a row's P and CDI errors in units of the "
          "floor; z_angle = angle difference / combined standard error")
    total = time.perf_counter() - t_start
    print(f"{args.warmup}+{args.revolutions} revolutions per run at {args.rpm:g} rpm, "
          f"{spr} samples/rev; whole study {total:.0f} s")

    payload = {"study": "bench_fidelity", "rpm": args.rpm, "revolutions": args.revolutions,
               "warmup_revolutions": args.warmup, "samples_per_revolution": spr,
               "seed": args.seed, "floor_seed": args.floor_seed,
               "reference_scene": ref_scene.to_toml(), "floor": floor, "rows": rows,
               "wall_seconds": total}
    if args.json:
        print(f"wrote {cm.write_json(args.json, payload)}")
    if args.plot:
        series = {}
        for r in rows:
            if r["axis"] != "floor" and (r["axis"], r["value"]) != axes[r["axis"]]:
                series.setdefault(r["axis"], []).append(r)
        cost = lambda rr: [x["s_per_rev"] * (args.warmup + args.revolutions) for x in rr]  # noqa: E731
        panels = [(ylabel, [(name, cost(rr), [x[key] for x in rr], [f"{x['value']:g}" for x in rr])
                            for name, rr in series.items()])
                  for ylabel, key in (("mean column TV of P vs reference", "col_tv"),
                                      ("|CDI - CDI_ref| (bias-corrected)",
                                       "cdi_err_corrected"),
                                      ("|angle - angle_ref| (deg)", "angle_err"))]
        print("wrote", cm.pareto_plot(
            args.plot, panels, f"DEM fidelity at {args.rpm:g} rpm: cost of a "
            f"{args.warmup + args.revolutions}-revolution run vs error (dotted: two-seed floor)",
            floor=[floor["col_tv"], floor["cdi_err_corrected"], floor["angle_err"]],
            front=False, ylog=False))
    return 0


def axis_ref_label(key) -> str:
    return f"{key[0]}={key[1]:g}"


if __name__ == "__main__":
    raise SystemExit(main())
