"""Trajectory container, HDF5 streaming and the LIGGGHTS dump reader."""

import numpy as np
import pytest

from drumctl.errors import StoreError, ValidationError
from drumctl.scene import Scene
from drumctl.trajectory import Trajectory, TrajectoryWriter, read_liggghts_dump


def _random_traj(rng, n_s=7, n_p=5, **kw):
    pos = rng.normal(size=(n_s, n_p, 3))
    return Trajectory(pos, np.arange(n_s) * 0.1, np.linspace(0, 1, n_s), np.full(n_s, 40.0), 3,
                      np.full(n_p, 1e-3), **kw)


def test_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    t = _random_traj(rng, velocities=rng.normal(size=(7, 5, 3)), scene=Scene.paper(),
                     meta={"note": "x", "steps": 5})
    back = Trajectory.read(t.write(tmp_path / "t.h5"))
    np.testing.assert_array_equal(back.positions, t.positions)
    np.testing.assert_array_equal(back.velocities, t.velocities)
    assert back.spins is None
    assert back.scene == t.scene and back.samples_per_revolution == 3
    assert back.meta == {"note": "x", "steps": 5}
    part = Trajectory.read(tmp_path / "t.h5", samples=slice(2, 5))
    np.testing.assert_array_equal(part.positions, t.positions[2:5])


def test_streaming_writer_appears_only_on_close(tmp_path):
    path = tmp_path / "s.h5"
    w = TrajectoryWriter(path, np.ones(4), 2)
    for k in range(5):
        w.append(np.full((4, 3), k, float), k * 1.0, k * 0.5, 10.0)
    assert not path.exists()
    w.close()
    t = Trajectory.read(path)
    assert t.n_samples == 5 and t.positions[3, 0, 0] == 3.0


def test_aborted_writer_leaves_nothing(tmp_path):
    with pytest.raises(KeyError):
        with TrajectoryWriter(tmp_path / "s.h5", np.ones(2), 2) as w:
            w.append(np.zeros((2, 3)), 0.0, 0.0, 1.0)
            raise KeyError("simulated crash")
    assert list(tmp_path.iterdir()) == []


def test_shape_errors_name_the_array():
    with pytest.raises(ValidationError, match="times"):
        Trajectory(np.zeros((3, 2, 3)), np.zeros(4), np.zeros(3), np.zeros(3), 1, np.zeros(2))
    with pytest.raises(ValidationError, match="positions"):
        Trajectory(np.zeros((3, 2)), np.zeros(3), np.zeros(3), np.zeros(3), 1, np.zeros(2))
    with pytest.raises(ValidationError, match="samples_per_revolution"):
        Trajectory.from_arrays(np.zeros((3, 2, 2)), 0)


def test_from_arrays_2d():
    t = Trajectory.from_arrays(np.ones((4, 3, 2)), 2, rpm=60.0)
    assert t.positions.shape == (4, 3, 3)
    np.testing.assert_allclose(t.times, [0, 0.5, 1.0, 1.5])


def _write_dump(path, frames, cols="id type x y z radius"):
    with open(path, "w") as fh:
        for step, rows in frames:
            fh.write(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{len(rows)}\n")
            fh.write("ITEM: BOX BOUNDS ff ff pp\n-1 1\n-1 1\n0 1\n")
            fh.write(f"ITEM: ATOMS {cols}\n")
            for r in rows:
                fh.write(" ".join(str(v) for v in r) + "\n")


def test_liggghts_dump_matches_ids_across_frames(tmp_path):
    # Frame 2 lists the particles in another order: they must be matched by id.
    f1 = [(1, 1, 0.01, 0.02, 0.003, 0.0015), (2, 1, -0.01, -0.02, 0.004, 0.0015)]
    f2 = [(2, 1, -0.011, -0.021, 0.004, 0.0015), (1, 1, 0.012, 0.022, 0.003, 0.0015)]
    _write_dump(tmp_path / "d.txt", [(0, f1), (1000, f2)])
    t = read_liggghts_dump(tmp_path / "d.txt", 1, rpm=60.0, time_step=1e-3)
    np.testing.assert_allclose(t.positions[1, 0], [0.012, 0.022, 0.003])
    np.testing.assert_allclose(t.positions[1, 1], [-0.011, -0.021, 0.004])
    np.testing.assert_allclose(t.times, [0.0, 1.0])
    np.testing.assert_allclose(t.radii, [0.0015, 0.0015])
    np.testing.assert_allclose(t.drum_angle, [0.0, 2 * np.pi])


def test_liggghts_dump_velocities_follow_ids_and_axis(tmp_path):
    cols = "id type x y z vx vy vz radius"
    f1 = [(1, 1, 0.01, 0.02, 0.003, 0.1, 0.2, 0.3, 0.0015),
          (2, 1, -0.01, -0.02, 0.004, -0.1, -0.2, -0.3, 0.0015)]
    f2 = [(2, 1, -0.01, -0.02, 0.004, 1.0, 2.0, 3.0, 0.0015),
          (1, 1, 0.01, 0.02, 0.003, 4.0, 5.0, 6.0, 0.0015)]
    _write_dump(tmp_path / "v.txt", [(0, f1), (10, f2)], cols=cols)
    scene = Scene.paper()
    t = read_liggghts_dump(tmp_path / "v.txt", 1, scene=scene)
    np.testing.assert_allclose(t.velocities[1], [[4.0, 5.0, 6.0], [1.0, 2.0, 3.0]])
    assert t.scene is scene
    # drum axis along y: (vz, vx, vy) become drumctl's (vx, vy, vz)
    t = read_liggghts_dump(tmp_path / "v.txt", 1, axis="y")
    np.testing.assert_allclose(t.velocities[0, 0], [0.3, 0.1, 0.2])
    _write_dump(tmp_path / "plain.txt", [(0, [r[:5] + r[8:] for r in f1])])
    assert read_liggghts_dump(tmp_path / "plain.txt", 1).velocities is None


def test_liggghts_dump_axis_mapping_and_files(tmp_path):
    # Drum axis along y in the dump: cross-section (z, x) -> drumctl (x, y).
    _write_dump(tmp_path / "d.0", [(0, [(1, 1, 1.0, 2.0, 3.0, 0.1)])])
    _write_dump(tmp_path / "d.5", [(5, [(1, 1, 1.5, 2.5, 3.5, 0.1)])])
    t = read_liggghts_dump([tmp_path / "d.5", tmp_path / "d.0"], 1, axis="y")
    np.testing.assert_allclose(t.positions[0, 0], [3.0, 1.0, 2.0])
    np.testing.assert_allclose(t.positions[1, 0], [3.5, 1.5, 2.5])


def test_liggghts_dump_errors(tmp_path):
    _write_dump(tmp_path / "a", [(0, [(1, 1, 0, 0, 0, 1)]), (1, [(2, 1, 0, 0, 0, 1)])])
    with pytest.raises(StoreError, match="persist"):
        read_liggghts_dump(tmp_path / "a", 1)
    _write_dump(tmp_path / "b", [(0, [(1, 1, 0, 0, 0)])], cols="id type xs ys zs")
    with pytest.raises(StoreError, match="scaled"):
        read_liggghts_dump(tmp_path / "b", 1)
    text = (tmp_path / "a").read_text().splitlines()
    (tmp_path / "c").write_text("\n".join(text[:3]))
    with pytest.raises(StoreError, match="malformed"):
        read_liggghts_dump(tmp_path / "c", 1)
    with pytest.raises(StoreError, match="no such"):
        read_liggghts_dump(tmp_path / "missing", 1)


def test_select_thins_sampling_and_keeps_revolutions(tmp_path):
    t = Trajectory.from_arrays(np.zeros((21, 2, 3)), 10, rpm=60.0)
    half = t.select(slice(None, None, 2))
    assert half.samples_per_revolution == 5 and half.n_revolutions == t.n_revolutions == 2
    with pytest.raises(ValidationError, match="divisor"):
        t.select(slice(None, None, 3))
    with pytest.raises(ValidationError, match="slice"):
        t.select(np.arange(3))
    back = Trajectory.read(t.write(tmp_path / "t.h5"), samples=slice(None, None, 5))
    assert back.samples_per_revolution == 2 and back.n_samples == 5


def test_from_arrays_times_accumulate_under_varying_rpm():
    t = Trajectory.from_arrays(np.zeros((5, 1, 3)), 2, rpm=[60, 60, 120, 120, 120])
    np.testing.assert_allclose(t.times, [0, 0.5, 1.0, 1.25, 1.5])


def test_liggghts_dump_bad_number_is_a_store_error(tmp_path):
    _write_dump(tmp_path / "d", [(0, [(1, 1, "nan_x", 0, 0, 1)])])
    with pytest.raises(StoreError, match="unreadable atom line"):
        read_liggghts_dump(tmp_path / "d", 1)


def test_writer_refuses_meta_hdf5_cannot_store_and_leaves_no_file(tmp_path):
    with pytest.raises(ValidationError, match=r"meta\['bad'\]"):
        TrajectoryWriter(tmp_path / "t.h5", np.ones(2), 2, meta={"bad": None})
    assert list(tmp_path.iterdir()) == []


def test_repr_is_short():
    n_s, n_p = 9, 1000
    traj = Trajectory(np.zeros((n_s, n_p, 3)), 0.375 * np.arange(n_s), np.zeros(n_s),
                      np.full(n_s, 40.0), 4, np.ones(n_p), np.zeros((n_s, n_p, 3)), None,
                      Scene.paper())
    assert repr(traj) == ("Trajectory(9 samples x 1000 particles over 2 rev at 40 rpm (4 "
                          "samples/rev), t = 0-3 s; velocities; drum 100 mm)")
    bare = Trajectory.from_arrays(np.zeros((5, 2, 3)), 4)
    assert repr(bare) == ("Trajectory(5 samples x 2 particles over 1 rev at rpm unknown (4 "
                          "samples/rev); positions only)")
