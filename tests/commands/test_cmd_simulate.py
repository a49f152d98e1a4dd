"""``drumctl simulate`` in-process, and stopped or killed in a process of its own."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from drumctl.cli import main
from drumctl.dem import Bed, run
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


# -- stopped and killed runs ------------------------------------------------------------------

REPO = Path(__file__).parents[2]


def _simulate_process(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(REPO), MPLBACKEND="Agg")
    return subprocess.Popen([sys.executable, "-m", "drumctl.cli", "simulate", *args], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _when(proc, ready, timeout=240.0):
    """Wait until ``ready()`` holds (True) or the process ends (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if ready():
            return True
        time.sleep(0.02)
    return False


def test_simulate_stopped_by_sigterm_or_killed_then_run_again(tmp_path, tiny, tiny_bed):
    scene = tiny.write_toml(tmp_path / "tiny.toml")
    args = [str(scene), "--rpm", "90", "--revolutions", "3", "--samples-per-revolution", "4",
            "-o", "run.h5", "--quiet"]
    rng = np.random.default_rng(19)

    def writing():
        return any(p.name.startswith(".run.h5.") for p in tmp_path.iterdir())

    # SIGTERM once the trajectory is being written: the settled bed (finished) is kept, the
    # trajectory's temporary is removed, one line says so, exit status 128 + 15
    proc = _simulate_process(args + ["--save-bed", "bed.h5"], tmp_path)
    assert _when(proc, writing), proc.communicate()
    time.sleep(rng.uniform(0.0, 0.2))
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, (out, err)
    assert err.splitlines() == ["drumctl simulate: stopped by SIGTERM; finished files are kept, "
                                "temporary files removed"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bed.h5", "tiny.toml"]
    np.testing.assert_array_equal(Bed.read(tmp_path / "bed.h5").positions, tiny_bed.positions)

    # SIGKILL: nothing can be cleaned up, but nothing reads as a finished trajectory either
    proc = _simulate_process(args + ["--bed", "bed.h5"], tmp_path)
    assert _when(proc, writing), proc.communicate()
    time.sleep(rng.uniform(0.0, 0.2))
    proc.kill()
    proc.communicate(timeout=60)
    assert not (tmp_path / "run.h5").exists()
    left = [p.name for p in tmp_path.iterdir() if p.name not in ("bed.h5", "tiny.toml")]
    assert all(n.startswith(".run.h5.") and n.endswith(".drumctl.tmp") for n in left), left

    # run again: the same trajectory as a run never interrupted
    assert main(["simulate", *args[:-3], "-o", str(tmp_path / "run.h5"), "--bed",
                 str(tmp_path / "bed.h5"), "--quiet"]) == 0
    whole = run(tiny, bed=tiny_bed, rpm=90.0, revolutions=3, samples_per_revolution=4,
                progress=False)
    np.testing.assert_array_equal(Trajectory.read(tmp_path / "run.h5").positions,
                                  whole.positions)


def test_simulate_refuses_to_replace_outputs_and_absurd_speeds(tmp_path, tiny, capsys):
    scene_file = tiny.write_toml(tmp_path / "tiny.toml")
    (tmp_path / "run.h5").write_bytes(b"an earlier result")
    assert main(["simulate", str(scene_file), "-o", str(tmp_path / "run.h5"), "--quiet"]) == 1
    assert capsys.readouterr().err.strip() == (f"drumctl simulate: error: {tmp_path / 'run.h5'} "
                                               "exists; pass --force to overwrite it")
    top = 60.0 / (10 * tiny.time_step * 4)  # 10 steps between samples at 4 per revolution
    assert main(["simulate", str(scene_file), "--rpm", "1e6", "-o", str(tmp_path / "x.h5"),
                 "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "--rpm = 1e+06" in err and "[run] samples_per_revolution = 4" in err
    named = float(err.split("use --rpm <= ")[1].split(",")[0])
    assert 0.999 * top <= named <= top  # the largest allowed speed, rounded down
    assert main(["simulate", str(scene_file), "--samples-per-revolution", "400000", "-o",
                 str(tmp_path / "x.h5"), "--quiet"]) == 1
    assert "--samples-per-revolution = 400000" in capsys.readouterr().err
    assert main(["simulate", str(scene_file), "-o", str(tmp_path / "no" / "such" / "x.h5"),
                 "--quiet"]) == 1
    assert "nor does its parent" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5", "tiny.toml"]


def test_simulate_along_a_schedule_string_or_csv(tmp_path, tiny, tiny_bed, capsys):
    scene_file = tiny.write_toml(tmp_path / "tiny.toml")
    bed = tmp_path / "bed.h5"
    tiny_bed.write(bed)
    out = tmp_path / "sched.h5"
    assert main(["simulate", str(scene_file), "--schedule", "90x2,120", "--bed", str(bed),
                 "--samples-per-revolution", "2", "-o", str(out), "--quiet"]) == 0
    traj = Trajectory.read(out)
    # every revolution sampled (no warm-up with a schedule), at its own speed
    assert traj.n_samples == 7
    np.testing.assert_allclose(traj.meta["schedule_rpm"], [90.0, 90.0, 120.0])
    np.testing.assert_allclose(traj.times[-1], 2 * 60 / 90 + 60 / 120, rtol=1e-6)
    assert "(3 revolutions along the schedule, 90-120 rpm" in capsys.readouterr().out
    # the CSV that `drumctl schedule` writes gives the same run
    csv = tmp_path / "schedule.csv"
    csv.write_text("revolution,rpm,tv_distance_after,regime\n0,90,0.3,rolling\n"
                   "1,90,0.2,rolling\n2,120,0.1,cascading\n")
    out_csv = tmp_path / "sched_csv.h5"
    assert main(["simulate", str(scene_file), "--schedule", str(csv), "--bed", str(bed),
                 "--samples-per-revolution", "2", "-o", str(out_csv), "--quiet"]) == 0
    np.testing.assert_array_equal(Trajectory.read(out_csv).positions, traj.positions)


def test_simulate_schedule_bad_input_names_the_option(tmp_path, tiny, capsys):
    scene_file = tiny.write_toml(tmp_path / "tiny.toml")
    bad_csv = tmp_path / "bad.csv"
    bad_csv.write_text("revolution,speed\n0,90\n")
    cases = [(["--schedule", "90x2", "--rpm", "90"], "leave out --rpm"),
             (["--schedule", "90x2", "--warmup", "2"], "--warmup = 2 is not allowed"),
             (["--schedule", "fast"], "'fast' is not allowed"),
             (["--schedule", str(bad_csv)], "'rpm' column"),
             (["--schedule", str(tmp_path / "none.csv")], "no such file"),
             (["--ramp-time", "0.1"], "--ramp-time needs --schedule")]
    for extra, message in cases:
        out = tmp_path / "never.h5"
        assert main(["simulate", str(scene_file), "-o", str(out), "--quiet"] + extra) == 1
        assert message in capsys.readouterr().err
        assert not out.exists()


def test_simulate_learns_until_the_cdi_is_known_or_warns_at_the_cap(tmp_path, tiny, tiny_bed,
                                                                    capsys):
    scene_file = tiny.write_toml(tmp_path / "tiny.toml")
    bed = str(tiny_bed.write(tmp_path / "bed.h5"))
    base = ["simulate", str(scene_file), "--rpm", "90", "--warmup", "0",
            "--samples-per-revolution", "3", "--bed", bed, "--quiet"]
    out = tmp_path / "cap.h5"
    assert main(base + ["--revolutions", "1", "--cdi-halfwidth", "1e-6", "--max-revolutions",
                        "3", "--segment", "1", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "1 more" in text and "after the cap of 3 learning revolutions" in text
    traj = Trajectory.read(out)
    assert traj.n_samples == 3 * 3 + 1
    # the same bed, three revolutions in one go: the same trajectory (the pieces join exactly)
    whole = tmp_path / "whole.h5"
    assert main(base + ["--revolutions", "3", "-o", str(whole)]) == 0
    np.testing.assert_allclose(Trajectory.read(whole).positions, traj.positions, atol=1e-12)
    # a target the first revolutions meet: nothing added
    easy = tmp_path / "easy.h5"
    assert main(base + ["--revolutions", "1", "--cdi-halfwidth", "1000%", "-o",
                        str(easy)]) == 0
    assert "target 1000% of the CDI met" in capsys.readouterr().out
    assert Trajectory.read(easy).n_samples == 4
    for extra, message in ((["--cdi-halfwidth", "0"], "--cdi-halfwidth '0' is not allowed"),
                           (["--max-revolutions", "4"], "give --cdi-halfwidth too"),
                           (["--cdi-halfwidth", "0.1", "--max-revolutions", "0"],
                            "--max-revolutions = 0 is not allowed")):
        assert main(base + ["--revolutions", "1", "-o", str(tmp_path / "x.h5")] + extra) == 1
        assert message in capsys.readouterr().err
    assert not (tmp_path / "x.h5").exists()
