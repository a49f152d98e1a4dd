"""Study: the speed-scheduled surrogate against the DEM on held-out speeds and schedules.

What it does (all DEM runs of one small scene, one core):

1. Steady runs at the identified speeds, each from the settled bed with no warm-up. The first
   ``--transient-revs`` revolutions are the transient out of the settled bed; steady-state
   counts start after them. The DEM's own noise level is the mean total-variation (TV) distance
   between whole-bed distributions of consecutive steady revolutions.
2. A training schedule that steps between neighbouring identified speeds. Its transitions, and
   the first revolutions of the steady runs, are pooled by the speed of the revolution in which
   they start (``drumctl.markov.pool_counts_by_speed``) and added to the steady counts
   (``drumctl.markov.with_transients``): the model "with transients".
3. Held-out speed: for each ``w*`` the surrogate is built without ``w*``; particles left of the
   bed's centre of mass are tagged at a steady revolution of the DEM run at ``w*`` and followed
   for 20 revolutions; the surrogate starts from the same tagged distribution. TV per revolution,
   averaged over several start revolutions; in-sample (``w*`` included) for reference.
4. Time-varying speed: a test schedule (different from the training one, with speeds between
   the identified ones) crossing from rolling to centrifuging and back; the surrogate starts
   from the DEM's bed at revolution 0 and predicts every revolution. Goal (issue 8): whole-bed
   TV per revolution within twice the DEM's steady revolution-to-revolution TV (interpolated in
   speed) on every revolution. The test starts from the settled bed, so a third model adds the
   start-up operator (the first revolution out of a bed at rest), identified from beds settled
   with other seeds, and simulates ``from_rest``.
5. Run time: DEM against surrogate for the same prediction.
6. The identified model in python-control: deviation coordinates, ``dlqr``, balanced
   truncation error against its bound, at speeds between the identified ones.

Run:  python -m studies.surrogate_vs_dem --out studies/out/surrogate_vs_dem
(DEM runs are cached by their content in ``--cache``, shared with ``studies.schedule_in_dem``:
a run is reused only when its scene, bed, options and the DEM sources are the same;
``drumctl.runcache``.)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from drumctl import dem, linear, regions
from drumctl.cells import CellGrid
from drumctl.markov import (
    cell_distributions,
    count_transitions,
    pool_counts_by_speed,
    startup_counts,
    with_transients,
)
from drumctl.runcache import RunCache
from drumctl.stochastic import tv_distance
from drumctl.store import atomic_write_text
from drumctl.surrogate import SpeedScheduledModel
from drumctl.testing import small_scene
from drumctl.units import parse_schedule

SPEEDS = (30.0, 60.0, 90.0, 120.0, 150.0, 180.0)
HELD_OUT = (90.0, 150.0)
STARTUP_SEEDS = (8, 9, 10, 11)  # beds for the start-up operator; the test bed has seed 7
TRAIN = (30, 60, 30, 90, 60, 120, 90, 150, 120, 180, 150, 180, 120, 150, 90, 120, 60, 90, 30, 60)
TEST = "45x4,100x4,165x4,75x4,135x4,30x4"
RAMP_S = 0.3  # s, linear speed ramps at the start of each revolution in the second test run


def iid_tv(S: np.ndarray, n_particles: int, rng, draws: int = 200) -> np.ndarray:
    """Mean TV between each distribution S[k] and ``n_particles`` independent draws from it.

    What the error of a perfect model of the expected distribution would be if the particles
    were independent. It is *not* a floor for a dense bed: packing keeps the number of particles
    per cell close to fixed, so the DEM fluctuates less than independent draws (the study finds
    whole-bed TV well below this number). Reported as "iid" for scale only.
    """
    out = np.empty(S.shape[0])
    for k, p in enumerate(S):
        p = np.clip(p, 0.0, None)
        X = rng.multinomial(n_particles, p / p.sum(), size=draws) / n_particles
        out[k] = tv_distance(X, np.broadcast_to(p, X.shape)).mean()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("studies/out/surrogate_vs_dem"))
    ap.add_argument("--revolutions", type=int, default=30, help="per steady run")
    ap.add_argument("--transient-revs", type=int, default=3)
    ap.add_argument("--horizon", type=int, default=20, help="held-out prediction, revolutions")
    ap.add_argument("--cache", type=Path, default=Path("studies/out/dem_runs"),
                    help="DEM run cache (content-hashed; shared with schedule_in_dem)")
    args = ap.parse_args(argv)

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    cache = RunCache(args.cache, warmup_revolutions=0)  # every run starts from its bed

    rng = np.random.default_rng(0)
    scene = small_scene()
    grid = CellGrid.paper(scene.drum.diameter)
    n = grid.n_cells
    spr = scene.run.samples_per_revolution
    t0 = time.perf_counter()
    bed = dem.settle(scene, progress=False)
    print(f"settled {scene.particles.count} particles in {time.perf_counter() - t0:.1f} s; "
          f"critical speed {scene.critical_rpm:.0f} rpm")

    # 1. steady runs ---------------------------------------------------------------------
    steady_C, trans_C, fluct, cells_at, wall_at, xy_at = {}, {}, {}, {}, {}, {}
    for w in SPEEDS:
        tr, cost = cache.run(scene, bed, label=f"steady_{int(w)}", rpm=w,
                             revolutions=args.revolutions)
        wall = cost.wall_seconds
        c = grid.assign(tr.cross_section, drop_outside=True)
        cells_at[w], wall_at[w], xy_at[w] = c, wall, tr.cross_section
        first = np.arange(c.shape[0]) < args.transient_revs * spr
        steady_C[w] = count_transitions(c, spr, start_mask=~first, n_cells=n)
        trans_C[w] = count_transitions(c, spr, start_mask=first, n_cells=n)
        S = cell_distributions(c, n, every=spr)[args.transient_revs:]
        fluct[w] = float(tv_distance(S[1:], S[:-1]).mean())
        print(f"steady {w:5.0f} rpm: {wall:6.1f} s wall, {int(steady_C[w].sum())} steady "
              f"transitions, rev-to-rev TV {fluct[w]:.3f}")

    def build(speeds, with_transients):
        C = np.stack([steady_C[w] + (trans_C[w] if with_transients else 0) for w in speeds])
        return SpeedScheduledModel.from_counts(speeds, C, grid=grid, scene=scene)

    # 2. training schedule (transients) -----------------------------------------------------
    train_sched = np.repeat(np.asarray(TRAIN, float), 3)
    tr, cost = cache.run(scene, bed, label="train", schedule=train_sched)
    wall_train = cost.wall_seconds
    c_train = grid.assign(tr.cross_section, drop_outside=True)
    pooled, unmatched = pool_counts_by_speed(c_train, tr.rpm, SPEEDS, spr, n_cells=n)
    print(f"training schedule: {train_sched.size} revolutions, {wall_train:.1f} s wall, "
          f"{int(pooled.sum())} transitions pooled, {unmatched} unmatched")
    steady_model = build(SPEEDS, False)
    full_model = with_transients(build(SPEEDS, True), pooled)

    # 3. held-out speed -----------------------------------------------------------------------
    held = []
    for ws in HELD_OUT:
        others = tuple(w for w in SPEEDS if w != ws)
        pooled_others = pool_counts_by_speed(c_train, tr.rpm, others, spr, n_cells=n)[0]
        variants = {"without w*": build(others, False),
                    "without w*, +transients": with_transients(build(others, True),
                                                               pooled_others),
                    "in-sample": steady_model}
        c = cells_at[ws]
        xy = xy_at[ws]
        starts = range(args.transient_revs,
                       c.shape[0] // spr - args.horizon)
        for label, model in variants.items():
            for method in ("nearest", "linear", "count-weighted", "pchip"):
                errs, iids, Ss, Ds = [], [], [], []
                for k0 in starts:
                    # Tag in the DEM, the same particles for every model: those left of the
                    # bed's centre of mass at the start revolution.
                    x = xy[k0 * spr, :, 0]
                    who = np.flatnonzero((x < x.mean()) & (c[k0 * spr] >= 0))
                    D = cell_distributions(c[k0 * spr:(k0 + args.horizon) * spr + 1], n, every=spr,
                                           particles=who)
                    S = model.simulate(D[0], [ws] * args.horizon, method=method)
                    errs.append(tv_distance(S, D))
                    iids.append(iid_tv(S[1:], who.size, rng, draws=50).mean())
                    Ss.append(S)
                    Ds.append(D)
                e = np.mean(errs, axis=0)
                # Averaging over the start revolutions first removes most of the DEM's
                # particle noise, so model differences show.
                e_avg = tv_distance(np.mean(Ss, axis=0), np.mean(Ds, axis=0))
                held.append({"w_star": ws, "model": label, "method": method,
                             "tv_mean": float(e[1:].mean()), "tv_max": float(e[1:].max()),
                             "iid_tv": float(np.mean(iids)),
                             "tv_of_averages_mean": float(e_avg[1:].mean()),
                             "tv_per_rev": e.tolist(), "n_starts": len(errs)})
    print("\nheld-out speed: tagged = particles left of the bed's centre of mass; TV per "
          f"revolution (mean / max over {args.horizon} revolutions, averaged over start "
          "revolutions)")
    print("(TV of averages: distributions averaged over the start revolutions first)")
    print(f"{'w*':>5} {'model':<26} {'method':<15} {'mean TV':>8} {'max TV':>8} {'iid':>6} "
          f"{'TV of averages':>15}")
    for h in held:
        print(f"{h['w_star']:>5.0f} {h['model']:<26} {h['method']:<15} {h['tv_mean']:>8.3f} "
              f"{h['tv_max']:>8.3f} {h['iid_tv']:>6.3f} {h['tv_of_averages_mean']:>15.3f}")

    # 4. time-varying speed ---------------------------------------------------------------------
    test_sched = parse_schedule(TEST)
    fl = np.interp(np.append(test_sched, test_sched[-1]), SPEEDS, [fluct[w] for w in SPEEDS])
    goal = 2.0 * fl
    # Start-up operator: the first revolution out of a bed at rest, identified from beds settled
    # with other seeds (never the test's bed), one one-revolution run per seed and speed.
    C_rest = np.zeros((len(SPEEDS), n, n))
    for seed in STARTUP_SEEDS:
        sc_seed = scene.updated(run={"seed": seed})
        bed_seed = dem.settle(sc_seed, progress=False)
        for q, w in enumerate(SPEEDS):
            tr_up, _ = cache.run(sc_seed, bed_seed, label=f"startup_seed{seed}_{int(w)}",
                                 rpm=w, revolutions=1)
            C_rest[q] += startup_counts(grid.assign(tr_up.cross_section, drop_outside=True),
                                        spr, n_cells=n)
    models = {"steady only": (steady_model, False), "with transients": (full_model, False),
              "transients + start-up": (full_model.with_startup(SPEEDS, C_rest), True)}
    print(f"start-up operator: first revolution of {len(STARTUP_SEEDS)} beds settled with seeds "
          f"{STARTUP_SEEDS} at each identified speed")
    sched_rows, runs, walls = [], {}, {}
    for run_name, ramp in (("steps", 0.0), ("steps+ramps", RAMP_S)):
        tr_test, cost = cache.run(scene, bed, label=f"test_ramp{ramp:g}", schedule=test_sched,
                                  ramp_time=ramp)
        walls[run_name] = cost.wall_seconds
        D = cell_distributions(grid.assign(tr_test.cross_section, drop_outside=True), n,
                               every=spr)
        runs[run_name] = D
        for label, (model, from_rest) in models.items():
            for method in ("linear", "count-weighted", "pchip"):
                t1 = time.perf_counter()
                S = model.simulate(D[0], test_sched, method=method, from_rest=from_rest)
                t_sur = time.perf_counter() - t1
                e = tv_distance(S, D)
                iid = iid_tv(S, scene.particles.count, rng)
                sched_rows.append({"run": run_name, "model": label, "method": method,
                                   "tv_per_rev": e.tolist(), "iid_tv": iid.tolist(),
                                   "tv_mean": float(e[1:].mean()),
                                   "tv_max": float(e[1:].max()),
                                   "revs_within_goal": int((e[1:] <= goal[1:]).sum()),
                                   "surrogate_s": t_sur})
    print(f"\ntime-varying schedule {TEST} ({test_sched.size} revolutions; 'steps+ramps': "
          f"{RAMP_S:g} s linear ramps), surrogate started from the DEM bed at revolution 0; "
          "iid = mean TV between the prediction and 250 independent draws from it (not a floor: "
          "packing makes the DEM fluctuate less)")
    print(f"{'run':<12} {'model':<22} {'method':<15} {'mean TV':>8} {'max TV':>8} "
          f"{'rev 1':>6} {'iid':>6} {'revs <= 2x DEM noise':>21}")
    for r in sched_rows:
        print(f"{r['run']:<12} {r['model']:<22} {r['method']:<15} {r['tv_mean']:>8.3f} "
              f"{r['tv_max']:>8.3f} {r['tv_per_rev'][1]:>6.3f} {np.mean(r['iid_tv'][1:]):>6.3f} "
              f"{r['revs_within_goal']:>14d} / {test_sched.size}")
    print(f"goal on revolution 1: {goal[1]:.3f}")
    # How predictable is revolution 1 at all? The DEM from the test bed with every position
    # moved by ~1e-7 m (2e-5 of a diameter), against the test run: chaos alone.
    D_test = runs["steps"]
    rev1_dem = []
    for rep in range(1, 5):
        pos = bed.positions + np.random.default_rng(rep).normal(scale=1e-7,
                                                                size=bed.positions.shape)
        tr_p, _ = cache.run(scene, dataclasses.replace(bed, positions=pos),
                            label=f"perturbed{rep}_45", rpm=test_sched[0], revolutions=1)
        D_p = cell_distributions(grid.assign(tr_p.cross_section, drop_outside=True), n,
                                 every=spr)
        rev1_dem.append(float(tv_distance(D_p[1], D_test[1])))
    print(f"revolution 1, DEM from the test bed perturbed by 1e-7 m against the test run: TV "
          f"{np.mean(rev1_dem):.3f} (min {min(rev1_dem):.3f}, max {max(rev1_dem):.3f}; "
          f"{len(rev1_dem)} runs): the DEM's own unpredictability")
    for run_name in runs:
        rows = [r for r in sched_rows if r["run"] == run_name]
        best = min(rows, key=lambda r: r["tv_mean"])
        print(f"\nper revolution, {run_name} (best row: {best['model']}, {best['method']}):")
        print(f"{'rev':>4} {'rpm':>6} {'TV':>7} {'goal':>7} {'iid':>7}")
        for k in range(1, test_sched.size + 1):
            print(f"{k:>4} {test_sched[k - 1]:>6.0f} {best['tv_per_rev'][k]:>7.3f} "
                  f"{goal[k]:>7.3f} {best['iid_tv'][k]:>7.3f}")

    # 5. run time -------------------------------------------------------------------------------
    t_sur = min(r["surrogate_s"] for r in sched_rows)
    wall_test = walls["steps"]
    print(f"\nrun time for the {test_sched.size}-revolution schedule: DEM {wall_test:.1f} s, "
          f"surrogate {t_sur * 1e3:.2f} ms, speed-up {wall_test / t_sur:.0f}x")

    # 6. python-control view of the identified model ------------------------------------------
    import control

    from drumctl.reduce import frequency_response, hinf_on_grid

    print("\nlinearisation (steady-only model, outputs: left/right/top/bottom halves of the bed): "
          "deviation coordinates, dlqr (Q = I, R = 1), balanced truncation; H-inf error on "
          "2000 frequencies against the bound 2 sum(discarded HSV)")
    print(f"{'rpm':>5} {'live-1':>7} {'max|pole|':>10} {'dlqr max|cl|':>13} "
          + " ".join(f"{'err r=' + str(r):>10} {'bound':>9}" for r in (2, 5, 10)))
    th = np.linspace(1e-3, np.pi, 2000)
    lin = []
    for w in (75.0, 100.0, 165.0):
        C = regions.groups(steady_model, ["left-half", "right-half", "top", "bottom"], rpm=w)
        dev = linear.statespace(steady_model, w, outputs=C, deviation=True)
        _, _, E = control.dlqr(dev, np.eye(dev.nstates), np.eye(1))
        G = frequency_response(dev.A, dev.B, dev.C, thetas=th)
        row = {"rpm": w, "states": dev.nstates,
               "max_pole": float(np.abs(control.poles(dev)).max()),
               "dlqr_max_closed_loop": float(np.abs(E).max()), "reduced": []}
        for r in (2, 5, 10):
            red = linear.reduced(steady_model, w, r, outputs=C)
            err = hinf_on_grid(G - frequency_response(red.A, red.B, red.C, thetas=th))
            row["reduced"].append({"r": r, "hinf_error_grid": err, "bound": red.error_bound})
        lin.append(row)
        print(f"{w:>5.0f} {row['states']:>7d} {row['max_pole']:>10.4f} "
              f"{row['dlqr_max_closed_loop']:>13.4f} "
              + " ".join(f"{x['hinf_error_grid']:>10.2e} {x['bound']:>9.2e}"
                         for x in row["reduced"]))

    result = {"scene": scene.to_dict(), "speeds": SPEEDS, "held_out": HELD_OUT,
              "train_schedule": train_sched.tolist(), "test_schedule": TEST,
              "dem_rev_to_rev_tv": {str(w): fluct[w] for w in SPEEDS},
              "dem_wall_s": {"steady": {str(w): wall_at[w] for w in SPEEDS},
                             "train": wall_train, "test": walls},
              "held_out_results": held, "schedule_results": sched_rows,
              "goal_per_rev": goal.tolist(), "rev1_dem_vs_perturbed_dem_tv": rev1_dem,
              "linearisation": lin}
    atomic_write_text(out / "results.json", json.dumps(result, indent=1) + "\n")
    print(f"wrote {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
