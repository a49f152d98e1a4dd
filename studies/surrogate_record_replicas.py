"""Study: does the surrogate gain from a second recording of every transient record?

    python -m studies.surrogate_record_replicas --sweep SWEEP_DIR --out DIR

The surrogate study (:mod:`studies.surrogate_across_regimes`) leaves revolutions above its
per-revolution goal where the replica oracle, a chain of each case's own transitions, has
almost none. This study asks whether the surrogate is short of data or of state. Every step
run and chained step of the sweep is recorded again, from the steady bed of the checkpoint
before the one the sweep used (the same steady state a few revolutions earlier, so another
sample of it), and pooled with the sweep's: runs of one step are summed, so every transient
record then holds twice the transitions. The default surrogate with the replicas of the steps,
of the chains and of both is run on the surrogate study's cases from the DEM distributions it
saved (``--study``, its output folder: ``results.json`` names the cases,
``dem_distributions.npz`` holds their DEM runs; no DEM run of the cases here), beside the
surrogate without them.

If the record's sampling noise were what is left, the replicas would lower the error; if the
figures stay, what is left is the model's: what the cell distribution and the rule can say.
The replica runs land in ``--runs`` and are reused on a rerun; ``OUT/results.json`` holds the
figures.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from drumctl import markov
from drumctl.scene import Scene
from drumctl.stochastic import tv_distance
from drumctl.surrogate import SpeedScheduledModel
from drumctl.sweep import chain_name, read_index, step_name, step_run_finished, sweep_files
from drumctl.trajectory import Trajectory
from drumctl.units import parse_schedule
from studies._common import fmt_table, write_json

VARIANTS = {"default": (), "replica steps": ("steps",), "replica chains": ("chains",),
            "replica steps and chains": ("steps", "chains")}


def _record(job) -> str:
    """Run one replica: ``(scene_toml, bed_path, legs, to_rpm, revolutions, path)``, ``legs``
    the ``(rpm, revolutions)`` turned before the recorded step (a chain's speed between)."""
    import numba

    from drumctl import dem

    numba.set_num_threads(1)  # as the sweep's runs
    scene_toml, bed_path, legs, to_rpm, revolutions, path = job
    scene = Scene.from_toml_string(scene_toml)
    if step_run_finished(path, scene, to_rpm, revolutions):
        return Path(path).name
    bed = dem.Bed.read(bed_path)
    for rpm, m in legs:
        _, bed = dem.run(scene, bed=bed, rpm=rpm, warmup_revolutions=0, revolutions=m,
                         progress=False, return_bed=True)
    dem.run(scene, bed=bed, rpm=to_rpm, warmup_revolutions=0, revolutions=revolutions,
            output=path, velocities=True, progress=False)
    return Path(path).name


def _replica_jobs(folder: Path, found, originals: dict, out: Path) -> dict:
    """The replica runs of a sweep's steps and chains (``originals``: their trajectories), each
    from the checkpoint before the last of the job it starts from."""
    scene_toml = (folder / "scene.toml").read_text()
    jobs = {float(j["rpm"]): folder / "jobs" / j["key"] for j in read_index(folder)["jobs"]}

    def bed(rpm):
        beds = sorted(jobs[rpm].glob("seg_[0-9][0-9][0-9].bed.h5"))
        if len(beds) < 2:
            raise SystemExit(f"the job at {rpm:g} rpm has {len(beds)} checkpoint(s); a replica "
                             "needs the one before the last")
        return str(beds[-2])

    def job(a, legs, tr, name):
        revolutions = (tr.rpm.size - 1) // tr.samples_per_revolution
        return (scene_toml, bed(a), legs, float(tr.rpm[0]), revolutions, str(out / name))

    return {"steps": [job(a, (), tr, step_name(a, float(tr.rpm[0])))
                      for (_, a), tr in zip(found.steps, originals["steps"])],
            "chains": [job(a, ((v, m),), tr, chain_name(a, v, m, float(tr.rpm[0])))
                       for (_, (a, v, m)), tr in zip(found.chains, originals["chains"])]}


def _model(base, found, originals: dict, replicas: dict, use: tuple):
    # the default surrogate of the sweep (as the surrogate study builds it), replicas pooled in
    steps = list(originals["steps"]) + (replicas["steps"] if "steps" in use else [])
    chains = list(originals["chains"]) + (replicas["chains"] if "chains" in use else [])
    from_rpms = [a for _, a in found.steps] * (1 + ("steps" in use))
    paths = [c for _, c in found.chains] * (1 + ("chains" in use))
    return markov.with_step_runs(base, steps, from_rpms=from_rpms, chain_runs=chains,
                                 chains=paths)


def _scores(model, cases, dem) -> list[dict]:
    out = []
    for i, case in enumerate(cases):
        name, schedule, running = case["name"], case["schedule"], case["from_rpm"]
        S, T = dem[f"case{i}_run_S"], dem[f"case{i}_run_T"]
        X = model.simulate(np.stack([S[0], T[0]], axis=1), parse_schedule(schedule),
                           from_rest=running is None, previous_rpm=running)
        out.append({"name": name, "schedule": schedule, "from_rpm": running,
                    "whole_bed_tv": tv_distance(X[1:, :, 0], S[1:], axis=1),
                    "tagged_tv": tv_distance(X[1:, :, 1], T[1:], axis=1)})
    return out


def _summary(rows) -> dict:
    whole = [r["whole_bed_tv"] for r in rows]
    return {"cases": len(rows), "mean": float(np.mean([w.mean() for w in whole])),
            "max": float(max(w.max() for w in whole)),
            "revolutions_over_0.10": int(sum((w > 0.10).sum() for w in whole)),
            "tagged_mean": float(np.mean([r["tagged_tv"].mean() for r in rows]))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sweep", type=Path, required=True,
                    help="the surrogate study's sweep folder (finished, with steps and chains)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--study", type=Path, default=Path("docs/surrogate"),
                    help="the surrogate study's output folder (default: %(default)s)")
    ap.add_argument("--runs", type=Path, default=Path("studies/out/replica_runs"),
                    help="folder of the replica runs, reused on a rerun (default: %(default)s)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    study = json.loads((args.study / "results.json").read_text())
    cases, speeds = study["cases"], [float(w) for w in study["speeds"]]
    dem = np.load(args.study / "dem_distributions.npz")
    missing = [i for i in range(len(cases)) if f"case{i}_run_S" not in dem]
    if missing:
        raise SystemExit(f"{args.study} lacks the DEM runs of {len(missing)} of its "
                         f"{len(cases)} cases; rerun studies.surrogate_across_regimes")
    found = sweep_files(args.sweep, speeds)
    args.runs.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    originals = {"steps": [Trajectory.read(p) for p, _ in found.steps],
                 "chains": [Trajectory.read(p) for p, _ in found.chains]}
    jobs = _replica_jobs(args.sweep, found, originals, args.runs)
    t0 = time.perf_counter()
    todo = jobs["steps"] + jobs["chains"]
    with ProcessPoolExecutor(args.workers) as pool:
        for k, name in enumerate(pool.map(_record, todo), 1):
            print(f"[{k}/{len(todo)}] {name}", flush=True)
    print(f"{len(jobs['steps'])} replica steps and {len(jobs['chains'])} replica chains ready "
          f"in {time.perf_counter() - t0:.0f} s")
    replicas = {kind: [Trajectory.read(j[-1]) for j in runs] for kind, runs in jobs.items()}
    plain = SpeedScheduledModel.from_models([markov.TransitionModel.read(p)
                                             for p in found.models])
    base = markov.with_startup_runs(plain, [Trajectory.read(p) for p in found.startup])
    summary, per_case = {}, {}
    for label, use in VARIANTS.items():
        rows = _scores(_model(base, found, originals, replicas, use), cases, dem)
        per_case[label] = rows
        summary[label] = {"every case": _summary(rows),
                          "from rest": _summary([r for r in rows if r["from_rpm"] is None]),
                          "from a running bed": _summary([r for r in rows if r["from_rpm"]])}
    table = [{"surrogate": label, **s["every case"]} for label, s in summary.items()]
    print(fmt_table(table, [("surrogate", "surrogate", "s"), ("mean", "mean", ".3f"),
                            ("max", "worst", ".3f"),
                            ("revolutions_over_0.10", "revs > 0.10", "d"),
                            ("tagged_mean", "tagged", ".3f")]))
    write_json(args.out / "results.json",
               {"sweep": str(args.sweep), "study": str(args.study), "summary": summary,
                "speeds": speeds, "cases": per_case, "wall_seconds": time.perf_counter() - t0})
    print(f"wrote {args.out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
