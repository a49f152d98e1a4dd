"""``drumctl schedule``: design a drum-speed schedule on a surrogate and write it out."""

from __future__ import annotations

from pathlib import Path

from drumctl.commands import add_force, flag_names, prepare_outputs
from drumctl.errors import ScheduleInfeasibleError, ValidationError


def register(sub) -> None:
    p = sub.add_parser(
        "schedule", help="design a speed schedule that steers the bed to a target",
        description="Design drum speeds, one per revolution, that move the bed from its "
                    "steady state at --from-rpm to a target regime, distribution or mixed "
                    "state within the ramp limit and speed bounds, on a speed-scheduled "
                    "surrogate. Writes schedule.csv, predicted.h5 and schedule.png to -o DIR "
                    "(for an unreachable target: the closest schedule as closest_*, exit 1).")
    p.add_argument("surrogate", metavar="SURROGATE.h5", type=Path)
    p.add_argument("--from-rpm", type=float, required=True, help="current drum speed, rpm")
    tg = p.add_mutually_exclusive_group(required=True)
    tg.add_argument("--to-regime", metavar="NAME",
                    help="rolling, cascading, cataracting or centrifuging")
    tg.add_argument("--to-distribution", metavar="FILE", type=Path,
                    help="target distribution: a text file with one fraction per cell")
    tg.add_argument("--mix", metavar="REGION",
                    help="mix a tagged subset: left-half, right-half, top, bottom (of the bed "
                         "at --from-rpm)")
    p.add_argument("--calibration", metavar="SWEEP.csv", type=Path, default=None,
                   help="label regimes with a classifier calibrated on a sweep: CSV with "
                        "columns rpm,cdi,label (default: the regime observed in the bed at "
                        "the nearest identified speed)")
    p.add_argument("--horizon", type=int, required=True, help="revolutions to plan")
    p.add_argument("--max-ramp", type=float, default=None,
                   help="largest speed change per revolution, rpm (default: none)")
    p.add_argument("--rpm-min", type=float, default=None)
    p.add_argument("--rpm-max", type=float, default=None)
    p.add_argument("--dwell", type=int, default=1, help="minimum revolutions per speed")
    p.add_argument("--avoid-regime", metavar="NAME", action="append", default=[],
                   help="a regime no revolution may be in, e.g. centrifuging on the way to "
                        "cataracting (repeatable): the speeds stay where the surrogate's "
                        "identified speeds are labelled otherwise")
    p.add_argument("--method", choices=("scp", "milp"), default="scp",
                   help="scp: continuous speeds (local); milp: exact over identified speeds")
    p.add_argument("--norm", choices=("sq", "l1"), default="sq")
    p.add_argument("--lam", type=float, default=None, help="speed-change penalty")
    p.add_argument("--tolerance", type=float, default=0.05,
                   help="total-variation distance that counts as reached (default 0.05)")
    p.add_argument("-o", "--out", type=Path, default=Path("."),
                   help="output folder (default: the current one)")
    p.add_argument("--no-plot", action="store_true")
    add_force(p)
    p.set_defaults(func=_run)


_FLAGS = {"from_rpm": "--from-rpm", "horizon": "--horizon", "max_ramp": "--max-ramp",
          "dwell": "--dwell", "lam": "--lam", "tolerance": "--tolerance", "norm": "--norm",
          "target": "--to-distribution", "cells": "--mix", "regime": "--to-regime",
          "name": "--to-regime", "bounds": "--rpm-min/--rpm-max", "avoid": "--avoid-regime"}


def _run(args) -> int:
    import numpy as np

    from drumctl import schedule as sch
    from drumctl.regions import tag
    from drumctl.surrogate import SpeedScheduledModel

    model = SpeedScheduledModel.read(args.surrogate)
    lo, hi = model.rpm_range
    if not lo <= args.from_rpm <= hi:
        raise ValidationError(f"--from-rpm {args.from_rpm:g} lies outside the speeds the "
                              f"surrogate was identified at, [{lo:g}, {hi:g}] rpm: its steady "
                              "bed there is unknown")
    S0 = None
    with flag_names(**_FLAGS):
        if args.to_regime is not None:
            clf = None if args.calibration is None else _classifier(args.calibration, model)
            target = sch.regime_target(model, args.to_regime, tolerance=args.tolerance,
                                       classifier=clf)
        elif args.to_distribution is not None:
            try:
                S = np.loadtxt(args.to_distribution, delimiter=None, ndmin=1)
            except (OSError, ValueError) as exc:
                raise ValidationError(f"--to-distribution {args.to_distribution}: cannot read "
                                      f"one number per cell ({exc})") from None
            target = sch.distribution_target(model, S.ravel(), tolerance=args.tolerance)
        else:
            target = sch.mixing_target(model, tolerance=args.tolerance)
            S0 = tag(model, args.mix, rpm=args.from_rpm)
        bounds = None
        if args.rpm_min is not None or args.rpm_max is not None:
            bounds = (lo if args.rpm_min is None else args.rpm_min,
                      hi if args.rpm_max is None else args.rpm_max)
        problem = sch.make_problem(model, target, from_rpm=args.from_rpm,
                                   horizon=args.horizon, max_ramp=args.max_ramp, S0=S0,
                                   bounds=bounds, dwell=args.dwell, lam=args.lam,
                                   norm=args.norm, avoid=tuple(args.avoid_regime))
    names = ("schedule.csv", "predicted.h5") + (() if args.no_plot else ("schedule.png",))
    prepare_outputs([("-o", args.out / f"{prefix}{name}") for prefix in ("", "closest_")
                     for name in names], args.force)
    try:
        result = sch.solve_problem(problem, args.method)
    except ScheduleInfeasibleError as exc:
        if exc.closest is not None:
            _write(exc.closest, args.out, "closest_", not args.no_plot)
        raise
    _write(result, args.out, "", not args.no_plot)
    print(result.summary())
    if model.steps is not None:
        from drumctl.commands.surrogate import say_far_records

        say_far_records(model, result.rpm, clamp=True, previous_rpm=args.from_rpm)
    print(f"wrote {args.out / 'schedule.csv'}, {args.out / 'predicted.h5'}"
          + ("" if args.no_plot else f", {args.out / 'schedule.png'}"))
    return 0


def _classifier(path: Path, model):
    from drumctl.regimes import RegimeClassifier

    try:
        lines = [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]
    except OSError as exc:
        raise ValidationError(f"--calibration {path}: cannot read it ({exc})") from None
    if lines and lines[0].lower().replace(" ", "").startswith("rpm,cdi,label"):
        lines = lines[1:]
    sweep = []
    for i, ln in enumerate(lines, 1):
        parts = [x.strip() for x in ln.split(",")]
        try:
            sweep.append((float(parts[0]), float(parts[1]), parts[2]))
        except (IndexError, ValueError):
            raise ValidationError(f"--calibration {path}: data line {i} {ln!r} is not "
                                  "'rpm,cdi,label'") from None
    return RegimeClassifier.calibrate(sweep, scene=model.scene)


def _write(result, out: Path, prefix: str, plot: bool) -> None:
    result.write_csv(out / f"{prefix}schedule.csv")
    result.write_h5(out / f"{prefix}predicted.h5")
    if plot:
        from drumctl import plots

        fig, axes = plots.new_figure(2, 1, sharex=True, figsize=(6.5, 5.0))
        result.plot(axes)
        plots.save(fig, out / f"{prefix}schedule.png", dpi=120)
