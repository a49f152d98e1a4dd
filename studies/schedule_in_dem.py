"""Study: a speed schedule designed on the DEM-identified surrogate, run in the DEM.

What it does (the small study scene, ``drumctl.testing.small_scene``: the paper's drum at 35 %
fill with 250 particles of 6 mm; one core):

1. Identification: steady DEM runs at 30, 60, ..., 180 rpm from the settled bed (the runs of
   ``studies.surrogate_vs_dem`` are the same runs and are reused from the shared ``--cache``);
   transitions after the first ``--transient-revs``
   revolutions give P per speed, the surrogate interpolates linearly in between.
2. Design: from the steady bed at ``--from-rpm`` to ``--to-regime`` (its stationary bed at the
   representative identified speed) within ``--horizon`` revolutions and ``--max-ramp`` rpm per
   revolution, by SCP (continuous speeds) on the surrogate; the exact level search over the
   identified speeds is reported beside it.
3. Proof: the DEM runs ``--lead`` revolutions at the start speed from the same settled bed (the
   transient out of the settled bed), then the designed schedule, with velocities. The
   surrogate's prediction starts from the DEM's cell distribution at the start of the schedule.
   Revolution by revolution: TV(DEM, prediction), TV(DEM, target), TV(prediction, target); the
   DEM's own scale is the TV between its steady revolutions at the target speed and the
   target (mean and 95th percentile) - a DEM bed of 250 particles never comes closer than
   that. The DEM has reached the target when its TV to the target is within that 95th
   percentile. ``--replicas`` further DEM runs of the same schedule from beds settled with
   other seeds are averaged (and the surrogate started from each one's bed) to see the
   prediction through the particle noise.
   The regimes of the identified speeds come, by default (``--labels kinematic``), from
   kinematic labels (:mod:`drumctl.kinematics`: co-rotating and free-flight fractions, surface
   curvature; nothing from P) of short steady DEM runs with velocities, through a
   :class:`~drumctl.regimes.RegimeClassifier` calibrated on (rpm, CDI, label); with
   ``--labels table`` from the paper's rpm table (``regime_guess``).
4. Check: kinematic labels of the DEM revolutions before the schedule, of each revolution of
   it, and of its last ``--label-revs`` revolutions (a different run from the calibration
   runs: a transient under a changing speed).

Run:  python -m studies.schedule_in_dem --out studies/out/schedule_in_dem
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from drumctl import dem, plots
from drumctl import schedule as sch
from drumctl.analysis import cdi
from drumctl.cells import CellGrid
from drumctl.kinematics import label_trajectory
from drumctl.markov import cell_distributions, count_transitions
from drumctl.regimes import RegimeClassifier
from drumctl.runcache import RunCache
from drumctl.stochastic import tv_distance
from drumctl.store import atomic_write_text
from drumctl.surrogate import SpeedScheduledModel
from drumctl.testing import small_scene

SPEEDS = (30.0, 60.0, 90.0, 120.0, 150.0, 180.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("studies/out/schedule_in_dem"))
    ap.add_argument("--cache", type=Path, default=Path("studies/out/dem_runs"),
                    help="DEM run cache (content-hashed; shared with surrogate_vs_dem)")
    ap.add_argument("--revolutions", type=int, default=30, help="per steady run")
    ap.add_argument("--transient-revs", type=int, default=3)
    ap.add_argument("--from-rpm", type=float, default=30.0)
    ap.add_argument("--to-regime", default="cataracting")
    ap.add_argument("--labels", choices=("kinematic", "table"), default="kinematic",
                    help="regime labels of the identified speeds (see the module docstring)")
    ap.add_argument("--kin-revs", type=int, default=6,
                    help="revolutions of each steady run with velocities for the labels")
    ap.add_argument("--horizon", type=int, default=12)
    ap.add_argument("--max-ramp", type=float, default=30.0)
    ap.add_argument("--tolerance", type=float, default=0.05,
                    help="TV tolerance on the surrogate's prediction")
    ap.add_argument("--lead", type=int, default=3, help="DEM revolutions before the schedule")
    ap.add_argument("--label-revs", type=int, default=3)
    ap.add_argument("--replicas", type=int, default=4,
                    help="DEM runs of the same schedule from beds settled with other seeds")
    args = ap.parse_args(argv)

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    cache = RunCache(args.cache, warmup_revolutions=0)  # every run starts from its bed

    scene = small_scene()
    grid = CellGrid.paper(scene.drum.diameter)
    n = grid.n_cells
    spr = scene.run.samples_per_revolution
    t0 = time.perf_counter()
    bed = dem.settle(scene, progress=False)
    print(f"settled {scene.particles.count} particles in {time.perf_counter() - t0:.1f} s")

    # 1. identification ------------------------------------------------------------------------
    C, steady_S = [], {}
    for w in SPEEDS:
        tr, _ = cache.run(scene, bed, label=f"steady_{int(w)}", rpm=w,
                          revolutions=args.revolutions)
        c = grid.assign(tr.cross_section, drop_outside=True)
        first = np.arange(c.shape[0]) < args.transient_revs * spr
        C.append(count_transitions(c, spr, start_mask=~first, n_cells=n))
        steady_S[w] = cell_distributions(c, n, every=spr)[args.transient_revs:]
    C = np.stack(C)
    model = SpeedScheduledModel.from_counts(SPEEDS, C, grid=grid, scene=scene)
    # Regime labels of the identified speeds: kinematic labels of short steady DEM runs with
    # velocities (the last revolutions of each), and a classifier calibrated on them and the
    # CDI; or the paper's rpm table scaled by the critical speed (regime_guess).
    clf, kin = None, {}
    if args.labels == "kinematic":
        for w in SPEEDS:
            trk, _ = cache.run(scene, bed, label=f"kinematic_{int(w)}", rpm=w,
                               revolutions=args.kin_revs, velocities=True)
            kin[w] = label_trajectory(trk, samples=slice((args.kin_revs - 3) * spr, None))
        sweep = [(w, cdi(model.P(w)), kin[w].label) for w in SPEEDS]
        clf = RegimeClassifier.calibrate(sweep, scene=scene)
        print("kinematic labels of steady runs: " + ", ".join(
            f"{w:g} rpm {kin[w].label}" for w in SPEEDS) + f" ({clf.errors} misfit by the "
            "calibrated edges)")
    labels = sch.speed_labels(model, classifier=clf)
    print("identified speeds: " + ", ".join(f"{r:g} rpm {lab} (CDI {c:.2f})"
                                             for r, lab, c in labels))

    # 2. design --------------------------------------------------------------------------------
    target = sch.regime_target(model, args.to_regime, tolerance=args.tolerance,
                               classifier=clf)
    S_lead = None
    lead_sched = [args.from_rpm] * args.lead
    # The DEM run: lead revolutions, then the schedule. Design needs the DEM's bed at the end
    # of the lead, so run the lead first (cached), then design from it, then run the whole
    # thing from the settled bed (the lead is recomputed identically: same seed, same bed).
    tr_lead, _ = cache.run(scene, bed, label="lead", schedule=lead_sched)
    c_lead = grid.assign(tr_lead.cross_section, drop_outside=True)
    S_lead = cell_distributions(c_lead, n, every=spr)[-1]
    problem = sch.make_problem(model, target, from_rpm=args.from_rpm, horizon=args.horizon,
                               max_ramp=args.max_ramp, S0=S_lead)
    res = sch.solve_scp(problem)
    lvl = sch.solve_milp(problem)
    print(res.summary())
    print(lvl.summary())
    print("designed schedule (rpm): " + " ".join(f"{w:.1f}" for w in res.rpm))

    # 3. the DEM runs it -------------------------------------------------------------------------
    full = np.concatenate([lead_sched, res.rpm])
    t0 = time.perf_counter()
    # The cache is keyed by the run's content, the schedule included: a changed design is run
    # afresh.
    tr, cost = cache.run(scene, bed, label="designed", schedule=full, velocities=True)
    wall = cost.wall_seconds
    c = grid.assign(tr.cross_section, drop_outside=True)
    D = cell_distributions(c, n, every=spr)[args.lead:]  # DEM distribution at schedule revolution k
    same_start = float(tv_distance(D[0], S_lead))
    pred = res.states[:, :, 0]
    K = args.horizon

    # Replicas: the same schedule from beds settled with other seeds; the surrogate starts from
    # each replica's own bed at the start of the schedule. Averaging over replicas shrinks the
    # particle noise of a 250-particle bed by about sqrt(replicas).
    D_rep, P_rep = [D], [pred]
    for r in range(1, args.replicas):
        sc = scene.updated(run={"seed": scene.run.seed + 1000 * r})
        bed_r = dem.settle(sc, progress=False)
        tr_r, _ = cache.run(sc, bed_r, label=f"designed_rep{r}", schedule=full)
        c_r = grid.assign(tr_r.cross_section, drop_outside=True)
        D_r = cell_distributions(c_r, n, every=spr)
        D_rep.append(D_r[args.lead:])
        P_rep.append(model.simulate(D_r[args.lead], res.rpm))
    D_mean, P_mean = np.mean(D_rep, axis=0), np.mean(P_rep, axis=0)
    tv_mean_pred = tv_distance(D_mean, P_mean)
    tv_mean_tgt = tv_distance(D_mean, np.broadcast_to(target.state, D_mean.shape))
    # Scale of a mean of R bed snapshots at steady state: blocks of R revolutions of the steady
    # run at the target speed (revolutions of one run are not independent: a lower bound).
    St = steady_S[target.rpm]
    R = len(D_rep)
    blocks = np.stack([St[i:i + R].mean(axis=0) for i in range(0, St.shape[0] - R + 1, R)])
    ref_mean = tv_distance(blocks, np.broadcast_to(target.state, blocks.shape))
    mean_scale = float(ref_mean.max()) if ref_mean.size else float("nan")
    tv_pred = tv_distance(D, pred)
    tv_dem_tgt = tv_distance(D, np.broadcast_to(target.state, D.shape))
    tv_pred_tgt = res.distance
    ref = tv_distance(steady_S[target.rpm],
                      np.broadcast_to(target.state, steady_S[target.rpm].shape))
    floor_mean, floor_95 = float(ref.mean()), float(np.quantile(ref, 0.95))
    ok = tv_dem_tgt <= floor_95
    dem_reached = next((k for k in range(K + 1) if ok[k:].all()), None)

    # 4. kinematic labels -------------------------------------------------------------------------
    def rev_samples(k0, k1):  # samples of schedule revolutions k0..k1-1 (lead excluded)
        return slice((args.lead + k0) * spr, (args.lead + k1) * spr)

    lab_before = label_trajectory(tr, samples=slice(0, args.lead * spr))
    lab_after = label_trajectory(tr, samples=rev_samples(K - args.label_revs, K))
    per_rev = [label_trajectory(tr, samples=rev_samples(k, k + 1)).label for k in range(K)]

    print(f"\nDEM run: {full.size} revolutions, {wall:.1f} s wall; TV(DEM at schedule start, "
          f"bed the design started from) = {same_start:.3g}")
    print(f"DEM scale at the target speed {target.rpm:g} rpm: TV(steady DEM revolution, "
          f"target) mean {floor_mean:.3f}, 95th percentile {floor_95:.3f}")
    print(f"{'rev':>3} {'rpm':>7} {'TV(DEM,pred)':>12} {'TV(DEM,target)':>14} "
          f"{'TV(pred,target)':>15}  kinematic label of the revolution")
    for k in range(K + 1):
        w = f"{res.rpm[k - 1]:7.1f}" if k > 0 else f"{args.from_rpm:7.1f}"
        lab = per_rev[k - 1] if k > 0 else lab_before.label + " (lead)"
        print(f"{k:3d} {w} {tv_pred[k]:12.3f} {tv_dem_tgt[k]:14.3f} {tv_pred_tgt[k]:15.3f}  "
              f"{lab}")
    print(f"\nmean of {R} DEM runs (seeds {scene.run.seed} + 1000 r): TV to the mean prediction / "
          f"to the target per revolution (steady scale of a mean of {R}: "
          f"{mean_scale:.3f} at most over {ref_mean.size} blocks)")
    print("  TV(mean DEM, mean pred):   " + " ".join(f"{v:.3f}" for v in tv_mean_pred))
    print("  TV(mean DEM, target):      " + " ".join(f"{v:.3f}" for v in tv_mean_tgt))
    print("  TV(mean pred, target):     " + " ".join(
        f"{v:.3f}" for v in tv_distance(P_mean, np.broadcast_to(target.state, P_mean.shape))))
    print(f"\nsurrogate: target reached at revolution {res.reached_at} (tolerance "
          f"{args.tolerance}); DEM: within its 95th-percentile scale from revolution "
          f"{dem_reached}")
    print(f"kinematic label before: {lab_before.label}; last {args.label_revs} revolutions: "
          f"{lab_after.label} (target regime {target.regime}) "
          f"[co-rotating {lab_after.co_rotating_fraction:.2f}, free flight "
          f"{lab_after.free_flight_fraction:.3f}, curvature {lab_after.surface_curvature:.2f} d]")

    record = {
        "scene": "drumctl.testing.small_scene()", "speeds": SPEEDS,
        "labels": [{"rpm": r, "label": lab, "cdi": cc} for r, lab, cc in labels],
        "label_source": args.labels,
        "kinematic_steady": {str(w): kin[w].as_dict() for w in kin},
        "target": target.description, "target_rpm": target.rpm,
        "schedule_rpm": res.rpm.tolist(), "level_schedule_rpm": lvl.rpm.tolist(),
        "scp_cost": res.cost, "level_cost": lvl.cost,
        "surrogate_reached_at": res.reached_at, "dem_reached_at": dem_reached,
        "tv_dem_pred": tv_pred.tolist(), "tv_dem_target": tv_dem_tgt.tolist(),
        "tv_pred_target": tv_pred_tgt.tolist(), "dem_scale_mean": floor_mean,
        "dem_scale_95": floor_95, "start_tv": same_start,
        "kinematic_before": lab_before.as_dict(), "kinematic_after": lab_after.as_dict(),
        "kinematic_per_revolution": per_rev, "dem_wall_s": wall, "replicas": R,
        "tv_mean_dem_mean_pred": tv_mean_pred.tolist(),
        "tv_mean_dem_target": tv_mean_tgt.tolist(), "mean_scale_max": mean_scale,
    }
    atomic_write_text(out / "results.json", json.dumps(record, indent=1))
    _plot(out / "schedule_in_dem.png", res, tv_pred, tv_dem_tgt, tv_pred_tgt, floor_95,
          tv_mean_pred, tv_mean_tgt, R)
    print(f"wrote {out / 'results.json'} and {out / 'schedule_in_dem.png'}")
    return 0


def _plot(path, res, tv_pred, tv_dem_tgt, tv_pred_tgt, floor_95, tv_mean_pred, tv_mean_tgt, R):
    K = res.rpm.size
    fig, (a0, a1) = plots.new_figure(2, 1, sharex=True, figsize=(6.5, 5.5))
    a0.step(np.arange(K + 1), np.concatenate([res.rpm, res.rpm[-1:]]), where="post")
    a0.set_ylabel("drum speed (rpm)")
    k = np.arange(K + 1)
    a1.plot(k, tv_dem_tgt, "o-", label="DEM to target")
    a1.plot(k, tv_pred_tgt, ".-", label="surrogate to target")
    a1.plot(k, tv_pred, "s--", ms=3, label="DEM to surrogate")
    a1.axhline(floor_95, color="0.5", ls=":", label="DEM steady scale (95 %)")
    a1.plot(k, tv_mean_tgt, "^-", ms=4, label=f"mean of {R} DEM runs to target")
    a1.plot(k, tv_mean_pred, "v--", ms=4, label=f"mean of {R} DEM runs to mean prediction")
    a1.set_xlabel("revolution of the schedule")
    a1.set_ylabel("TV distance")
    a1.legend(fontsize=8)
    plots.save(fig, path, dpi=120)


if __name__ == "__main__":
    sys.exit(main())
