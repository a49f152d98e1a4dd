"""``drumctl quickstart [SCENE.toml]``: the whole pipeline on the paper drum or on your own
scene, with a report."""

from __future__ import annotations

import shlex
from pathlib import Path

from drumctl.commands import check_speeds, prepare_folder
from drumctl.errors import ValidationError


def register(sub) -> None:
    from drumctl.quickstart import QUICK_SPEEDS

    p = sub.add_parser(
        "quickstart", help="run the whole pipeline on the paper drum (or SCENE.toml) and write "
                           "a report",
        description="Settle the drum, run a short DEM sweep at six speeds (rolling to "
                    "centrifuging), identify P per speed, analyse it (modes, the CDI with its "
                    "interval, u1), show the bed in each observed regime, build the "
                    "speed-scheduled surrogate, design one speed schedule, and write report.md "
                    "with its figures. Re-running resumes.")
    p.add_argument("scene", metavar="SCENE.toml", type=Path, nargs="?",
                   help="your own drum (see 'drumctl scene new'); its [run] settings are used "
                        "as given and the default speeds are the paper drum's carried over at "
                        "equal Froude number (default: the built-in paper drum, short runs)")
    p.add_argument("-o", "--output", type=Path, default=Path("drumctl-quickstart"),
                   metavar="DIR", help="output folder (default: ./drumctl-quickstart/)")
    p.add_argument("--full", action="store_true",
                   help="paper drum at full quality: its 2 warm-up + 20 learning revolutions "
                        "per speed (about 3x longer); not with SCENE.toml, whose [run] "
                        "settings already say how long to run")
    p.add_argument("--rpm-list", metavar="R1,R2,...",
                   help="speeds, rpm (default: "
                        f"{','.join(f'{r:g}' for r in QUICK_SPEEDS)} on the paper drum)")
    p.add_argument("--workers", type=int, help="parallel DEM jobs (default: one per core)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_quickstart)


def _quickstart(args) -> int:
    from drumctl.quickstart import quick_speeds, quickstart
    from drumctl.scene import Scene
    from drumctl.sweep import parse_rpm_list

    if args.workers is not None and args.workers < 1:
        raise ValidationError(f"--workers = {args.workers} is not allowed: it must be >= 1")
    scene = None
    if args.scene is not None:
        if args.full:
            raise ValidationError(f"--full is for the built-in paper drum; {args.scene} runs "
                                  "with its own [run] settings (raise run.revolutions there "
                                  "for longer runs)")
        scene = Scene.from_toml(args.scene)
    speeds = parse_rpm_list(args.rpm_list) if args.rpm_list else None
    drum = Scene.paper() if scene is None else scene
    check_speeds(drum, speeds or quick_speeds(drum), "--rpm-list")
    prepare_folder(args.output, "-o")
    command = ["drumctl", "quickstart"] + ([str(args.scene)] if scene is not None else [])
    command += ["--full"] if args.full else []
    command += ["--rpm-list", ",".join(f"{r:g}" for r in speeds)] if args.rpm_list else []
    report = quickstart(args.output, full=args.full, speeds=speeds, scene=scene,
                        workers=args.workers, progress=not args.no_progress,
                        command=shlex.join(command))
    print(f"\nopen {report}")
    return 0
