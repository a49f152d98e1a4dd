"""``drumctl sweep``: DEM + identification at many drum speeds, resumable, local or on Dask."""

from __future__ import annotations

from pathlib import Path

from drumctl.commands import check_speeds, flag_names, prepare_folder
from drumctl.errors import ValidationError
from drumctl.scene import Scene


def register(sub) -> None:
    p = sub.add_parser(
        "sweep", help="run the DEM and identify P at many drum speeds (resumable)",
        description="Settle the bed once, run the DEM at every speed, identify the Markov "
                    "operator P per speed and write one model file per speed "
                    "(model_<rpm>rpm.h5), the first warm-up revolution of each speed out of "
                    "the settled bed (startup_<rpm>rpm.h5, for 'surrogate build --startup'), "
                    "step changes from every speed's steady bed to every other speed "
                    "(step_<a>to<b>rpm.h5; --steps neighbours for the next slower and faster "
                    "only), chained steps from the step runs whose bed had not settled "
                    "(chain_<a>to<b>x<m>to<c>rpm.h5: a ring stepped down to a cataracting "
                    "speed, then on) "
                    "and index.json. "
                    "Re-running the same command resumes: finished speeds are skipped, "
                    "unfinished ones restart from their latest checkpoint.",
        epilog="Example: drumctl sweep drum.toml --rpm 10:320:20 -o sweep/   "
               "On a cluster: start a Dask scheduler (e.g. with dask-jobqueue's SLURMCluster) "
               "and pass --scheduler tcp://HOST:PORT.")
    p.add_argument("scene", metavar="SCENE.toml", type=Path, nargs="?",
                   help="scene file (default: the built-in paper drum)")
    p.add_argument("--rpm", metavar="START:STOP:STEP",
                   help="speeds as a range, STOP included when on the grid (e.g. 10:320:20)")
    p.add_argument("--rpm-list", metavar="R1,R2,...", help="speeds as a list (added to --rpm)")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="SWEEP_DIR",
                   help="sweep folder (created; reused to resume)")
    p.add_argument("--revolutions", type=int, help="learning revolutions per speed "
                   "(default: the scene's run.revolutions)")
    p.add_argument("--warmup", type=int, help="warm-up revolutions per speed "
                   "(default: the scene's run.warmup_revolutions)")
    p.add_argument("--settle", type=int, default=0, metavar="N",
                   help="add up to N warm-up revolutions, one at a time, until the bed has "
                        "settled (the share turning with the wall stops changing), so that a "
                        "bed still locking into centrifuging stays out of P (default 0)")
    p.add_argument("--cdi-halfwidth", default=None, metavar="WIDTH",
                   help="learn until the CDI is known this well: the half-width of its 95 %% "
                        "interval (0.3) or a share of the CDI (5%%); learning goes on a "
                        "segment at a time after --revolutions, up to --max-revolutions")
    p.add_argument("--max-revolutions", type=int, default=None, metavar="REVS",
                   help="with --cdi-halfwidth: most learning revolutions per speed "
                        "(default: 100); a speed that reaches it warns how wide its interval "
                        "still is")
    p.add_argument("--grid", default="paper", help="cell grid: paper (88 cells) or "
                   "polar:RINGSxSECTORS (default: paper)")
    p.add_argument("--segment", type=int, default=5, metavar="REVS",
                   help="learning revolutions per checkpointed segment (default: 5)")
    p.add_argument("--step-revolutions", type=int, default=None, metavar="REVS",
                   help="revolutions of the step change recorded from every speed's steady "
                        "bed to the other speeds (step_<a>to<b>rpm.h5, for the surrogate "
                        "across regimes; default: 4)")
    p.add_argument("--steps", choices=("all", "neighbours"), default="all",
                   help="step every speed's steady bed to every other speed (all, the "
                        "default: n(n-1) step runs for n speeds) or only to the next slower "
                        "and faster one (neighbours: 2(n-1) runs, cheaper; a surrogate then "
                        "borrows the steps it lacks, less accurately)")
    p.add_argument("--no-steps", action="store_true",
                   help="record no step changes (a sweep for P and the CDI only)")
    p.add_argument("--no-chains", dest="chains", action="store_false",
                   help="record no chained steps (from the beds of step runs that had not "
                        "settled, stepped on to the other speeds)")
    p.add_argument("--no-startup-refinement", dest="refine_startups", action="store_false",
                   help="record start-ups at the given speeds only (by default start-ups are "
                        "added between neighbouring speeds whose start-ups differ, for the "
                        "surrogate's first revolutions out of a bed at rest)")
    p.add_argument("--no-velocities", dest="velocities", action="store_false",
                   help="do not store particle velocities (smaller files, but the regime of "
                        "each speed is then unknown: it is read from the bed's motion)")
    p.add_argument("--workers", type=int, help="parallel jobs (default: one per core)")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--dask", choices=["local"], help="run the jobs on a Dask LocalCluster")
    ex.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                    help="run the jobs on an existing Dask scheduler")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_sweep)


def _speeds(args) -> list[float]:
    from drumctl.sweep import parse_rpm_list, parse_rpm_range

    speeds = []
    if args.rpm:
        speeds += parse_rpm_range(args.rpm)
    if args.rpm_list:
        speeds += parse_rpm_list(args.rpm_list)
    if not speeds:
        raise ValidationError("no speeds: give --rpm START:STOP:STEP and/or --rpm-list")
    return speeds


def _sweep(args) -> int:
    from drumctl.cells import CellGrid
    from drumctl.sweep import run_sweep

    scene = Scene.paper() if args.scene is None else Scene.from_toml(args.scene)
    for flag, value, low in (("--revolutions", args.revolutions, 1), ("--warmup", args.warmup, 0),
                             ("--segment", args.segment, 1), ("--workers", args.workers, 1),
                             ("--settle", args.settle, 0)):
        if value is not None and value < low:
            raise ValidationError(f"{flag} = {value} is not allowed: it must be >= {low}")
    if args.scheduler is not None and not args.scheduler.startswith(("tcp://", "tls://")):
        raise ValidationError(f"--scheduler {args.scheduler!r} is not allowed: give the "
                              "scheduler's address, e.g. tcp://HOST:8786")
    run = {}
    if args.revolutions is not None:
        run["revolutions"] = args.revolutions
    if args.warmup is not None:
        run["warmup_revolutions"] = args.warmup
    if run:
        scene = scene.updated(run=run)
    from drumctl.sweep import STEP_REVOLUTIONS

    if args.no_steps and args.step_revolutions:
        raise ValidationError("--no-steps and --step-revolutions contradict each other; give "
                              "one")
    steps = 0 if args.no_steps else (STEP_REVOLUTIONS if args.step_revolutions is None
                                     else args.step_revolutions)
    if steps < 0:
        raise ValidationError(f"--step-revolutions {steps}: an integer >= 1 is required "
                              "(--no-steps for none)")
    from drumctl.markov.resampling import MAX_REVOLUTIONS, parse_cdi_target

    if args.max_revolutions is not None and args.cdi_halfwidth is None:
        raise ValidationError("--max-revolutions caps learning towards --cdi-halfwidth: give "
                              "--cdi-halfwidth too")
    if args.cdi_halfwidth is not None:
        with flag_names(**{"cdi target": "--cdi-halfwidth"}):
            parse_cdi_target(args.cdi_halfwidth)
        cap = MAX_REVOLUTIONS if args.max_revolutions is None else args.max_revolutions
        if cap < scene.run.revolutions:
            raise ValidationError(f"--max-revolutions = {cap} is not allowed: it must be >= "
                                  f"the {scene.run.revolutions} learning revolutions "
                                  "(--revolutions) every speed runs first")
    speeds = _speeds(args)
    check_speeds(scene, speeds, "--rpm/--rpm-list")
    with flag_names(grid="--grid"):
        CellGrid.from_spec(args.grid, scene.drum.diameter)
    prepare_folder(args.output, "-o")
    result = run_sweep(scene, speeds, args.output, grid=args.grid,
                       segment_revolutions=args.segment, velocities=args.velocities,
                       step_revolutions=steps, step_to=args.steps,
                       settle_revolutions=args.settle, chains=args.chains,
                       refine_startups=args.refine_startups, cdi_target=args.cdi_halfwidth,
                       max_revolutions=args.max_revolutions,
                       workers=args.workers, dask=args.dask or args.scheduler,
                       progress=not args.no_progress)
    print()
    print(result.table())
    if result.finished:
        from drumctl.plots import sweep_cdi

        figure = sweep_cdi(result, args.output / "cdi_vs_rpm.png")
        print(f"\nCDI against rpm: {figure}")
    print(f"results: {args.output}/model_*rpm.h5, index: {args.output}/index.json")
    return 1 if result.failed else 0
