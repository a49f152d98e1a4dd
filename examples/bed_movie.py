"""Watch the bed: a GIF of a short run and the same run as ParaView files.

Run: ``python examples/bed_movie.py [OUT_DIR]``. Writes ``bed.gif`` (particles coloured by
speed), ``mixing.gif`` (the left half of the bed tagged at the first frame) and ``vtk/bed.pvd``
with one ``.vtp`` file per sample into OUT_DIR (default: example-out/).
"""

import sys
from pathlib import Path

import drumctl
from drumctl import dem
from drumctl.movie import movie
from drumctl.vtk import export_vtk

out = Path(sys.argv[1] if len(sys.argv) > 1 else "example-out")

scene = drumctl.Scene.from_dict({
    "drum": {"diameter": 0.04, "length": 0.008},
    "particles": {"count": 150, "diameter": 0.002},
    "material": {"youngs_modulus": 1e6},
    "run": {"rpm": 120.0, "settle_time": 0.3, "warmup_revolutions": 1, "revolutions": 1,
            "samples_per_revolution": 12},
})
traj = dem.run(scene, velocities=True, progress=False)

print(movie(traj, out / "bed.gif", colour="speed", fps=6, dpi=60))
print(movie(traj, out / "mixing.gif", colour="tag", tag="left-half", fps=6, dpi=60))
print(export_vtk(traj, out / "vtk"))  # in ParaView: open vtk/bed.pvd, Glyph by radius
