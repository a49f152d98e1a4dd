"""ParaView output: a trajectory as VTK XML PolyData files, one per sample, in a time series.

:func:`export_vtk` writes into one folder

* ``bed_0000.vtp``, ``bed_0001.vtp``, ...: one VTK XML PolyData file per sample, one point (and
  one vertex) per particle, with the point arrays ``radius`` (m), ``id`` (the particle's index
  in the trajectory), ``cell`` (the cell of the grid it is in, -1 outside) and, when the run
  stored them, ``velocity`` (m/s), ``speed`` (its length) and ``spin`` (rad/s); the field
  arrays ``time`` (s), ``drum_angle`` (rad) and ``rpm`` hold the sample's numbers;
* ``bed.pvd``: the collection that lists every sample file with its time, so that ParaView
  opens the run as a time series;
* ``drum.vtp``: the drum outline (the wall circle at both ends, four lines along the axis);
* ``cells.vtp``: the cell grid as polygons on the end wall z = 0, with the cell data ``cell``
  and ``area``.

In ParaView: open ``bed.pvd``, apply a Glyph filter (sphere, scale array ``radius``, scale
factor 2, glyph mode "All Points"), colour by ``speed`` or ``cell``; open ``drum.vtp`` and
``cells.vtp`` beside it. Coordinates are drumctl's frame in metres (drum axis = z through the
origin, gravity along -y).

The files are VTK's own XML formats written directly, so no VTK library is needed. Arrays are
stored base64-encoded (``encoding="binary"``) or as text (``"ascii"``); every file is written
atomically and the collection last, so it only lists files that are complete.
"""

from __future__ import annotations

import base64
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drumctl.errors import ValidationError
from drumctl.store import atomic_write_text

ENCODINGS = ("binary", "ascii")

FIELDS = ("velocity", "speed", "spin")
"""Optional point arrays, each written when the trajectory stores what it needs."""

# the trajectory array each optional point array is computed from
_FIELD_SOURCE = {"velocity": "velocities", "speed": "velocities", "spin": "spins"}

_VTK_TYPES = {np.dtype("<f8"): "Float64", np.dtype("<i8"): "Int64", np.dtype("u1"): "UInt8"}

# points per drum wall circle in drum.vtp
_OUTLINE_SEGMENTS = 180


@dataclass(frozen=True)
class VTKExport:
    """What :func:`export_vtk` wrote.

    Attributes
    ----------
    collection : Path
        The ``.pvd`` time series.
    samples : tuple of Path
        One ``.vtp`` file per exported sample, in time order.
    times : ndarray
        The time of each, s.
    outline, cells : Path or None
        ``drum.vtp`` and ``cells.vtp``, when written.
    """

    collection: Path
    samples: tuple
    times: np.ndarray
    outline: Path | None
    cells: Path | None

    def __repr__(self) -> str:
        extra = [p.name for p in (self.outline, self.cells) if p is not None]
        return (f"VTKExport({len(self.samples)} samples in {self.collection.parent}, "
                f"{self.collection.name}" + "".join(f", {e}" for e in extra) + ")")


# ---------------------------------------------------------------------- writers
def write_polydata(path, points, *, point_data=None, cell_data=None, field_data=None,
                   verts: bool = False, lines=(), polys=(), encoding: str = "binary") -> Path:
    """Write one VTK XML PolyData file (``.vtp``) atomically.

    Parameters
    ----------
    path : path-like
    points : array_like, shape (n, 3)
        Point coordinates.
    point_data : dict of str to array_like, optional
        One value (shape (n,)) or vector (shape (n, k)) per point.
    cell_data : dict of str to array_like, optional
        One value or vector per cell, cells ordered vertices, lines, polygons.
    field_data : dict of str to array_like, optional
        Arrays that belong to the whole data set (e.g. its time).
    verts : bool
        Make every point a vertex cell (so that the points render on their own).
    lines, polys : sequence of sequences of int
        Polylines and polygons, each as the indices of its points.
    encoding : {"binary", "ascii"}
        Base64-encoded arrays, or arrays as text.

    Returns
    -------
    Path
    """
    if encoding not in ENCODINGS:
        raise ValidationError(f"encoding = {encoding!r}; use one of {', '.join(ENCODINGS)}")
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValidationError(f"points has shape {pts.shape}; (n, 3) is required")
    n = pts.shape[0]
    vert_cells = [[i] for i in range(n)] if verts else []
    root = ET.Element("VTKFile", type="PolyData", version="1.0", byte_order="LittleEndian",
                      header_type="UInt64")
    grid = ET.SubElement(root, "PolyData")
    if field_data:
        fd = ET.SubElement(grid, "FieldData")
        for name, values in field_data.items():
            arr = np.atleast_1d(np.asarray(values))
            _data_array(fd, name, arr, encoding).set("NumberOfTuples", str(arr.shape[0]))
    piece = ET.SubElement(grid, "Piece", NumberOfPoints=str(n), NumberOfVerts=str(len(
        vert_cells)), NumberOfLines=str(len(lines)), NumberOfStrips="0",
        NumberOfPolys=str(len(polys)))
    n_cells = len(vert_cells) + len(lines) + len(polys)
    for tag, data, count in (("PointData", point_data, n), ("CellData", cell_data, n_cells)):
        section = ET.SubElement(piece, tag)
        for name, values in (data or {}).items():
            arr = np.asarray(values)
            if arr.shape[:1] != (count,):
                raise ValidationError(f"{tag} {name!r} has shape {arr.shape}; ({count}, ...) "
                                      f"is required (one entry per {tag[:-4].lower()})")
            _data_array(section, name, arr, encoding)
    _data_array(ET.SubElement(piece, "Points"), "Points", pts, encoding)
    for tag, cells in (("Verts", vert_cells), ("Lines", lines), ("Strips", ()),
                       ("Polys", polys)):
        section = ET.SubElement(piece, tag)
        sizes = [len(c) for c in cells]
        flat = np.concatenate([np.asarray(c, dtype=np.int64) for c in cells]) if cells else (
            np.zeros(0, np.int64))
        if flat.size and (flat.min() < 0 or flat.max() >= n):
            raise ValidationError(f"{tag}: point indices must lie in [0, {n - 1}]")
        _data_array(section, "connectivity", flat, encoding)
        _data_array(section, "offsets", np.cumsum(sizes, dtype=np.int64), encoding)
    return atomic_write_text(path, _xml_text(root))


def write_collection(path, files, times) -> Path:
    """Write a ParaView collection (``.pvd``) listing ``files`` at ``times``, atomically.

    File names are written relative to the collection's folder.

    Parameters
    ----------
    path : path-like
        The ``.pvd`` file.
    files : sequence of path-like
        The data files, one per time.
    times : array_like, shape (len(files),)
        Their times, s.
    """
    path = Path(path)
    times = np.asarray(times, dtype=float)
    if len(files) != times.shape[0]:
        raise ValidationError(f"{len(files)} files but {times.shape[0]} times; one time per "
                              "file is required")
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for f, t in zip(files, times):
        rel = Path(f).resolve().relative_to(path.parent.resolve())
        ET.SubElement(coll, "DataSet", timestep=repr(float(t)), group="", part="0",
                      file=rel.as_posix())
    return atomic_write_text(path, _xml_text(root))


def _xml_text(root) -> str:
    ET.indent(root, space=" ")
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _data_array(parent, name: str, values, encoding: str):
    arr = np.asarray(values)
    arr = np.ascontiguousarray(arr, dtype="<f8" if arr.dtype.kind == "f" else (
        "u1" if arr.dtype.kind == "b" else "<i8"))
    components = 1 if arr.ndim == 1 else int(np.prod(arr.shape[1:]))
    el = ET.SubElement(parent, "DataArray", type=_VTK_TYPES[arr.dtype], Name=name,
                       NumberOfComponents=str(components), format=encoding)
    flat = arr.ravel()
    if encoding == "ascii":
        el.text = " ".join(map(repr if arr.dtype.kind == "f" else str, flat.tolist()))
    else:
        # inline binary: base64 of a UInt64 byte count followed by the raw little-endian data
        raw = flat.tobytes()
        el.text = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    return el


# ---------------------------------------------------------------------- the export
def export_vtk(traj, directory, *, grid=None, samples: slice = slice(None), fields=None,
               outline: bool = True, cells: bool = True, encoding: str = "binary",
               stem: str = "bed", progress: bool = False) -> VTKExport:
    """Write a trajectory for ParaView: one ``.vtp`` per sample and a ``.pvd`` time series.

    Parameters
    ----------
    traj : Trajectory
    directory : path-like
        Output folder (created).
    grid : CellGrid, optional
        Cells for the ``cell`` array and ``cells.vtp`` (default: the paper's 88 cells over the
        drum of the trajectory's scene).
    samples : slice
        Which samples to export (any step).
    fields : sequence of str, optional
        Optional point arrays from :data:`FIELDS`. Default: each one the trajectory can give;
        naming one it cannot give (``speed`` without stored velocities) is an error that says
        how to record them.
    outline, cells : bool
        Also write ``drum.vtp`` and ``cells.vtp``.
    encoding : {"binary", "ascii"}
    stem : str
        File name stem of the sample files and the collection.
    progress : bool
        A progress bar over the samples.

    Returns
    -------
    VTKExport

    Raises
    ------
    ValidationError
        For an unknown or unavailable field, a selection of no samples, or a trajectory without
        scene when no grid is given.
    """
    from tqdm.auto import tqdm

    from drumctl.cells import CellGrid

    if encoding not in ENCODINGS:
        raise ValidationError(f"encoding = {encoding!r}; use one of {', '.join(ENCODINGS)}")
    index = traj.sample_indices(samples)
    fields = _check_fields(traj, fields)
    if grid is None:
        grid = CellGrid.for_trajectory(traj)
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    width = max(4, len(str(traj.n_samples - 1)))
    cell_of = grid.assign(traj.cross_section[index], drop_outside=True)
    ids = np.arange(traj.n_particles)
    files = []
    for j, k in enumerate(tqdm(index, desc="vtk", unit="sample", disable=not progress)):
        data = {"radius": traj.radii, "id": ids, "cell": cell_of[j]}
        for name in fields:
            if name == "velocity":
                data[name] = traj.velocities[k]
            elif name == "speed":
                data[name] = np.linalg.norm(traj.velocities[k], axis=1)
            else:
                data[name] = traj.spins[k]
        files.append(write_polydata(
            out / f"{stem}_{k:0{width}d}.vtp", traj.positions[k], point_data=data, verts=True,
            field_data={"time": traj.times[k], "drum_angle": traj.drum_angle[k],
                        "rpm": traj.rpm[k]}, encoding=encoding))
    drum = _write_outline(out / "drum.vtp", traj, grid, encoding) if outline else None
    cell_file = _write_cells(out / "cells.vtp", grid, encoding) if cells else None
    times = traj.times[index]
    collection = write_collection(out / f"{stem}.pvd", files, times)
    return VTKExport(collection, tuple(files), times, drum, cell_file)


def _check_fields(traj, fields) -> tuple[str, ...]:
    if fields is None:
        return tuple(f for f in FIELDS if getattr(traj, _FIELD_SOURCE[f]) is not None)
    if isinstance(fields, str):
        fields = [f.strip() for f in fields.split(",") if f.strip()]
    for name in fields:
        if name not in FIELDS:
            raise ValidationError(f"field {name!r} is not known: use any of "
                                  f"{', '.join(FIELDS)}")
        traj.require(_FIELD_SOURCE[name], f"the {name!r} point array")
    return tuple(fields)


def _axial_extent(traj) -> tuple[float, float]:
    """z of the two end walls: the scene's drum, else the span of the particles."""
    if traj.scene is not None:
        return 0.0, float(traj.scene.drum.length)
    z = traj.positions[:, :, 2]
    r = float(traj.radii.max(initial=0.0))
    return float(z.min()) - r, float(z.max()) + r


def _write_outline(path, traj, grid, encoding) -> Path:
    m = _OUTLINE_SEGMENTS
    t = 2.0 * math.pi * np.arange(m) / m
    ring = np.column_stack([grid.radius * np.cos(t), grid.radius * np.sin(t)])
    z0, z1 = _axial_extent(traj)
    points = np.vstack([np.column_stack([ring, np.full(m, z0)]),
                        np.column_stack([ring, np.full(m, z1)])])
    circles = [list(range(m)) + [0], list(range(m, 2 * m)) + [m]]
    along = [[q, m + q] for q in range(0, m, m // 4)]
    return write_polydata(path, points, lines=circles + along, encoding=encoding)


def _write_cells(path, grid, encoding) -> Path:
    outlines = grid.outlines
    points = np.vstack([np.column_stack([p, np.zeros(len(p))]) for p in outlines])
    starts = np.concatenate([[0], np.cumsum([len(p) for p in outlines])])
    polys = [list(range(starts[c], starts[c + 1])) for c in range(grid.n_cells)]
    return write_polydata(path, points, polys=polys, encoding=encoding,
                          cell_data={"cell": np.arange(grid.n_cells), "area": grid.areas})
