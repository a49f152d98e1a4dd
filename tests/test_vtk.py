"""ParaView export: the .vtp files parse, carry one point per particle and the right arrays; the
.pvd lists every sample with its time; a missing field is a clear error."""

import base64
import struct
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from drumctl.cells import CellGrid
from drumctl.cli import main
from drumctl.errors import ValidationError
from drumctl.scene import Scene
from drumctl.trajectory import Trajectory
from drumctl.vtk import export_vtk

SCENE = Scene.paper()
GRID = CellGrid.paper(SCENE.drum.diameter)
PICKED_CELLS = np.array([0, 5, 40, 87, 12])


def _trajectory(velocities=True, spins=True, n_samples=6):
    """Particles sitting at the centres of known cells (so the cell array is known), moving
    with known velocities."""
    n = PICKED_CELLS.size
    xy = GRID.centres[PICKED_CELLS]
    pos = np.zeros((n_samples, n, 3))
    pos[:, :, :2] = xy
    pos[:, :, 2] = np.linspace(0.002, 0.015, n)
    vel = np.zeros_like(pos)
    vel[:, :, 0], vel[:, :, 1] = 3.0, 4.0  # speed 5
    vel[:, 1, 2] = 12.0  # particle 1: speed 13
    spin = np.ones_like(pos) * np.arange(n)[None, :, None]
    times = 0.15 * np.arange(n_samples) + 1.0
    return Trajectory(pos, times, np.linspace(0, 3, n_samples), np.full(n_samples, 40.0), 4,
                      np.full(n, 0.0015) * (1 + np.arange(n)), vel if velocities else None,
                      spin if spins else None, SCENE)


def _array(parent, name):
    """Decode a DataArray by the VTK XML rules, independently of the writer."""
    el = next(e for e in parent.iter("DataArray") if e.get("Name") == name)
    dtype = {"Float64": "<f8", "Int64": "<i8"}[el.get("type")]
    if el.get("format") == "ascii":
        data = np.array((el.text or "").split(), dtype=float).astype(dtype)
    else:
        assert el.get("format") == "binary"
        raw = base64.b64decode(el.text)
        (nbytes,) = struct.unpack("<Q", raw[:8])  # header_type UInt64
        assert len(raw) == 8 + nbytes
        data = np.frombuffer(raw[8:], dtype=dtype)
    k = int(el.get("NumberOfComponents"))
    return data.reshape(-1, k) if k > 1 else data


def _piece(path):
    root = ET.parse(path).getroot()
    assert root.get("type") == "PolyData" and root.get("header_type") == "UInt64"
    return root, root.find("PolyData/Piece")


@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_every_sample_file_parses_and_carries_the_particles(tmp_path, encoding):
    traj = _trajectory()
    info = export_vtk(traj, tmp_path, encoding=encoding)
    assert len(info.samples) == traj.n_samples
    for k, path in enumerate(info.samples):
        root, piece = _piece(path)
        n = traj.n_particles
        assert int(piece.get("NumberOfPoints")) == n and int(piece.get("NumberOfVerts")) == n
        np.testing.assert_array_equal(_array(piece.find("Points"), "Points"),
                                      traj.positions[k])
        pd = piece.find("PointData")
        np.testing.assert_allclose(_array(pd, "radius"), [1.5e-3, 3e-3, 4.5e-3, 6e-3, 7.5e-3],
                                   rtol=1e-15)
        np.testing.assert_array_equal(_array(pd, "id"), [0, 1, 2, 3, 4])
        np.testing.assert_array_equal(_array(pd, "cell"), PICKED_CELLS)
        np.testing.assert_allclose(_array(pd, "speed"), [5, 13, 5, 5, 5])
        assert _array(pd, "velocity").shape == (n, 3)
        np.testing.assert_array_equal(_array(pd, "spin")[:, 0], [0, 1, 2, 3, 4])
        # one vertex per particle: connectivity 0..n-1, offsets 1..n
        verts = piece.find("Verts")
        np.testing.assert_array_equal(_array(verts, "connectivity"), np.arange(n))
        np.testing.assert_array_equal(_array(verts, "offsets"), np.arange(1, n + 1))
        fd = root.find("PolyData/FieldData")
        assert _array(fd, "time")[0] == pytest.approx(1.0 + 0.15 * k)


def test_collection_lists_every_sample_with_its_time(tmp_path):
    traj = _trajectory(n_samples=7)
    info = export_vtk(traj, tmp_path / "out", samples=slice(1, None, 2))
    root = ET.parse(info.collection).getroot()
    assert root.get("type") == "Collection"
    entries = root.findall("Collection/DataSet")
    # samples 1, 3, 5 of 7, each at its own time
    assert [e.get("file") for e in entries] == ["bed_0001.vtp", "bed_0003.vtp", "bed_0005.vtp"]
    np.testing.assert_allclose([float(e.get("timestep")) for e in entries],
                               [1.15, 1.45, 1.75])
    for e in entries:
        assert (tmp_path / "out" / e.get("file")).is_file()


def test_drum_outline_and_cell_grid(tmp_path):
    info = export_vtk(_trajectory(), tmp_path)
    _, piece = _piece(info.outline)
    pts = _array(piece.find("Points"), "Points")
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), 0.05)
    assert set(np.round(pts[:, 2], 12)) == {0.0, 0.017}  # the two end walls
    assert int(piece.get("NumberOfLines")) == 2 + 4
    _, piece = _piece(info.cells)
    assert int(piece.get("NumberOfPolys")) == 88
    np.testing.assert_array_equal(_array(piece.find("CellData"), "cell"), np.arange(88))


def test_fields_are_only_those_stored(tmp_path):
    info = export_vtk(_trajectory(velocities=False, spins=False), tmp_path)
    _, piece = _piece(info.samples[0])
    names = {e.get("Name") for e in piece.find("PointData")}
    assert names == {"radius", "id", "cell"}


def test_speed_without_velocities_says_what_to_record(tmp_path):
    with pytest.raises(ValidationError, match="--velocities") as info:
        export_vtk(_trajectory(velocities=False), tmp_path, fields=["speed"])
    assert "velocities" in str(info.value) and "speed" in str(info.value)
    with pytest.raises(ValidationError, match="velocity, speed, spin"):
        export_vtk(_trajectory(), tmp_path, fields=["colour"])


def test_cli_export_vtk(tmp_path, capsys):
    run = _trajectory(velocities=False).write(tmp_path / "run.h5")
    assert main(["export", "vtk", str(run), "-o", str(tmp_path / "vtk"), "--samples=-2:",
                 "--quiet"]) == 0
    assert "bed.pvd" in capsys.readouterr().out
    assert len(ET.parse(tmp_path / "vtk" / "bed.pvd").getroot().findall(".//DataSet")) == 2
    assert main(["export", "vtk", str(run), "-o", str(tmp_path / "v2"), "--fields", "speed",
                 "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "run.h5" in err and "drumctl simulate --velocities" in err
    assert main(["export", "vtk", str(run), "-o", str(tmp_path / "v3"), "--samples", "x"]) == 1
    assert "--samples" in capsys.readouterr().err


def test_a_vtk_reader_reads_the_files(tmp_path):
    """Where the VTK library is installed (not a dependency), its own reader opens them."""
    vtk = pytest.importorskip("vtkmodules.vtkIOXML")
    info = export_vtk(_trajectory(), tmp_path)
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(info.samples[2]))
    reader.Update()
    out = reader.GetOutput()
    assert out.GetNumberOfPoints() == 5 and out.GetNumberOfVerts() == 5
    speed = out.GetPointData().GetArray("speed")
    assert [speed.GetValue(i) for i in range(5)] == [5, 13, 5, 5, 5]
    reader.SetFileName(str(info.cells))
    reader.Update()
    assert reader.GetOutput().GetNumberOfPolys() == 88
