"""``drumctl simulate`` in-process."""

import numpy as np

from drumctl.cli import main
from drumctl.dem import Bed
from drumctl.trajectory import Trajectory


def test_simulate_writes_a_trajectory_and_beds(tmp_path, tiny, capsys):
    scene_file = tiny.write_toml(tmp_path / "tiny.toml")
    out = tmp_path / "run.h5"
    code = main(["simulate", str(scene_file), "--rpm", "90", "--revolutions", "1", "--warmup",
                 "0", "--samples-per-revolution", "3", "--velocities", "-o", str(out),
                 "--save-bed", str(tmp_path / "bed.h5"), "--final-bed",
                 str(tmp_path / "end.h5"), "--quiet"])
    assert code == 0
    traj = Trajectory.read(out)
    assert traj.n_samples == 4
    np.testing.assert_array_equal(traj.rpm, 90.0)
    assert traj.velocities is not None
    assert traj.scene.run.rpm == 90.0
    assert "M particle-steps/s" in capsys.readouterr().out
    end = Bed.read(tmp_path / "end.h5")
    np.testing.assert_array_equal(end.positions, traj.positions[-1])
    # a second run from the saved bed: same first sample (same starting state)
    out2 = tmp_path / "again.h5"
    assert main(["simulate", str(scene_file), "--rpm", "90", "--revolutions", "1", "--warmup",
                 "0", "--samples-per-revolution", "3", "-o", str(out2), "--bed",
                 str(tmp_path / "bed.h5"), "--quiet"]) == 0
    np.testing.assert_array_equal(Trajectory.read(out2).positions, traj.positions)


def test_simulate_reports_bad_arguments(tmp_path, tiny, capsys):
    scene_file = tiny.write_toml(tmp_path / "tiny.toml")
    code = main(["simulate", str(scene_file), "--revolutions", "0", "-o",
                 str(tmp_path / "x.h5"), "--quiet"])
    assert code == 1
    assert "revolutions" in capsys.readouterr().err
    assert not (tmp_path / "x.h5").exists()


def test_simulate_on_two_threads_and_bad_thread_count(tmp_path, tiny, tiny_bed, capsys):
    scene_file = tiny.write_toml(tmp_path / "tiny.toml")
    bed = tiny_bed.write(tmp_path / "bed.h5")
    runs = {}
    for threads in ("1", "2"):
        out = tmp_path / f"run{threads}.h5"
        assert main(["simulate", str(scene_file), "--rpm", "90", "--revolutions", "1",
                     "--warmup", "0", "--samples-per-revolution", "2", "--bed", str(bed),
                     "--threads", threads, "-o", str(out), "--quiet"]) == 0
        runs[threads] = Trajectory.read(out)
    assert runs["2"].meta["threads"] == 2
    np.testing.assert_array_equal(runs["2"].positions[0], runs["1"].positions[0])
    # (half a revolution on, chaos has grown the rounding differences between the parallel and
    # the serial kernels to a particle size; tests/dem/test_parallel.py compares them early)
    assert runs["2"].positions.shape == runs["1"].positions.shape
    assert main(["simulate", str(scene_file), "--threads", "0", "-o", str(tmp_path / "x.h5"),
                 "--quiet"]) == 1
    assert "--threads = 0" in capsys.readouterr().err
