"""Study: schedules to a regime, designed on the paper drum's surrogate, run back in the DEM.

    python -m studies.regime_schedules_in_dem --surrogate SURROGATE.h5 --out docs/regime_schedules

Three kinds of regime target, each designed with ``drumctl.schedule`` (SCP, 20 revolutions,
at most 40 rpm change per revolution) on a surrogate built from a sweep folder
(``drumctl surrogate build SWEEP_DIR``, with step responses):

* reach centrifuging from the rolling bed at 40 rpm;
* leave centrifuging: from the bed at 210 rpm to cataracting;
* reach cataracting from 40 rpm without entering centrifuging on the way
  (``avoid=("centrifuging",)``).

Each design that reaches its target is run in the DEM (a bed settled with seed 7, which the
sweep did not use, brought to its steady state at the start speed by a few revolutions there),
with velocities, and every revolution gets the regime observed in the DEM bed
(``drumctl.kinematics``) beside the label the surrogate predicts (that of the speed), the
regime its predicted bed looks like (``predicted_bed``: that of the identified speed whose
steady bed is nearest, ``drumctl.schedule.bed_regime``) and the whole-bed TV between the
surrogate's and the DEM's distribution. A design that does not reach
its target is reported with the closest distance the surrogate predicts.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from drumctl import dem
from drumctl import schedule as sch
from drumctl.errors import ScheduleInfeasibleError
from drumctl.kinematics import regime_meta
from drumctl.markov import cell_distributions
from drumctl.runcache import RunCache
from drumctl.stochastic import tv_distance
from drumctl.store import atomic_write_text
from drumctl.surrogate import SpeedScheduledModel

CASES = (  # name, from rpm, regime, avoided regimes
    ("reach centrifuging", 40.0, "centrifuging", ()),
    ("leave centrifuging", 210.0, "cataracting", ()),
    ("cataracting without centrifuging", 40.0, "cataracting", ("centrifuging",)),
)
HORIZON, MAX_RAMP = 20, 40.0
SEED = 7
START_REVOLUTIONS = 6  # revolutions at the start speed before the schedule: its steady bed


def _design(model, regime, from_rpm, avoid):
    target = sch.regime_target(model, regime)
    problem = sch.make_problem(model, target, from_rpm=from_rpm, horizon=HORIZON,
                               max_ramp=MAX_RAMP, avoid=avoid)
    t = time.perf_counter()
    try:
        result = sch.solve_problem(problem, "scp")
    except ScheduleInfeasibleError as exc:
        return None, time.perf_counter() - t, str(exc)
    return result, time.perf_counter() - t, ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--surrogate", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--cache", type=Path, default=Path("studies/out/dem_runs"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    model = SpeedScheduledModel.read(args.surrogate)
    scene = model.scene.updated(run={"seed": SEED})
    grid = model.grid
    spr = scene.run.samples_per_revolution
    cache = RunCache(args.cache, warmup_revolutions=0)
    bed0 = dem.settle(scene, progress=False)
    rows = []
    for name, w0, regime, avoid in CASES:
        result, seconds, error = _design(model, regime, w0, avoid)
        row = {"name": name, "from_rpm": w0, "regime": regime, "avoid": list(avoid),
               "design_seconds": seconds}
        if result is None:
            row["error"] = error
            print(f"{name}: not reached in the surrogate ({seconds:.1f} s): {error}")
            rows.append(row)
            continue
        _, bed = dem.run(scene, bed=bed0, rpm=w0, revolutions=START_REVOLUTIONS,
                         warmup_revolutions=0, progress=False, return_bed=True)
        traj, cost = cache.run(scene, bed, label=f"regime_{regime}_from{w0:g}",
                               schedule=result.rpm, velocities=True)
        cells = grid.assign(traj.cross_section, drop_outside=True)
        S_dem = cell_distributions(cells, grid.n_cells, every=spr)
        observed = [regime_meta(traj.select(slice(k * spr, (k + 1) * spr + 1)))["regime"]
                    for k in range(result.rpm.size)]
        predicted = [sch.regime_label(model, float(w)) for w in result.rpm]
        looks = result.bed_regimes()
        # the surrogate from the DEM's own bed at the start, so that only the schedule differs
        X = model.simulate(S_dem[0], result.rpm, previous_rpm=w0)
        row.update({"rpm": result.rpm.tolist(), "reached_at": result.reached_at,
                    "held_from": result.held_from,
                    "target_tv_predicted": result.distance.tolist(),
                    "target_tv_dem": tv_distance(S_dem, np.broadcast_to(
                        result.problem.target.state, S_dem.shape), axis=1).tolist(),
                    "surrogate_vs_dem_tv": tv_distance(X, S_dem, axis=1).tolist(),
                    "observed": observed, "predicted": predicted, "predicted_bed": looks,
                    "dem_wall_seconds": cost.wall_seconds})
        hold = range(result.held_from - 1, result.rpm.size) if result.held_from else range(0)
        row["holds_in_dem"] = bool(all(observed[k] == regime for k in hold)
                                   and (not avoid or all(o not in avoid for o in observed)))
        print(f"{name}: designed in {seconds:.2f} s, reached at revolution {result.reached_at}; "
              f"DEM {cost.wall_seconds:.0f} s")
        for k in range(result.rpm.size):
            print(f"  rev {k + 1:2d} {result.rpm[k]:6.1f} rpm  surrogate {predicted[k]:<13} "
                  f"(its bed {looks[k]:<13}) DEM {observed[k]:<13} TV to target: predicted "
                  f"{result.distance[k + 1]:.3f}, DEM {row['target_tv_dem'][k + 1]:.3f}")
        rows.append(row)
    atomic_write_text(args.out / "results.json", json.dumps({"cases": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
