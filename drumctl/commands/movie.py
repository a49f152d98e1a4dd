"""``drumctl movie RUN.h5 -o bed.gif``: the particle bed of a run, animated."""

from __future__ import annotations

from pathlib import Path

from drumctl.errors import ValidationError


def register(sub) -> None:
    p = sub.add_parser(
        "movie", help="animate the particle bed of a trajectory (GIF, or MP4 with ffmpeg)",
        description="Draw the drum cross-section of every chosen sample, particles as circles "
                    "to scale over the faint cell grid, with time, drum angle and rpm in the "
                    "title, and write the frames as a GIF (Pillow) or, where ffmpeg is "
                    "installed, an MP4.")
    p.add_argument("trajectory", metavar="RUN.h5", type=Path,
                   help="trajectory written by drumctl simulate (or a sweep segment)")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="bed.gif|bed.mp4",
                   help="movie file; the suffix picks the format")
    p.add_argument("--colour", "--color", dest="colour", choices=("speed", "tag", "cell"),
                   help="colour particles by speed (needs a run recorded with --velocities), "
                        "by a set tagged at the first frame (see --tag) or by cell (default: "
                        "speed when the run stored velocities, else cell)")
    p.add_argument("--tag", default="left-half", metavar="REGION|C1,C2,...",
                   help="the tagged set for --colour tag: left-half, right-half, top, bottom "
                        "(halves of the bed about its centre of mass) or cell indices "
                        "(default: left-half)")
    p.add_argument("--samples", metavar="START:STOP[:STEP]",
                   help="which samples become frames, a Python slice (e.g. --samples=-40: "
                        "for the last 40; default: all)")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second (default: 10)")
    p.add_argument("--dpi", type=float, default=80.0, help="frame resolution (default: 80)")
    p.add_argument("--size", type=float, default=4.0,
                   help="frame width in inches (default: 4)")
    p.add_argument("--vmax", type=float, default=None,
                   help="top of the speed colour scale, m/s (default: the drum wall speed)")
    p.add_argument("--grid", default="paper",
                   help="cell grid: paper, square:NX[xNY] or polar:RxS (default: paper)")
    p.add_argument("--diameter", type=float, default=None,
                   help="drum diameter in m (default: from the trajectory's scene)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_movie)


def _tag(text: str):
    from drumctl.movie import TAG_REGIONS

    if text in TAG_REGIONS:
        return text
    try:
        return [int(c) for c in text.split(",")]
    except ValueError:
        raise ValidationError(f"--tag {text!r} is not understood: use one of "
                              f"{', '.join(TAG_REGIONS)} or cell indices such as 3,4,12"
                              ) from None


def _movie(args) -> int:
    from drumctl.cells import CellGrid
    from drumctl.movie import movie
    from drumctl.trajectory import Trajectory, parse_sample_slice

    samples = slice(None) if args.samples is None else parse_sample_slice(args.samples)
    tag = _tag(args.tag)
    for flag in ("fps", "dpi", "size"):
        if not getattr(args, flag) > 0:
            raise ValidationError(f"--{flag} = {getattr(args, flag)} is not allowed: it must "
                                  "be > 0")
    traj = Trajectory.read(args.trajectory)
    try:
        grid = CellGrid.for_trajectory(traj, args.grid, args.diameter)
        out = movie(traj, args.output, samples=samples, colour=args.colour, grid=grid, tag=tag,
                    fps=args.fps, dpi=args.dpi, size=args.size, vmax=args.vmax,
                    progress=not args.quiet)
    except ValidationError as exc:
        raise ValidationError(f"{args.trajectory}: {exc}") from None
    why = " (the run stored no velocities)" if args.colour is None and out.colour == "cell" \
        else ""
    print(f"wrote {out.frames} frames of {traj.n_particles} particles, coloured by "
          f"{out.colour}{why}, to {out.path}")
    return 0
