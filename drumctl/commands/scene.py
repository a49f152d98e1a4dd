"""``drumctl scene new|show``: write and inspect scene files."""

from __future__ import annotations

from pathlib import Path

from drumctl.commands import add_force, prepare_outputs
from drumctl.scene import Scene


def register(sub) -> None:
    p = sub.add_parser("scene", help="write or show a scene (drum, particles, material, run)",
                       description="Write the built-in default scene (the paper's drum) to a "
                                   "TOML file, or show a scene with its derived numbers.")
    scene_sub = p.add_subparsers(dest="scene_command", metavar="ACTION", required=True)

    new = scene_sub.add_parser("new", help="write the full default scene to FILE.toml")
    new.add_argument("file", metavar="FILE.toml", type=Path)
    add_force(new)
    new.set_defaults(func=_new)

    show = scene_sub.add_parser("show", help="print a scene and its derived numbers")
    show.add_argument("file", metavar="FILE.toml", type=Path, nargs="?",
                      help="scene file (default: the built-in paper drum)")
    show.set_defaults(func=_show)


def _new(args) -> int:
    prepare_outputs([("FILE.toml", args.file)], args.force)
    Scene.paper().write_toml(args.file)
    print(f"wrote the default scene (the paper's drum) to {args.file}")
    return 0


def _show(args) -> int:
    scene = Scene.paper() if args.file is None else Scene.from_toml(args.file)
    title = "built-in paper drum" if args.file is None else str(args.file)
    print(f"scene: {title}\n")
    print(scene.table())
    return 0
