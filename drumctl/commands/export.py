"""``drumctl export liggghts``: the same scene as a LIGGGHTS 3.8 case (deck + STL drum);
``drumctl export vtk``: a run as a ParaView time series."""

from __future__ import annotations

from pathlib import Path

from drumctl.commands import add_force, check_speeds, prepare_outputs
from drumctl.scene import Scene


def register(sub) -> None:
    p = sub.add_parser("export", help="export a scene to LIGGGHTS 3.8 or a run to ParaView",
                       description="Write a scene as a case for another DEM code, to compare "
                                   "drumctl's DEM with it on the same drum, or a trajectory as "
                                   "VTK files for ParaView.")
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
    _register_vtk(ex)


def _register_vtk(ex) -> None:
    vtk = ex.add_parser(
        "vtk", help="a trajectory as a ParaView time series (.vtp per sample + .pvd)",
        description="Write one VTK XML PolyData file per sample (a point per particle with "
                    "radius, id, cell and, when stored, velocity, speed and spin), a .pvd "
                    "collection with the sample times, the drum outline (drum.vtp) and the "
                    "cell grid (cells.vtp). In ParaView: open the .pvd, apply Glyph (sphere, "
                    "scale array radius, factor 2), colour by speed or cell.")
    vtk.add_argument("trajectory", metavar="RUN.h5", type=Path,
                     help="trajectory written by drumctl simulate (or a sweep segment)")
    vtk.add_argument("-o", "--output", type=Path, required=True, metavar="DIR")
    vtk.add_argument("--samples", metavar="START:STOP[:STEP]",
                     help="which samples, a Python slice (e.g. --samples=-20: for the last "
                          "20, --samples ::2 for every other; default: all)")
    vtk.add_argument("--fields", metavar="F1,F2",
                     help="optional point arrays among velocity, speed, spin (default: all "
                          "the run stored); asking for one it did not store is an error")
    vtk.add_argument("--grid", default="paper",
                     help="cell grid: paper, square:NX[xNY] or polar:RxS (default: paper)")
    vtk.add_argument("--diameter", type=float, default=None,
                     help="drum diameter in m (default: from the trajectory's scene)")
    vtk.add_argument("--no-outline", dest="outline", action="store_false",
                     help="do not write drum.vtp")
    vtk.add_argument("--no-cells", dest="cells", action="store_false",
                     help="do not write cells.vtp")
    vtk.add_argument("--ascii", action="store_true",
                     help="arrays as text instead of base64 (larger, readable)")
    vtk.add_argument("--quiet", action="store_true", help="no progress bar")
    vtk.set_defaults(func=_vtk)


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


def _vtk(args) -> int:
    from drumctl.cells import CellGrid
    from drumctl.errors import ValidationError
    from drumctl.trajectory import Trajectory, parse_sample_slice
    from drumctl.vtk import export_vtk

    samples = slice(None) if args.samples is None else parse_sample_slice(args.samples)
    traj = Trajectory.read(args.trajectory)
    try:
        grid = CellGrid.for_trajectory(traj, args.grid, args.diameter)
        info = export_vtk(traj, args.output, grid=grid, samples=samples, fields=args.fields,
                          outline=args.outline, cells=args.cells,
                          encoding="ascii" if args.ascii else "binary",
                          progress=not args.quiet)
    except ValidationError as exc:
        raise ValidationError(f"{args.trajectory}: {exc}") from None
    print(f"wrote {len(info.samples)} samples of {traj.n_particles} particles to "
          f"{args.output}: open {info.collection} in ParaView")
    return 0
