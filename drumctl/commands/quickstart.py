"""``drumctl quickstart``: the whole pipeline on the built-in paper drum, with a report."""

from __future__ import annotations

from pathlib import Path

from drumctl.commands import check_speeds, prepare_folder
from drumctl.errors import ValidationError


def register(sub) -> None:
    p = sub.add_parser(
        "quickstart", help="run the whole pipeline on the paper drum and write a report",
        description="Settle the paper's drum, run a short DEM sweep at six speeds (rolling to "
                    "centrifuging), identify P per speed, analyse it (modes, CDI with credible "
                    "intervals, u1), build the speed-scheduled surrogate, design one speed "
                    "schedule, and write report.md with its figures. Re-running resumes "
                    "(finished speeds are kept; the report and figures are written again).")
    p.add_argument("-o", "--output", type=Path, default=Path("drumctl-quickstart"),
                   metavar="DIR", help="output folder (default: ./drumctl-quickstart/)")
    p.add_argument("--full", action="store_true",
                   help="full quality: the scene's 2 warm-up + 20 learning revolutions per "
                        "speed (about 3x longer)")
    p.add_argument("--rpm-list", metavar="R1,R2,...",
                   help="speeds, rpm (default: 40,100,150,190,210,250)")
    p.add_argument("--workers", type=int, help="parallel DEM jobs (default: one per core)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_quickstart)


def _quickstart(args) -> int:
    from drumctl.quickstart import QUICK_SPEEDS, quickstart
    from drumctl.scene import Scene
    from drumctl.sweep import parse_rpm_list

    if args.workers is not None and args.workers < 1:
        raise ValidationError(f"--workers = {args.workers} is not allowed: it must be >= 1")
    speeds = parse_rpm_list(args.rpm_list) if args.rpm_list else QUICK_SPEEDS
    check_speeds(Scene.paper(), speeds, "--rpm-list")
    prepare_folder(args.output, "-o")
    report = quickstart(args.output, full=args.full, speeds=speeds, workers=args.workers,
                        progress=not args.no_progress)
    print(f"\nopen {report}")
    return 0
