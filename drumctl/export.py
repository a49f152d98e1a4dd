"""Export a Scene to a LIGGGHTS 3.8 case: input deck plus STL meshes of the drum.

The case is the peer against which drumctl's DEM is compared (speed, angle of repose, P, CDI).
LIGGGHTS has no analytic rotating cylinder, so the drum is a triangle mesh (``fix mesh/surface``)
turned by ``fix move/mesh rotate``; mesh walls cannot cross a periodic boundary, so the exported
drum always has flat end walls turning with it (the scene's ``axial = "walls"`` case, the
default). The cylinder and the end walls are two meshes of two wall types, so that the end walls
carry ``drum.end_wall_friction``. Contacts
use the same law as drumctl: Hertz with restitution damping, Mindlin tangential history, and
constant-torque rolling resistance (``rolling_friction cdt``).

The deck settles the bed, then rotates for warm-up plus learning revolutions and dumps
``id type x y z vx vy vz radius`` every ``1/samples_per_revolution`` revolution, which
:func:`drumctl.trajectory.read_liggghts_dump` reads back (``axis="z"``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from drumctl.scene import GRAVITY, Scene
from drumctl.store import atomic_write_text, ensure_folder


def drum_mesh(radius: float, length: float, segments: int = 96, *, cylinder: bool = True,
              end_walls: bool = True):
    """Triangles of a cylinder about the z axis from z = 0 to ``length``.

    ``cylinder`` and ``end_walls`` choose the parts: both give a closed drum; the deck uses
    them as two meshes so that the end walls can have a friction of their own.

    Parameters
    ----------
    radius : float
        Drum radius, m.
    length : float
        Drum length, m.
    segments : int
        Facets around the circumference.
    cylinder, end_walls : bool
        Which parts to mesh.

    Returns
    -------
    ndarray, shape (n_triangles, 3, 3)
        Vertices; normals point into the drum (LIGGGHTS only needs consistent triangles).
    """
    theta = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    ring = np.stack([radius * np.cos(theta), radius * np.sin(theta)], axis=1)
    tris = []
    for k in range(segments):
        a0 = (*ring[k], 0.0)
        b0 = (*ring[k + 1], 0.0)
        a1 = (*ring[k], length)
        b1 = (*ring[k + 1], length)
        if cylinder:
            tris += [(a0, a1, b0), (b0, a1, b1)]
        if end_walls:
            tris += [((0.0, 0.0, 0.0), b0, a0), ((0.0, 0.0, length), a1, b1)]
    return np.asarray(tris, dtype=float).reshape(-1, 3, 3)


def write_stl(path: str | Path, triangles: np.ndarray, name: str = "drum") -> Path:
    """Write triangles as an ASCII STL file (atomically).

    Parameters
    ----------
    path : path-like
        The file.
    triangles : ndarray, shape (n_triangles, 3, 3)
        Vertices (from :func:`drum_mesh`).
    name : str
        The solid's name.
    """
    lines = [f"solid {name}"]
    for tri in triangles:
        n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        norm = np.linalg.norm(n)
        n = n / norm if norm > 0 else n
        lines.append(f"  facet normal {n[0]:.9e} {n[1]:.9e} {n[2]:.9e}")
        lines.append("    outer loop")
        for v in tri:
            lines.append(f"      vertex {v[0]:.9e} {v[1]:.9e} {v[2]:.9e}")
        lines.append("    endloop")
        lines.append("  endfacet")
    lines.append(f"endsolid {name}")
    return atomic_write_text(path, "\n".join(lines) + "\n")


def _sampling_step(scene: Scene) -> tuple[float, int]:
    """Time step and steps per sample such that a revolution is a whole number of samples.

    LIGGGHTS dumps every N steps, so the time step is shortened (never lengthened) until
    ``samples_per_revolution * N`` steps make exactly one revolution.
    """
    spr = scene.run.samples_per_revolution
    per_sample = math.ceil(scene.revolution_period / (scene.time_step * spr) - 1e-9)
    return scene.revolution_period / (spr * per_sample), per_sample


def _is_prime(n: int) -> bool:
    if n < 2 or n % 2 == 0:
        return n == 2
    return all(n % k for k in range(3, math.isqrt(n) + 1, 2))


def liggghts_seeds(seed: int) -> tuple[int, int, int, int]:
    """The four random seeds of the LIGGGHTS deck for a scene's ``run.seed``.

    LIGGGHTS wants primes above 10 000; other run seeds give other primes, so runs of the same
    scene with other seeds fill the drum differently in LIGGGHTS as they do in drumctl.

    Parameters
    ----------
    seed : int
        The scene's ``run.seed``.
    """
    primes, n = [], 10_007 + (7_919 * int(seed)) % 90_000_000
    while len(primes) < 4:
        if _is_prime(n):
            primes.append(n)
        n += 1
    return tuple(primes)


def liggghts_deck(scene: Scene, *, mesh_file: str = "drum.stl", caps_file: str = "caps.stl",
                  dump_file: str = "dump.drum", settle_time: float | None = None) -> str:
    """The LIGGGHTS input deck of a scene, as text.

    Parameters
    ----------
    scene : Scene
        The drum.
    mesh_file, caps_file : str
        The STL files of the cylinder and the end walls, as the deck names them.
    dump_file : str
        Where LIGGGHTS writes the trajectory.
    settle_time : float, optional
        Settling time, s (default: the scene's).
    """
    d, p, m, r = scene.drum, scene.particles, scene.material, scene.run
    R, L = d.radius, d.length
    dt, dump_every = _sampling_step(scene)
    period = scene.revolution_period
    settle_steps = int(math.ceil((settle_time or r.settle_time) / dt))
    rotate_steps = (r.warmup_revolutions + r.revolutions) * r.samples_per_revolution * dump_every
    # Insert into a cylinder one diameter inside the wall, over the whole length.
    ins_r = R - p.diameter
    margin = 0.5 * p.diameter
    skin = 0.5 * p.diameter
    # First pass: what random sequential insertion reliably places (22 % solid of the region).
    ins_volume = math.pi * ins_r**2 * (L - 2 * margin)
    first = min(p.count, int(0.22 * ins_volume / p.volume))
    fall_steps = int(math.ceil(0.2 / dt))
    seed_template, seed_distribution, seed_fill, seed_fill2 = liggghts_seeds(r.seed)
    second_pass = ""
    if first < p.count:
        second_pass = (
            f"region upper block {-R:.9g} {R:.9g} 0.0 {R:.9g} {-margin:.9g} {L + margin:.9g} "
            "units box\n"
            "region insreg2 intersect 2 insreg upper\n"
            f"fix ins2 all insert/pack seed {seed_fill2} distributiontemplate pdd "
            "insert_every once overlapcheck yes all_in yes "
            f"particles_in_region {p.count - first} region insreg2\n"
            f"run {fall_steps}\n"
            "unfix ins2\n")
    e, mu, muw, mue, mur = (m.restitution, m.friction, d.wall_friction, d.end_friction,
                            m.rolling_friction)
    return f"""# LIGGGHTS 3.8 case exported by drumctl (drumctl export liggghts)
# drum D = {d.diameter} m, L = {L} m with end walls; {p.count} particles of {p.diameter} m
# {r.rpm} rpm ({period:.6g} s per revolution), dt = {dt:.6g} s
# ({scene.time_step_fraction:.3f} of the Rayleigh step)
atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
processors 1 1 1

region domain block {-R - margin:.9g} {R + margin:.9g} {-R - margin:.9g} {R + margin:.9g} \
{-margin:.9g} {L + margin:.9g} units box
create_box 3 domain
neighbor {skin:.9g} bin
neigh_modify delay 0

# type 1: particles, type 2: cylinder wall, type 3: end walls (walls never touch each other)
fix m1 all property/global youngsModulus peratomtype {m.youngs_modulus:.9g} \
{m.youngs_modulus:.9g} {m.youngs_modulus:.9g}
fix m2 all property/global poissonsRatio peratomtype {m.poisson_ratio:.9g} \
{m.poisson_ratio:.9g} {m.poisson_ratio:.9g}
fix m3 all property/global coefficientRestitution peratomtypepair 3 {" ".join([str(e)] * 9)}
fix m4 all property/global coefficientFriction peratomtypepair 3 {mu} {muw} {mue} \
{muw} {muw} {muw} {mue} {muw} {mue}
fix m5 all property/global coefficientRollingFriction peratomtypepair 3 \
{" ".join([str(mur)] * 9)}

pair_style gran model hertz tangential history rolling_friction cdt
pair_coeff * *
timestep {dt:.9g}
fix gravi all gravity {GRAVITY} vector 0.0 -1.0 0.0

fix cad all mesh/surface file {mesh_file} type 2
fix caps all mesh/surface file {caps_file} type 3
fix walls all wall/gran model hertz tangential history rolling_friction cdt mesh n_meshes 2 \
meshes cad caps

region insreg cylinder z 0.0 0.0 {ins_r:.9g} {margin:.9g} {L - margin:.9g} units box
fix pts all particletemplate/sphere {seed_template} atom_type 1 density constant {p.density:.9g} \
radius constant {p.radius:.9g}
fix pdd all particledistribution/discrete {seed_distribution} 1 pts 1.0
fix integr all nve/sphere
thermo 10000
thermo_style custom step atoms ke cpu
thermo_modify lost ignore norm no

# fill: random sequential packing stalls near 25 % solid, so insert in two passes, the second
# into the empty upper half once the first has fallen
fix ins1 all insert/pack seed {seed_fill} distributiontemplate pdd insert_every once \
overlapcheck yes all_in yes particles_in_region {first} region insreg
run {fall_steps}
unfix ins1
{second_pass}
# settle
run {settle_steps}

# rotate: warm-up + learning revolutions, dump {r.samples_per_revolution} times per revolution
# (dumps fall on multiples of the dump interval: count from 0, so the first is the bed at rest)
reset_timestep 0
fix rot all move/mesh mesh cad rotate origin 0. 0. 0. axis 0. 0. 1. period {period:.9g}
fix rotcaps all move/mesh mesh caps rotate origin 0. 0. 0. axis 0. 0. 1. period {period:.9g}
dump dmp all custom {dump_every} {dump_file} id type x y z vx vy vz radius
dump_modify dmp sort id
run {rotate_steps}
"""


CASE_FILES = ("in.drum", "drum.stl", "caps.stl")
"""The files :func:`export_liggghts` writes."""


def export_liggghts(scene: Scene, directory: str | Path, *, segments: int = 96) -> dict:
    """Write ``in.drum``, ``drum.stl`` (the cylinder) and ``caps.stl`` (the end walls).

    Parameters
    ----------
    scene : Scene
        The drum.
    directory : path-like
        The case folder (created).
    segments : int
        Facets around the circumference.

    Returns
    -------
    dict
        Paths written (``deck``, ``mesh``, ``caps``) and the run facts a comparison needs
        (``time_step``, ``dump_every``, ``samples_per_revolution``, ``rpm``).
    """
    directory = Path(directory)
    ensure_folder(directory)
    deck_name, mesh_name, caps_name = CASE_FILES
    R, L = scene.drum.radius, scene.drum.length
    mesh = write_stl(directory / mesh_name, drum_mesh(R, L, segments, end_walls=False))
    caps = write_stl(directory / caps_name, drum_mesh(R, L, segments, cylinder=False),
                     name="caps")
    deck = atomic_write_text(directory / deck_name, liggghts_deck(scene))
    spr = scene.run.samples_per_revolution
    return {"deck": deck, "mesh": mesh, "caps": caps, "time_step": _sampling_step(scene)[0],
            "rpm": scene.run.rpm,
            "samples_per_revolution": spr,
            "dump_every": _sampling_step(scene)[1]}
