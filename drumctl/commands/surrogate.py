"""``drumctl surrogate build|simulate|info``: the speed-scheduled surrogate on the command line."""

from __future__ import annotations

from pathlib import Path

from drumctl.commands import add_force, flag_names, prepare_outputs


def register(sub) -> None:
    p = sub.add_parser("surrogate", help="build and run the speed-scheduled surrogate "
                                         "S(k+1) = P(w_k) S(k)",
                       description="Combine transition models identified at several drum speeds "
                                   "into one speed-scheduled model, and predict the bed (or a "
                                   "tagged subset) under a speed schedule.")
    ss = p.add_subparsers(dest="surrogate_command", metavar="ACTION", required=True)

    b = ss.add_parser("build", help="build surrogate.h5 from a sweep folder or from "
                                    "transition-model files",
                      description="Build the surrogate from a sweep folder (its models, "
                                  "start-up runs and step runs, found by name) or from "
                                  "transition-model files and the runs given with --startup, "
                                  "--steps and --transient.")
    b.add_argument("models", metavar="SWEEP_DIR | MODEL.h5", type=Path, nargs="+",
                   help="a sweep folder (drumctl sweep --out), or transition models (from "
                        "drumctl identify or drumctl sweep), one per speed, same grid and lag")
    b.add_argument("-o", "--output", metavar="SURROGATE.h5", type=Path, required=True)
    b.add_argument("--method", default="linear",
                   help="default interpolation: linear, count-weighted, nearest, pchip, cubic")
    b.add_argument("--transient", metavar="TRAJ.h5", type=Path, nargs="*", default=[],
                   help="scheduled DEM runs whose transitions are pooled by the speed of the "
                        "revolution in which they start and added to the steady-state counts")
    b.add_argument("--startup", metavar="TRAJ.h5", type=Path, nargs="*", default=[],
                   help="DEM runs started from a settled bed (drumctl simulate --warmup 0): "
                        "their first revolution, pooled by speed, is the start-up operator "
                        "that 'simulate --from-rest' uses")
    b.add_argument("--steps", metavar="TRAJ.h5", type=Path, nargs="*", default=[],
                   help="DEM runs of step changes between identified speeds (a sweep's "
                        "step_<a>to<b>rpm.h5): operators of the revolutions after a change of "
                        "speed")
    b.add_argument("--steady-only", action="store_true",
                   help="with a sweep folder: leave out its step runs (the steady operators "
                        "alone, e.g. as a baseline)")
    add_force(b)
    b.set_defaults(func=_build)

    s = ss.add_parser("simulate", help="predict the distribution over a speed schedule")
    s.add_argument("model", metavar="SURROGATE.h5", type=Path)
    s.add_argument("--schedule", required=True,
                   help="rpm per revolution as RPMxREVOLUTIONS items, e.g. '40x5,150x10,210x5'")
    s.add_argument("--tag", default=None,
                   help="follow a tagged subset: left-half, right-half, top, bottom (halves of the "
                        "steady bed at the first speed) or cell indices '3,4,17'; default: the "
                        "whole bed, starting from its steady state at the first speed")
    s.add_argument("--method", default=None, help="interpolation rule (default: the model's)")
    s.add_argument("--clamp", action="store_true",
                   help="use the end matrices for speeds outside the identified range")
    s.add_argument("--from-rest", action="store_true",
                   help="start from the settled bed at rest (needs a surrogate built with "
                        "--startup): the first revolution uses the start-up operator")
    s.add_argument("--step-rule", choices=("path", "nearest-bed"), default="nearest-bed",
                   help="how recorded step operators are chosen: nearest-bed (default; the "
                        "recorded revolution whose starting bed is nearest the predicted one) "
                        "or path (the recorded step of the schedule's path, with its memory "
                        "rules); see drumctl.step_response")
    s.add_argument("--bed-records", metavar="N", type=int, default=None,
                   help="nearest-bed rule: blend the N recorded revolutions whose beds are "
                        "nearest the predicted one, inversely to their distances (default: "
                        "drumctl.surrogate.BED_RECORDS)")
    s.add_argument("-o", "--output", metavar="OUT.csv", type=Path,
                   help="write revolution, rpm, tagged fraction, TV distance and every cell")
    s.add_argument("--plot", metavar="OUT.png", type=Path, help="plot the prediction")
    add_force(s)
    s.set_defaults(func=_simulate)

    i = ss.add_parser("info", help="show the identified speeds and CDI per speed")
    i.add_argument("model", metavar="SURROGATE.h5", type=Path)
    i.set_defaults(func=_info)


def _build(args) -> int:
    import numpy as np

    from drumctl import markov
    from drumctl.errors import ValidationError
    from drumctl.surrogate import SpeedScheduledModel
    from drumctl.trajectory import Trajectory

    prepare_outputs([("-o", args.output)], args.force)
    model_paths, steps, chains = list(args.models), list(args.steps), []
    if any(p.is_dir() for p in model_paths):
        if len(model_paths) != 1:
            raise ValidationError("give one sweep folder or model files, not both: "
                                  f"{' '.join(str(p) for p in model_paths)}")
        from drumctl.sweep import sweep_files

        found = sweep_files(model_paths[0])
        model_paths = found.models
        args.startup = list(args.startup) + found.startup
        if not args.steady_only:
            steps += [p for p, _ in found.steps]
            chains = found.chains
        print(f"{args.models[0]}: {len(found.models)} speeds, {len(found.startup)} start-up "
              f"runs, {len(found.steps)} step runs, {len(found.chains)} chained step runs"
              + (" (left out: --steady-only)" if args.steady_only and found.steps else ""))
    elif args.steady_only:
        raise ValidationError("--steady-only goes with a sweep folder")
    with flag_names(method="--method"):
        model = SpeedScheduledModel.from_models(
            [markov.TransitionModel.read(p) for p in model_paths], method=args.method)
    print(model)
    if args.transient:
        if model.grid is None:
            raise ValidationError("--transient needs models that carry their cell grid")
        extra = np.zeros_like(model.counts)
        for path in args.transient:
            try:
                counts, unmatched = markov.pool_transients([Trajectory.read(path)], model.grid,
                                                           model.rpms, model.lag_revolutions)
            except ValidationError as exc:
                raise ValidationError(f"{path}: {exc}") from None
            extra += counts
            print(f"{path}: pooled {int(counts.sum())} transitions by start speed; "
                  f"{unmatched} started at speeds not identified and were left out")
        model = markov.with_transients(model, extra)
    if args.startup:
        model = _with_startup(model, args.startup)
    if steps:
        model = _with_steps(model, steps, chains)
    model.write(args.output)
    print(f"wrote {args.output}")
    return 0


def _with_startup(model, paths):
    from drumctl.markov import with_startup_runs
    from drumctl.trajectory import Trajectory

    model = with_startup_runs(model, [Trajectory.read(p) for p in paths])
    later = model.startup_later
    for q, (w, C) in enumerate(zip(model.startup.rpms, model.startup.counts)):
        more = 0 if later is None else int((later[q].sum(axis=(1, 2)) > 0).sum())
        print(f"start-up at {w:g} rpm: {int(C.sum())} transitions out of the bed at rest"
              + (f", {more} later revolutions recorded" if more else ""))
    return model


def _with_steps(model, paths, chains=()):
    from drumctl.errors import ValidationError
    from drumctl.markov import with_step_runs
    from drumctl.sweep import parse_step_name
    from drumctl.trajectory import Trajectory

    runs, froms = [], []
    for path in paths:
        traj = Trajectory.read(path)
        start = traj.meta.get("start_rpm")
        if start is None:  # runs recorded before drumctl stored it: the sweep's file name
            pair = parse_step_name(path.name)
            if pair is None:
                raise ValidationError(f"--steps {path}: the run does not record the speed it "
                                      "stepped from, and its name is not step_<a>to<b>rpm.h5")
            start = pair[0]
        runs.append(traj)
        froms.append(float(start))
    try:
        model = with_step_runs(model, runs, from_rpms=froms,
                               chain_runs=[Trajectory.read(p) for p, _ in chains],
                               chains=[c for _, c in chains])
    except ValidationError as exc:
        raise ValidationError(f"--steps: {exc}") from None
    print(model.steps.describe())
    return model


def _parse_tag(text: str):
    from drumctl.errors import ValidationError
    from drumctl.regions import TAG_REGIONS

    if text in TAG_REGIONS:
        return text
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValidationError(f"--tag {text!r} is not allowed: one of {TAG_REGIONS} or cell "
                              "indices like '3,4,17'") from None


def _simulate(args) -> int:
    from drumctl.errors import ValidationError
    from drumctl.surrogate import SpeedScheduledModel
    from drumctl.units import parse_schedule

    model = SpeedScheduledModel.read(args.model)
    with flag_names(schedule="--schedule"):
        sched = parse_schedule(args.schedule)
    if args.bed_records is not None and args.bed_records < 1:
        raise ValidationError(f"--bed-records {args.bed_records} is not allowed: it must be >= 1")
    if args.from_rest and model.startup is None:
        raise ValidationError(f"--from-rest: {args.model} has no start-up operator; build the "
                              "surrogate with --startup RUN.h5 (DEM runs started from a settled "
                              "bed, e.g. a sweep's startup_*rpm.h5)")
    prepare_outputs([("-o", args.output), ("--plot", args.plot)], args.force)
    with flag_names(rpm="--schedule speed", clamp="--clamp", method="--method", cells="--tag"):
        return _predict(args, model, sched)


def _predict(args, model, sched) -> int:
    import numpy as np

    from drumctl import regions
    from drumctl.errors import ValidationError
    from drumctl.schedule import steady_bed
    from drumctl.stochastic import tv_distance
    from drumctl.store import atomic_write_text

    w0 = float(sched[0])
    if args.from_rest:
        rest = model.rest_occupancy()
        region = np.ones(model.n_cells, bool)
        if args.tag is not None:  # the tagged part of the bed at rest
            region = regions.region(model, _parse_tag(args.tag), rpm=w0, bed=rest)
        S0 = rest * region
        if S0.sum() <= 0:
            raise ValidationError(f"--tag {args.tag!r} selects no particles of the bed at rest")
        S0 = S0 / S0.sum()
    elif args.tag is None:
        S0 = steady_bed(model, w0, args.method, clamp=args.clamp)
        region = np.ones(model.n_cells, bool)
    else:
        tag = _parse_tag(args.tag)
        if args.clamp:  # the tagged bed is the one at the nearest identified end
            lo, hi = model.rpm_range
            w0 = min(max(w0, lo), hi)
        region = regions.region(model, tag, rpm=w0, method=args.method)
        S0 = regions.tag(model, tag, rpm=w0, method=args.method)
    S = model.simulate(S0, sched, method=args.method, clamp=args.clamp,
                       from_rest=args.from_rest, step_rule=args.step_rule,
                       **({} if args.bed_records is None else {"bed_records": args.bed_records}))
    # Distance to the steady bed at the speed of each revolution (the bed observed there): how
    # far the prediction is from what a steady-state model would assume.
    speeds = np.append(sched, sched[-1])
    levels, which = np.unique(speeds, return_inverse=True)
    steady = np.stack([steady_bed(model, float(w), args.method, clamp=args.clamp)
                       for w in levels])[which]
    tv = tv_distance(S, steady)
    frac = S[:, region].sum(axis=1)
    rpm_col = np.append(sched, np.nan)
    print(f"{model}\nschedule: {sched.size} revolutions, {args.schedule}"
          + (", from the bed at rest" if args.from_rest else ""))
    if args.step_rule == "nearest-bed" and model.steps is not None:
        say_far_records(model, sched, clamp=args.clamp, from_rest=args.from_rest)
    else:
        _say_unrecorded_steps(model, sched)
    print(f"{'rev':>5} {'rpm':>8} {'in start cells':>15} {'TV to steady':>13}")
    step = max(1, len(S) // 25)
    for k in list(range(0, len(S), step)) + ([len(S) - 1] if (len(S) - 1) % step else []):
        rpm_txt = "-" if k == len(S) - 1 else f"{rpm_col[k]:.1f}"
        print(f"{k:>5} {rpm_txt:>8} {frac[k]:>15.4f} {tv[k]:>13.4f}")
    if args.output is not None:
        head = ["revolution", "rpm", "fraction_in_start_cells", "tv_to_steady"] + [
            f"cell_{i}" for i in range(model.n_cells)]
        lines = [",".join(head)]
        for k in range(len(S)):
            row = [str(k), "" if k == len(S) - 1 else repr(float(rpm_col[k])),
                   repr(float(frac[k])), repr(float(tv[k]))] + [repr(float(x)) for x in S[k]]
            lines.append(",".join(row))
        atomic_write_text(args.output, "\n".join(lines) + "\n")
        print(f"wrote {args.output}")
    if args.plot is not None:
        _plot(args, sched, frac, tv)
    return 0


def _say_unrecorded_steps(model, sched) -> None:
    """Print the changes of speed that take steady operators for want of a recorded step."""
    import numpy as np

    missing = model.unrecorded_steps(sched)
    if model.steps is None and missing:
        print("note: this surrogate has no step responses (build it from a sweep folder with "
              "step runs): steady operators after every change of speed")
        return
    for k, a, b, stand_in in missing:
        what = ("steady operators" if stand_in is None else
                f"the recorded step {stand_in[0]:g} -> {stand_in[1]:g} rpm stands in")
        before = model.rpms[np.argmin(np.abs(model.rpms - sched[k - 1]))] if k else None
        why = ("" if before is None or before == a else
               f"; the bed had not settled since it left {a:g} rpm")
        print(f"note: no step run {a:g} -> {b:g} rpm (revolution {k}{why}): {what}")


def say_far_records(model, sched, *, clamp: bool = False, from_rest: bool = False,
                    previous_rpm: float | None = None) -> None:
    """Print the revolutions whose nearest recorded bed (the nearest-bed rule) is not like the
    predicted bed: the surrogate has no record of a bed like it there."""
    from drumctl.step_response import SETTLED_TV

    for k, rpm, chosen in model.nearest_bed_records(sched, clamp=clamp, from_rest=from_rest,
                                                     previous_rpm=previous_rpm, bed_records=1):
        for b, _, record, tv in chosen:
            if tv > SETTLED_TV:
                print(f"note: revolution {k} at {rpm:g} rpm: no recorded bed at {b:g} rpm is "
                      f"within TV {SETTLED_TV:g} of the predicted one; the nearest ({record}, "
                      f"TV {tv:.3f}) is used")


def _plot(args, sched, frac, tv) -> None:
    from drumctl import plots

    fig, axes = plots.new_figure(2, 1, sharex=True, figsize=(7, 5))
    plots.prediction(sched, frac, tv, axes, title=f"surrogate prediction: {args.schedule}"
                     + (f", tag {args.tag}" if args.tag else ""))
    plots.save(fig, args.plot, dpi=120, tight=False)
    print(f"wrote {args.plot}")


def _info(args) -> int:
    from drumctl import analysis
    from drumctl.surrogate import SpeedScheduledModel

    model = SpeedScheduledModel.read(args.model)
    print(model)
    print(f"{'rpm':>8} {'visited cells':>14} {'transitions':>12} {'CDI':>8}")
    for q, w in enumerate(model.rpms):
        n_tr = "-" if model.counts is None else f"{int(model.counts[q].sum())}"
        print(f"{w:>8.1f} {int(model.visited[q].sum()):>14} {n_tr:>12} "
              f"{analysis.cdi(model.P_stack[q]):>8.3f}")
    if model.startup is not None:
        revs = 1 if model.startup_later is None else 1 + model.startup_later.shape[1]
        print("start-up operator at " + ", ".join(f"{w:g}" for w in model.startup.rpms)
              + f" rpm ({revs} revolution{'s' if revs > 1 else ''} out of the bed at rest "
              "recorded)")
    print(model.steps.describe() if model.steps is not None else "no step responses")
    return 0
