"""``drumctl simulate SCENE.toml -o run.h5``: settle a bed and turn the drum (the numba DEM),
at one speed or along a speed schedule (``--schedule 40x6,150x6`` or the CSV that
``drumctl schedule`` writes)."""

from __future__ import annotations

import math
from pathlib import Path

from drumctl.commands import add_force, prepare_outputs
from drumctl.errors import ValidationError


def register(sub) -> None:
    p = sub.add_parser(
        "simulate", help="run the DEM of a scene and write the sampled trajectory",
        description="Fill and settle the drum of SCENE.toml (or start from --bed), turn it at "
                    "--rpm for --warmup + --revolutions revolutions (or along --schedule, one "
                    "speed per revolution) and write the sampled trajectory (HDF5). A progress "
                    "bar shows revolutions, simulated seconds and particle-steps per second.")
    p.add_argument("scene", metavar="SCENE.toml", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True, metavar="RUN.h5",
                   help="trajectory file to write (appears only when the run completes)")
    p.add_argument("--rpm", type=float, default=None, help="drum speed (default: the scene's)")
    p.add_argument("--schedule", default=None, metavar="SCHEDULE",
                   help="speed per revolution instead of --rpm: RPMxREVOLUTIONS items "
                        "('40x6,150x6,230x6') or a CSV with an 'rpm' column, one row per "
                        "revolution (what `drumctl schedule` writes); every revolution is "
                        "sampled unless --warmup says how many of them are warm-up")
    p.add_argument("--ramp-time", type=float, default=0.0, metavar="SECONDS",
                   help="with --schedule: change speed linearly over this many seconds at "
                        "the start of each revolution whose speed differs (default 0: steps)")
    p.add_argument("--revolutions", type=int, default=None,
                   help="learning revolutions (default: the scene's)")
    p.add_argument("--warmup", type=int, default=None,
                   help="warm-up revolutions before sampling (default: the scene's; 0 with "
                        "--schedule)")
    p.add_argument("--samples-per-revolution", type=int, default=None, dest="spr",
                   help="samples per revolution (default: the scene's)")
    p.add_argument("--cdi-halfwidth", default=None, metavar="WIDTH",
                   help="go on learning until the CDI (88-cell grid) is known this well: the "
                        "half-width of its 95 %% interval (0.3) or a share of the CDI (5%%); "
                        "--revolutions first, then --segment more at a time up to "
                        "--max-revolutions")
    p.add_argument("--max-revolutions", type=int, default=None, metavar="REVS",
                   help="with --cdi-halfwidth: most learning revolutions (default 100)")
    p.add_argument("--segment", type=int, default=5, metavar="REVS",
                   help="with --cdi-halfwidth: revolutions added at a time (default 5)")
    p.add_argument("--velocities", action="store_true", help="also store velocities")
    p.add_argument("--spins", action="store_true", help="also store angular velocities")
    p.add_argument("--bed", type=Path, default=None,
                   help="start from this settled bed (HDF5 written by --save-bed)")
    p.add_argument("--save-bed", type=Path, default=None, metavar="BED.h5",
                   help="write the settled bed here (reuse it with --bed for a speed sweep)")
    p.add_argument("--final-bed", type=Path, default=None, metavar="BED.h5",
                   help="write the final state here (a checkpoint to continue from)")
    p.add_argument("--threads", type=int, default=1,
                   help="threads for the DEM kernels (default 1: bit-reproducible; more pays "
                        "off for large beds, about 1.8x on 2 cores at 200 000 particles, and "
                        "is reproducible for the same thread count)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_force(p)
    p.set_defaults(func=_simulate)


def _simulate(args) -> int:
    from drumctl.dem import Bed, run, settle
    from drumctl.errors import SimulationError
    from drumctl.scene import Scene

    scene = Scene.from_toml(args.scene)
    if args.threads < 1:
        raise ValidationError(f"--threads = {args.threads} is not allowed: it must be >= 1")
    for name in ("revolutions", "warmup", "spr"):
        value = getattr(args, name)
        if value is not None and value < (0 if name == "warmup" else 1):
            raise ValidationError(f"--{name.replace('spr', 'samples-per-revolution')} = "
                                  f"{value} is not allowed: it must be >= "
                                  f"{0 if name == 'warmup' else 1}")
    if args.rpm is not None and not (math.isfinite(args.rpm) and args.rpm > 0):
        raise ValidationError(f"--rpm = {args.rpm:g} is not allowed: it must be > 0")
    schedule = None if args.schedule is None else read_schedule(args.schedule)
    if schedule is not None:
        if args.rpm is not None or args.revolutions is not None:
            raise ValidationError("--schedule gives the speed and the number of every "
                                  "revolution: leave out --rpm and --revolutions")
        if args.warmup is None:
            args.warmup = 0
        if args.warmup >= schedule.size:
            raise ValidationError(f"--warmup = {args.warmup} is not allowed: the schedule has "
                                  f"{schedule.size} revolutions and at least one must be "
                                  "sampled")
    if args.ramp_time != 0.0 and schedule is None:
        raise ValidationError("--ramp-time needs --schedule")
    cap = _check_cdi_target(args, scene, schedule)
    scene.check_sampling(scene.run.rpm if args.rpm is None else args.rpm, args.spr,
                         rpm_name="--rpm" if args.rpm is not None else "[run] rpm",
                         spr_name="--samples-per-revolution" if args.spr is not None
                         else "[run] samples_per_revolution", exc=ValidationError)
    prepare_outputs([("-o", args.output),
                     ("--save-bed", args.save_bed if args.bed is None else None),
                     ("--final-bed", args.final_bed)], args.force)
    if args.bed is not None:
        bed = Bed.read(args.bed)
    else:
        bed = settle(scene, progress=not args.quiet, threads=args.threads)
        if args.save_bed is not None:
            bed.write(args.save_bed)
            print(f"settled bed written to {args.save_bed}")
    try:
        traj, final = run(scene, bed=bed, rpm=args.rpm, schedule=schedule,
                          ramp_time=args.ramp_time, revolutions=args.revolutions,
                          warmup_revolutions=args.warmup, samples_per_revolution=args.spr,
                          output=None if cap else args.output, velocities=args.velocities,
                          spins=args.spins, progress=not args.quiet, return_bed=True,
                          threads=args.threads)
        if cap:
            traj, final = _learn_until_known(args, scene, traj, final, cap)
    except SimulationError as exc:
        if exc.checkpoint is not None:
            ckpt = args.output.with_suffix(".checkpoint.h5")
            exc.checkpoint.write(ckpt)
            raise SimulationError(f"{exc} (last good state written to {ckpt})",
                                  checkpoint=exc.checkpoint) from None
        raise
    if args.final_bed is not None:
        final.write(args.final_bed)
    rate = traj.meta.get("particle_steps_per_second", float("nan"))
    speeds = (f"at {traj.rpm[0]:g} rpm" if schedule is None else
              f"along the schedule, {schedule.min():g}-{schedule.max():g} rpm")
    print(f"wrote {traj.n_samples} samples of {traj.n_particles} particles "
          f"({traj.n_revolutions:g} revolutions {speeds}, "
          f"{traj.times[-1]:.3f} s simulated, {rate / 1e6:.2f} M particle-steps/s) to "
          f"{args.output}")
    return 0


def _check_cdi_target(args, scene, schedule) -> int:
    """The cap on learning revolutions with --cdi-halfwidth (0 without it)."""
    from drumctl.markov.resampling import MAX_REVOLUTIONS, parse_cdi_target

    if args.cdi_halfwidth is None:
        if args.max_revolutions is not None:
            raise ValidationError("--max-revolutions caps learning towards --cdi-halfwidth: "
                                  "give --cdi-halfwidth too")
        return 0
    if schedule is not None:
        raise ValidationError("--cdi-halfwidth learns at one speed: leave out --schedule")
    try:
        parse_cdi_target(args.cdi_halfwidth)
    except ValidationError as exc:
        raise ValidationError(str(exc).replace("cdi target =", "--cdi-halfwidth")) from None
    if args.segment < 1:
        raise ValidationError(f"--segment = {args.segment} is not allowed: it must be >= 1")
    first = scene.run.revolutions if args.revolutions is None else args.revolutions
    cap = MAX_REVOLUTIONS if args.max_revolutions is None else args.max_revolutions
    if cap < first:
        raise ValidationError(f"--max-revolutions = {cap} is not allowed: it must be >= the "
                              f"{first} learning revolutions (--revolutions) run first")
    return cap


def _learn_until_known(args, scene, traj, bed, cap: int):
    """More learning revolutions, ``--segment`` at a time, until the headline CDI meets the
    target or ``cap`` revolutions are learnt; writes the joined trajectory to ``--output``."""
    from drumctl.cells import CellGrid
    from drumctl.dem import run
    from drumctl.markov import estimate_from_trajectory
    from drumctl.markov.resampling import (
        cdi_target_met,
        describe_cdi_target,
        parse_cdi_target,
    )
    from drumctl.trajectory import join

    target = parse_cdi_target(args.cdi_halfwidth)
    grid = CellGrid.paper(scene.drum.diameter)
    pieces = [traj]
    while True:
        whole = join(pieces)
        est = estimate_from_trajectory(whole, grid, drop_outside=True).cdi_estimate()
        learnt = round(whole.n_revolutions)
        met = cdi_target_met(est.halfwidth, est.value, target)
        if met or learnt >= cap:
            break
        more = min(args.segment, cap - learnt)
        print(f"CDI {est.value:.3f} +- {est.halfwidth:.3f} after {learnt} revolutions: "
              f"{more} more")
        piece, bed = run(scene, bed=bed, rpm=args.rpm, warmup_revolutions=0, revolutions=more,
                         samples_per_revolution=args.spr, velocities=args.velocities,
                         spins=args.spins, progress=not args.quiet, return_bed=True,
                         threads=args.threads)
        pieces.append(piece)
    whole.write(args.output)
    want = describe_cdi_target(target)
    if met:
        print(f"CDI {est.value:.3f} +- {est.halfwidth:.3f} after {learnt} learning revolutions "
              f"(target {want} met)")
    else:
        print(f"warning: the CDI is {est.value:.3f} +- {est.halfwidth:.3f} after the cap of "
              f"{learnt} learning revolutions; the target was {want}")
    return whole, bed


def read_schedule(text: str):
    """Speeds per revolution from ``RPMxREVOLUTIONS`` items or a CSV file with an ``rpm`` column.

    Parameters
    ----------
    text : str
        ``"40x6,150x6"`` or the path of a CSV (one row per revolution, as ``drumctl schedule``
        writes it).

    Raises
    ------
    ValidationError
        If the file has no ``rpm`` column or no rows, or the items are malformed.
    """
    import numpy as np

    from drumctl.units import parse_schedule

    path = Path(text)
    if not path.suffix.lower() == ".csv":
        return parse_schedule(text)
    if not path.is_file():
        raise ValidationError(f"--schedule = {text!r}: no such file")
    rows = [line.split(",") for line in path.read_text().splitlines() if line.strip()]
    header = [h.strip() for h in rows[0]] if rows else []
    if "rpm" not in header or len(rows) < 2:
        raise ValidationError(f"--schedule = {text!r}: a CSV with an 'rpm' column and one row "
                              f"per revolution is required (header: {','.join(header)!r})")
    col = header.index("rpm")
    try:
        rpm = np.array([float(r[col]) for r in rows[1:]])
    except (ValueError, IndexError):
        raise ValidationError(f"--schedule = {text!r}: the 'rpm' column holds a value that is "
                              "not a number") from None
    if not np.all(np.isfinite(rpm) & (rpm > 0)):
        raise ValidationError(f"--schedule = {text!r}: every rpm must be a finite number > 0")
    return rpm
