"""Identification: error of P and CDI against learning revolutions and samples per revolution.

Usage::

    python -m studies.bench_identification [--rpm 60] [--revolutions 5,10,20,50,100]
        [--spr 2,5,10,20] [--ref-revolutions 150] [--json OUT.json] [--plot OUT.png]

One DEM run (seed ``--seed``) of the small study scene (the paper's drum, 35 % fill, 250
particles of 6 mm; see ``drumctl.testing.small_scene``) is sampled ``max(--spr)`` times per
revolution and sliced: its first ``R`` learning revolutions, subsampled to ``s`` samples per
revolution, give the estimate for ``(R, s)``. P is always the one-revolution operator (lag ``s``
samples, sliding windows, drumctl's default effective counts).

The reference is **itself an estimate**: P from an independent run (another seed, so another
settled bed) of ``--ref-revolutions`` revolutions at the finest sampling. Its own noise is
measured by splitting it into two halves: for estimates whose error falls like
``1/sqrt(revolutions)``, the error of the full reference is about half the distance between
its halves (``ref_noise`` below). Errors of the slices near that level mean "as good as the
reference can tell".

Errors against the reference: ``col_tv`` (mean total-variation distance over the reference's
columns with exits), ``unseen`` (share of those columns the slice never left),
``|dCDI|`` raw (CDI against CDI) and bias-corrected (``cdi_summary().corrected`` against the
reference's), ``stat_tv`` (stationary distributions).

Are the posterior error bars honest? Two checks per slice, both with 95 % intervals:

* ``cov_P``: share of P entries (on the union of both supports, in columns both runs left)
  whose reference value lies inside the slice's equal-tailed posterior interval. The reference
  is noisy too, so this is expected below 0.95 even for honest bars once the slice is about as
  long as the reference; ``cov_Pz`` therefore also counts entries with
  ``|P - P_ref| < 1.96 sqrt(var + var_ref)`` (analytic Dirichlet variances of both), which
  should be near 0.95 if both posteriors are honest.
* ``z_corr``: (corrected CDI - reference corrected CDI) / sqrt(sd^2 + sd_ref^2) with the
  posterior sds (interval width / 3.92), and ``z_raw`` the same for the raw CDI; ``|z| < 2``
  in about 95 % of cases if honest. The slices are nested parts of one run, so they are not
  independent trials.

Both checks are repeated with ``count_correction="none"`` (every sliding window counted as an
independent transition: narrower posteriors, smaller bias estimates), the other bracket of
drumctl's default ``"lag"`` correction.

Cost: DEM CPU seconds (this process, one thread) per simulated revolution, measured on the run
itself (the settle before it compiles or loads the numba kernels; wall seconds are in the JSON,
but on a shared machine they measure the other jobs too), times ``R`` learning revolutions;
the warm-up revolutions are a fixed extra cost, reported separately. A short run at the
coarsest sampling checks that the sampling rate does not change the cost. Absolute seconds are
this machine's; compare them within one run only.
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

LEVEL = 0.95
Z95 = 1.959964


def int_list(text: str) -> list[int]:
    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a comma-separated list of integers is "
                                         "required") from None
    if not vals or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: positive integers are required")
    return sorted(set(vals))


def dirichlet_var(model) -> np.ndarray:
    """Posterior variance of each entry of P (zero off the observed support)."""
    C = np.asarray(model.counts)
    a = np.where(C > 0, np.asarray(model.effective_counts) + model.prior, 0.0)
    a0 = a.sum(axis=0, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        v = a * (a0 - a) / (a0**2 * (a0 + 1.0))
    return np.nan_to_num(v)


def p_coverage(model, ref, n_post: int, rng) -> tuple[float, float]:
    """(interval coverage of P_ref, noise-aware z coverage); see the module docstring."""
    both = model.exits & ref.exits
    C, Cr = np.asarray(model.counts), np.asarray(ref.counts)
    sel = ((C > 0) | (Cr > 0)) & both[None, :]
    if not sel.any():
        return math.nan, math.nan
    S = model.sample_P(n_post, rng)
    lo, hi = np.quantile(S, [(1 - LEVEL) / 2, (1 + LEVEL) / 2], axis=0)
    Pr = np.asarray(ref.P)
    inside = (Pr >= lo) & (Pr <= hi)
    sd = np.sqrt(dirichlet_var(model) + dirichlet_var(ref))
    with np.errstate(invalid="ignore", divide="ignore"):
        z_ok = np.abs(np.asarray(model.P) - Pr) <= Z95 * sd
    return float(inside[sel].mean()), float(z_ok[sel].mean())


def describe(model, cells, n_post: int, rng):
    """CDI summary, posterior sd of the CDI and stationary distribution of one estimate."""
    s = model.cdi_summary(LEVEL, n_post, rng)
    sd = (s.high - s.low) / (2 * Z95)
    pi = connected_stationary(model.P, model.counts, mk.occupancy(cells, model.n_cells))
    return s, sd, pi


def estimate(cells, spr, grid, rpm, count_correction="lag"):
    return mk.estimate(cells, spr, rpm=rpm, grid=grid, samples_per_revolution=spr,
                       n_cells=grid.n_cells, count_correction=count_correction)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rpm", type=float, default=60.0)
    ap.add_argument("--revolutions", type=int_list, default=[5, 10, 20, 50, 100],
                    help="learning revolutions of the slices")
    ap.add_argument("--spr", type=int_list, default=[2, 5, 10, 20],
                    help="samples per revolution; each must divide the largest")
    ap.add_argument("--ref-revolutions", type=int, default=150)
    ap.add_argument("--warmup", type=int, default=3, help="revolutions before learning")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--ref-seed", type=int, default=8)
    ap.add_argument("--posterior", type=int, default=400, help="posterior samples per estimate")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--plot", type=Path, default=None)
    args = ap.parse_args(argv)
    spr_max = max(args.spr)
    if any(spr_max % s for s in args.spr):
        ap.error(f"--spr {args.spr}: every value must divide the largest, {spr_max}")
    if args.ref_revolutions < 2:
        ap.error("--ref-revolutions must be at least 2 (it is split into halves)")

    t_start = time.perf_counter()
    rng = np.random.default_rng(0)
    scene = small_scene(args.rpm, args.seed, spr_max)
    ref_scene = small_scene(args.rpm, args.ref_seed, spr_max)
    grid = CellGrid.paper(scene.drum.diameter)
    R_max = max(args.revolutions)

    bed, t_settle = timed_settle(scene)
    tr, cost = timed_run(scene, bed, warmup_revolutions=args.warmup, revolutions=R_max)
    s_per_rev = cost.cpu_per_rev
    print(f"run seed {args.seed}: {args.warmup}+{R_max} revolutions at {args.rpm:g} rpm, "
          f"{spr_max} samples/rev, {s_per_rev:.3f} CPU s per revolution "
          f"({cost.wall_per_rev:.3f} wall; settle {t_settle:.1f} CPU s); "
          f"{scene.particles.count} particles, "
          f"dt = {scene.time_step:.3g} s ({scene.time_step_fraction:.2f} Rayleigh)")
    # Does the sampling rate cost anything? A few revolutions at the coarsest rate, same bed.
    check_revs = 5
    _, c_min = timed_run(scene, bed, warmup_revolutions=0, revolutions=check_revs,
                         samples_per_revolution=min(args.spr))
    _, c_max = timed_run(scene, bed, warmup_revolutions=0, revolutions=check_revs)
    s_per_rev_min, s_per_rev_max = c_min.cpu_per_rev, c_max.cpu_per_rev
    print(f"sampling cost check ({check_revs} rev each): {min(args.spr)}/rev "
          f"{s_per_rev_min:.3f} CPU s/rev, {spr_max}/rev {s_per_rev_max:.3f} CPU s/rev "
          f"(ratio {s_per_rev_min / s_per_rev_max:.2f})")

    ref_bed, _ = timed_settle(ref_scene)
    ref_tr, ref_cost = timed_run(ref_scene, ref_bed, warmup_revolutions=args.warmup,
                                 revolutions=args.ref_revolutions)
    ref_s_per_rev = ref_cost.cpu_per_rev
    print(f"reference seed {args.ref_seed}: {args.ref_revolutions} revolutions, "
          f"{ref_s_per_rev:.3f} CPU s per revolution")

    cells = grid.assign(tr.cross_section, drop_outside=True)
    ref_cells = grid.assign(ref_tr.cross_section, drop_outside=True)
    ref = estimate(ref_cells, spr_max, grid, args.rpm)
    ref_s, ref_sd, ref_pi = describe(ref, ref_cells, args.posterior, rng)
    # The same counts with the posterior of uncorrected sliding counts (every window counted
    # as independent): the other bracket of the honesty question.
    ref_n = estimate(ref_cells, spr_max, grid, args.rpm, "none")
    ref_sn, ref_sdn, _ = describe(ref_n, ref_cells, args.posterior, rng)
    ref_cols = ref.exits

    # The reference's own noise: its two halves against each other.
    half = args.ref_revolutions // 2
    h1c = ref_cells[: half * spr_max + 1]
    h2c = ref_cells[half * spr_max: 2 * half * spr_max + 1]
    h1, h2 = estimate(h1c, spr_max, grid, args.rpm), estimate(h2c, spr_max, grid, args.rpm)
    s1, _, pi1 = describe(h1, h1c, args.posterior, rng)
    s2, _, pi2 = describe(h2, h2c, args.posterior, rng)
    halves = {
        "revolutions_each": half,
        "col_tv": cm.column_tv(h1.P, h2.P, h1.exits & h2.exits),
        "cdi_raw_diff": abs(s1.value - s2.value),
        "cdi_corrected_diff": abs(s1.corrected - s2.corrected),
        "stat_tv": float(tv_distance(pi1, pi2)),
    }
    ref_noise = {k: v / 2.0 for k, v in halves.items() if k != "revolutions_each"}
    print(f"reference: CDI {ref_s.value:.4f} (95 % {ref_s.low:.4f}..{ref_s.high:.4f}), "
          f"bias {ref_s.bias:+.4f}, corrected {ref_s.corrected:.4f}; "
          f"{int(ref_cols.sum())} cells with exits, {ref.n_transitions} transitions")
    print(f"reference halves ({half} rev each) against each other: col_tv "
          f"{halves['col_tv']:.4f}, |dCDI| raw {halves['cdi_raw_diff']:.4f} corrected "
          f"{halves['cdi_corrected_diff']:.4f}, stat_tv {halves['stat_tv']:.4f}  "
          f"-> reference noise ~ half of that")

    rows = []
    for s in args.spr:
        step = spr_max // s
        for R in args.revolutions:
            c = cells[: R * spr_max + 1: step]
            m = estimate(c, s, grid, args.rpm)
            summ, sd, pi = describe(m, c, args.posterior, rng)
            cols = m.exits
            cov_p, cov_pz = p_coverage(m, ref, args.posterior, rng)
            z = (summ.corrected - ref_s.corrected) / math.hypot(sd, ref_sd)
            z_raw = (summ.value - ref_s.value) / math.hypot(sd, ref_sd)
            mn = estimate(c, s, grid, args.rpm, "none")
            summ_n, sd_n, _ = describe(mn, c, args.posterior, rng)
            _, cov_pz_n = p_coverage(mn, ref_n, args.posterior, rng)
            rows.append({
                "spr": s, "revolutions": R, "transitions": m.n_transitions,
                "dem_seconds": R * s_per_rev,
                "col_tv": cm.column_tv(m.P, ref.P, ref_cols),
                "unseen": float((ref_cols & ~cols).sum() / max(ref_cols.sum(), 1)),
                "cdi": summ.value, "cdi_low": summ.low, "cdi_high": summ.high,
                "cdi_bias": summ.bias, "cdi_corrected": summ.corrected,
                "cdi_corrected_low": summ.corrected_low,
                "cdi_corrected_high": summ.corrected_high, "cdi_sd": sd,
                "cdi_err_raw": abs(summ.value - ref_s.value),
                "cdi_err_corrected": abs(summ.corrected - ref_s.corrected),
                "cdi_raw_covers_ref": bool(summ.low <= ref_s.value <= summ.high),
                "cdi_corrected_covers_ref": bool(summ.corrected_low <= ref_s.corrected
                                                 <= summ.corrected_high),
                "z_cdi": z, "z_cdi_raw": z_raw,
                "none_cdi_corrected": summ_n.corrected, "none_cdi_sd": sd_n,
                "none_cdi_err_corrected": abs(summ_n.corrected - ref_sn.corrected),
                "none_z_cdi": (summ_n.corrected - ref_sn.corrected) / math.hypot(sd_n,
                                                                                 ref_sdn),
                "none_z_cdi_raw": (summ_n.value - ref_sn.value) / math.hypot(sd_n, ref_sdn),
                "none_cov_Pz": cov_pz_n,
                "stat_tv": float(tv_distance(pi, ref_pi)),
                "cov_P": cov_p, "cov_Pz": cov_pz,
            })

    cols = [("spr", "spr", "d"), ("revolutions", "rev", "d"),
            ("transitions", "trans", "d"), ("dem_seconds", "DEM cpu s", ".1f"),
            ("col_tv", "col_tv", ".3f"), ("unseen", "unseen", ".2f"),
            ("cdi", "CDI", ".3f"), ("cdi_corrected", "CDIcorr", ".3f"),
            ("cdi_err_raw", "|dCDI|", ".3f"), ("cdi_err_corrected", "|dCDIc|", ".3f"),
            ("stat_tv", "stat_tv", ".3f")]
    print()
    print(cm.fmt_table(rows, cols))
    honesty = [("spr", "spr", "d"), ("revolutions", "rev", "d"),
               ("cdi_sd", "sd(CDI)", ".3f"), ("cov_P", "cov_P", ".2f"),
               ("cov_Pz", "cov_Pz", ".2f"), ("z_cdi_raw", "z_raw", "+.2f"),
               ("z_cdi", "z_corr", "+.2f"), ("none_cdi_sd", "sd none", ".3f"),
               ("none_cov_Pz", "cov_Pz none", ".2f"), ("none_z_cdi_raw", "z_raw none", "+.2f"),
               ("none_z_cdi", "z_corr none", "+.2f"),
               ("none_cdi_err_corrected", "|dCDIc| none", ".3f")]
    print("\nposterior honesty (95 %; 'none': count_correction='none', every sliding window "
          "counted):")
    print(cm.fmt_table(rows, honesty))
    print(f"\nreference ({args.ref_revolutions} rev, {spr_max}/rev, seed {args.ref_seed}): "
          f"CDI {ref_s.value:.3f}, corrected {ref_s.corrected:.3f}; noise estimate: col_tv "
          f"{ref_noise['col_tv']:.3f}, |dCDI| {ref_noise['cdi_raw_diff']:.3f} raw / "
          f"{ref_noise['cdi_corrected_diff']:.3f} corrected, stat_tv "
          f"{ref_noise['stat_tv']:.3f}")
    ok_z = np.mean([abs(r["z_cdi"]) < 2 for r in rows])
    ok = {k: np.mean([abs(r[k]) < 2 for r in rows])
          for k in ("z_cdi_raw", "none_z_cdi_raw", "none_z_cdi")}
    print(f"corrected-CDI intervals cover the reference's corrected CDI in "
          f"{np.mean([r['cdi_corrected_covers_ref'] for r in rows]):.2f} of the slices, raw "
          f"intervals the raw reference CDI in "
          f"{np.mean([r['cdi_raw_covers_ref'] for r in rows]):.2f}; |z| < 2 in {ok_z:.2f} "
          f"(corrected), {ok['z_cdi_raw']:.2f} (raw); with count_correction='none' "
          f"{ok['none_z_cdi']:.2f} (corrected), {ok['none_z_cdi_raw']:.2f} (raw)")
    total = time.perf_counter() - t_start
    print(f"cost: {s_per_rev:.3f} CPU s per learning revolution + {args.warmup} warm-up "
          f"revolutions; whole study {total:.0f} s")

    payload = {
        "study": "bench_identification", "scene": scene.to_toml(),
        "rpm": args.rpm, "seed": args.seed, "ref_seed": args.ref_seed,
        "warmup_revolutions": args.warmup, "cpu_seconds_per_revolution": s_per_rev,
        "wall_seconds_per_revolution": cost.wall_per_rev,
        "sampling_cost_check": {"revolutions": check_revs, "spr_min": min(args.spr),
                                "s_per_rev_min": s_per_rev_min, "spr_max": spr_max,
                                "s_per_rev_max": s_per_rev_max},
        "reference": {"revolutions": args.ref_revolutions, "spr": spr_max,
                      "cpu_seconds_per_revolution": ref_s_per_rev, "cdi": ref_s.value,
                      "cdi_low": ref_s.low, "cdi_high": ref_s.high, "cdi_bias": ref_s.bias,
                      "cdi_corrected": ref_s.corrected, "cdi_sd": ref_sd,
                      "none_cdi_corrected": ref_sn.corrected, "none_cdi_sd": ref_sdn,
                      "cells_with_exits": int(ref_cols.sum()),
                      "transitions": ref.n_transitions, "halves": halves,
                      "noise_estimate": ref_noise},
        "rows": rows, "level": LEVEL, "wall_seconds": total,
    }
    if args.json:
        print(f"wrote {cm.write_json(args.json, payload)}")
    if args.plot:
        by = {s: [r for r in rows if r["spr"] == s] for s in args.spr}
        panels = [
            ("mean column TV of P vs reference",
             [(f"{s}/rev", [r["dem_seconds"] for r in rr], [r["col_tv"] for r in rr])
              for s, rr in by.items()]),
            ("|CDI - CDI_ref| (raw)",
             [(f"{s}/rev", [r["dem_seconds"] for r in rr],
               [max(r["cdi_err_raw"], 1e-4) for r in rr]) for s, rr in by.items()]),
            ("|CDI - CDI_ref| (bias-corrected)",
             [(f"{s}/rev", [r["dem_seconds"] for r in rr],
               [max(r["cdi_err_corrected"], 1e-4) for r in rr]) for s, rr in by.items()]),
        ]
        print("wrote", cm.pareto_plot(
            args.plot, panels, f"Identification at {args.rpm:g} rpm, 250 particles: DEM "
            f"cost vs error (reference {args.ref_revolutions} rev, other seed)",
            floor=[ref_noise["col_tv"], ref_noise["cdi_raw_diff"],
                   ref_noise["cdi_corrected_diff"]], floor_label="reference noise (est.)"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
