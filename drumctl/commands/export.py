"""``drumctl export liggghts``: the same scene as a LIGGGHTS 3.8 case (deck + STL drum)."""

from __future__ import annotations

from pathlib import Path

from drumctl.commands import add_force, check_speeds, prepare_outputs
from drumctl.scene import Scene


def register(sub) -> None:
    p = sub.add_parser("export", help="export a scene to another DEM code (LIGGGHTS 3.8)",
                       description="Write a scene as a case for another DEM code, to compare "
                                   "drumctl's DEM with it on the same drum.")
    ex = p.add_subparsers(dest="export_target", metavar="TARGET", required=True)
    lig = ex.add_parser("liggghts", help="LIGGGHTS 3.8 deck in.drum + drum.stl, caps.stl",
                        description="Write in.drum, drum.stl (the cylinder) and caps.stl (the "
                                    "end walls, a material of their own so that "
                                    "drum.end_wall_friction carries over). The drum is a "
                                    "rotating mesh with end walls (LIGGGHTS mesh walls cannot "
                                    "cross a periodic boundary). Run it with 'liggghts -in "
                                    "in.drum'; read its dump with "
                                    "drumctl.trajectory.read_liggghts_dump (the first "
                                    "warmup_revolutions x samples_per_revolution frames are "
                                    "warm-up).")
    lig.add_argument("scene", metavar="SCENE.toml", type=Path, nargs="?",
                     help="scene file (default: the built-in paper drum)")
    lig.add_argument("-o", "--output", type=Path, required=True, metavar="DIR")
    lig.add_argument("--rpm", type=float, help="drum speed (default: the scene's run.rpm)")
    lig.add_argument("--segments", type=int, default=96,
                     help="facets around the drum circumference (default: 96)")
    add_force(lig)
    lig.set_defaults(func=_liggghts)


def _liggghts(args) -> int:
    from drumctl.errors import ValidationError
    from drumctl.export import CASE_FILES, export_liggghts

    scene = Scene.paper() if args.scene is None else Scene.from_toml(args.scene)
    if args.rpm is not None:
        check_speeds(scene, [args.rpm], "--rpm")
        scene = scene.updated(run={"rpm": args.rpm})
    if args.segments < 12:
        raise ValidationError(f"--segments {args.segments}: use at least 12 facets")
    prepare_outputs([("-o", args.output / name) for name in CASE_FILES], args.force)
    if scene.drum.axial == "periodic":
        print("note: the scene has a periodic axis; the LIGGGHTS case has end walls turning "
              "with the drum (compare with axial = \"walls\" in drumctl)")
    info = export_liggghts(scene, args.output, segments=args.segments)
    print(f"wrote {info['deck']}, {info['mesh']} and {info['caps']}: dump every "
          f"{info['dump_every']} steps ({info['samples_per_revolution']} per revolution)")
    print(f"run: cd {args.output} && liggghts -in in.drum")
    return 0
