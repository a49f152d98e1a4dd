"""Sweeps: resume after SIGKILL, Dask matches local processes, corrupt files are named."""

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from drumctl.errors import StoreError, ValidationError
from drumctl.markov import TransitionModel
from drumctl.scene import Scene
from drumctl.sweep import (
    parse_rpm_list,
    parse_rpm_range,
    plan,
    read_index,
    run_sweep,
)


def tiny_scene() -> Scene:
    """A small drum that runs a revolution in a fraction of a second."""
    return Scene.from_dict({
        "drum": {"diameter": 0.02, "length": 0.006},
        "particles": {"count": 60, "diameter": 0.002},
        "material": {"youngs_modulus": 1e6},
        "run": {"time_step_fraction": 0.25, "settle_time": 0.3, "warmup_revolutions": 1,
                "revolutions": 4, "samples_per_revolution": 4},
    })


SPEEDS = [60.0, 200.0]


def _same_models(dir_a: Path, dir_b: Path):
    for rpm in SPEEDS:
        a = TransitionModel.read(dir_a / f"model_{rpm:g}rpm.h5")
        b = TransitionModel.read(dir_b / f"model_{rpm:g}rpm.h5")
        np.testing.assert_array_equal(a.counts, b.counts)
        np.testing.assert_array_equal(a.P, b.P)


@pytest.fixture(scope="module")
def reference_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    result = run_sweep(tiny_scene(), SPEEDS, out, segment_revolutions=2, workers=1,
                       progress=False, log=lambda line: None)
    assert not result.failed, result.table()
    return out, result


def test_sweep_writes_models_index_and_table(reference_sweep):
    out, result = reference_sweep
    index = read_index(out)
    assert [j["status"] for j in index["jobs"]] == ["done", "done"]
    models = result.models()
    assert [m.rpm for m in models] == pytest.approx(SPEEDS, rel=1e-12)
    for m in models:
        np.testing.assert_allclose(m.P.sum(axis=0), 1.0, atol=1e-12)
        assert m.n_transitions > 0
    table = result.table()
    assert "60" in table and "200" in table and "CDI" in table


def test_sweep_records_the_startup_revolutions_without_changing_the_physics(reference_sweep,
                                                                           tmp_path):
    from drumctl import dem
    from drumctl.cli import main
    from drumctl.markov import estimate_from_trajectory
    from drumctl.sweep import STEP_REVOLUTIONS
    from drumctl.trajectory import Trajectory

    out, result = reference_sweep
    scene = tiny_scene()
    spr = scene.run.samples_per_revolution
    bed = dem.Bed.read(next(out.glob("bed_*.h5")))
    assert scene.run.warmup_revolutions < STEP_REVOLUTIONS  # recorded beyond the warm-up
    for rpm in SPEEDS:
        up = Trajectory.read(out / f"startup_{rpm:g}rpm.h5")
        assert up.n_samples == STEP_REVOLUTIONS * spr + 1  # as many revolutions as a step run
        np.testing.assert_array_equal(up.positions[0], bed.positions)  # the bed at rest
        np.testing.assert_array_equal(up.rpm, rpm)
        # the record is the DEM run on from rest without a break
        whole = dem.run(scene, bed=bed, rpm=rpm, warmup_revolutions=0,
                        revolutions=STEP_REVOLUTIONS, progress=False)
        np.testing.assert_array_equal(whole.positions, up.positions)
    # the warm-up split off the record (recorded start-up revolution, then the learning)
    # computes exactly what one uninterrupted run computes
    one = dem.run(scene, bed=bed, rpm=SPEEDS[0], progress=False)
    grid = result.models()[0].grid
    np.testing.assert_array_equal(estimate_from_trajectory(one, grid=grid).counts,
                                  result.models()[0].counts)
    # and the surrogate takes the start-up data straight from the sweep folder
    sur = tmp_path / "s.h5"
    assert main(["surrogate", "build", *map(str, sorted(out.glob("model_*.h5"))), "--startup",
                 *map(str, sorted(out.glob("startup_*.h5"))), "-o", str(sur)]) == 0
    assert main(["surrogate", "simulate", str(sur), "--schedule", "100x3", "--from-rest"]) == 0


def test_sweep_records_step_changes_from_each_steady_bed(reference_sweep, tmp_path):
    from drumctl import dem
    from drumctl.sweep import STEP_REVOLUTIONS
    from drumctl.trajectory import Trajectory

    out, result = reference_sweep
    scene = tiny_scene()
    spr = scene.run.samples_per_revolution
    # one step each way between the two speeds, from the bed each job ended on
    assert [p.name for p in result.step_runs()] == ["step_200to60rpm.h5", "step_60to200rpm.h5"]
    for a, b in ((60.0, 200.0), (200.0, 60.0)):
        step = Trajectory.read(out / f"step_{a:g}to{b:g}rpm.h5")
        assert step.n_samples == STEP_REVOLUTIONS * spr + 1
        np.testing.assert_array_equal(step.rpm, b)
        job = next(j for j in result.jobs if j.rpm == a)
        last = sorted((out / "jobs" / job.key).glob("seg_*.bed.h5"))[-1]
        end = dem.Bed.read(last)
        np.testing.assert_array_equal(step.positions[0], end.positions)
        # the step is the DEM continued from that bed at the new speed
        again = dem.run(scene, bed=end, rpm=b, warmup_revolutions=0, revolutions=1,
                        progress=False)
        np.testing.assert_array_equal(again.positions[-1], step.positions[spr])
    # a sweep without step changes plans none; the longest job is planned first
    specs = plan(scene, [60.0, 200.0, 120.0], tmp_path, step_revolutions=0)
    assert [sp.rpm for sp in specs] == [60.0, 120.0, 200.0] and all(not sp.steps for sp in specs)
    # by default every speed steps to every other one; "neighbours" to the next ones only
    specs = plan(scene, [200.0, 120.0, 60.0], tmp_path)
    assert {sp.rpm: [b for b, _ in sp.steps] for sp in specs} == {
        60.0: [120.0, 200.0], 120.0: [60.0, 200.0], 200.0: [60.0, 120.0]}
    assert all(path == str(tmp_path / f"step_{sp.rpm:g}to{b:g}rpm.h5")
               for sp in specs for b, path in sp.steps)
    specs = plan(scene, [200.0, 120.0, 60.0], tmp_path, step_to="neighbours")
    assert {sp.rpm: [b for b, _ in sp.steps] for sp in specs} == {
        60.0: [120.0], 120.0: [60.0, 200.0], 200.0: [120.0]}
    with pytest.raises(ValidationError, match="step_revolutions"):
        plan(scene, SPEEDS, tmp_path, step_revolutions=-1)
    with pytest.raises(ValidationError, match=r"step_to = 'next'.*'all', 'neighbours'"):
        plan(scene, SPEEDS, tmp_path, step_to="next")


def test_steps_are_chained_after_their_first_revolution_and_throughout_if_they_never_settle():
    from drumctl.surrogate import SpeedScheduledModel
    from drumctl.sweep import chain_paths

    # three cells; every steady operator sends the bed into cell 0, so the steady bed of
    # every speed is cell 0, and a step's recorded bed has settled once it is all in cell 0
    to_0 = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    cycle = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    model = SpeedScheduledModel.from_matrices([50.0, 100.0, 200.0], np.stack([to_0] * 3))
    # 4 revolutions each: 50 -> 100 settles after 3, 50 -> 200 never, 100 -> 200 after 1,
    # 100 -> 50 after 2, 200 -> 50 after 4 (in the record's last revolution)
    settles_after = {(50.0, 100.0): 3, (50.0, 200.0): None, (100.0, 200.0): 1,
                     (100.0, 50.0): 2, (200.0, 50.0): 4}
    counts = np.stack([np.stack([cycle] * (k - 1) + [to_0] * (5 - k)) if k else
                       np.stack([cycle] * 4) for k in settles_after.values()]) * 4.0
    model = model.with_steps(list(settles_after), counts)
    targets = {50.0: [100.0, 200.0], 100.0: [50.0, 200.0], 200.0: [50.0, 100.0]}
    # by hand: a bed that has not settled after the step's first revolution is chained after
    # it; one that never settles within the record after every revolution (1 ... 3); a return
    # to the step's origin is a step of its own
    assert sorted(chain_paths(model, targets)) == [
        (50.0, 100.0, 1, 200.0), (50.0, 200.0, 1, 100.0), (50.0, 200.0, 2, 100.0),
        (50.0, 200.0, 3, 100.0), (100.0, 50.0, 1, 200.0), (200.0, 50.0, 1, 100.0)]
    # speeds the sweep does not step to are left out
    assert chain_paths(model, {50.0: [200.0], 200.0: [50.0]}) == []


def test_steps_whose_bed_had_not_settled_are_chained_on_to_the_other_speeds(tmp_path):
    from drumctl import dem
    from drumctl.cells import CellGrid
    from drumctl.markov import step_counts
    from drumctl.step_response import SETTLED_TV
    from drumctl.sweep import parse_chain_name, sweep_files
    from drumctl.trajectory import Trajectory

    scene, speeds, out = tiny_scene(), [60.0, 120.0, 200.0], tmp_path / "sweep"
    lines = []
    kw = dict(segment_revolutions=2, step_revolutions=2, workers=1, progress=False,
              log=lines.append)
    result = run_sweep(scene, speeds, out, **kw)
    assert not result.failed, result.table()
    spr = scene.run.samples_per_revolution
    grid = CellGrid.paper(scene.drum.diameter)
    # by hand: a step has not settled after its first revolution when that revolution's
    # arrivals are farther than SETTLED_TV from the share per cell that the steady run at the
    # new speed counted transitions out of (2 revolutions recorded: chained after 1)
    unsettled = set()
    for a in speeds:
        for b in speeds:
            if a == b:
                continue
            steady = TransitionModel.read(out / f"model_{b:g}rpm.h5").counts.sum(axis=0)
            steady = steady / steady.sum()
            cells = grid.assign(Trajectory.read(out / f"step_{a:g}to{b:g}rpm.h5").cross_section)
            C = step_counts(np.asarray(cells), spr, spr, n_cells=grid.n_cells)
            arrive = C.sum(axis=2)
            tv = 0.5 * np.abs(arrive / arrive.sum(axis=1, keepdims=True) - steady).sum(axis=1)
            if tv[0] > SETTLED_TV:
                unsettled.add((a, b))
    assert unsettled  # a bed of 60 particles is seldom within 0.07 of its steady share
    # one chain per unsettled step, per revolution count below the 2 recorded (1), per other
    # speed its target steps to
    want = {(a, b, 1, c) for a, b in unsettled for c in speeds if c not in (a, b)}
    got = {parse_chain_name(p.name) for p in out.glob("chain_*rpm.h5")}
    assert got == want
    assert {o.key for o in result.chains} == {p.name for p in out.glob("chain_*rpm.h5")}
    # it said what they cost before it ran them: minutes simulated, by hand (per speed 1
    # warm-up, 4 learning and 1 more start-up revolution recorded: 2 in all, as a step run)
    steady = sum((1 + 4 + 1) / w for w in speeds) + sum(2 / b for a in speeds for b in speeds
                                                        if a != b)
    chained = sum(m / b + 2 / c for a, b, m, c in want)
    said = re.search(rf"{len(want)} chained step runs \(steps from beds that had not settled\), "
                     r"(\d+)% of the sweep's simulated time", "\n".join(lines))
    assert said, lines
    # rounded to a whole percent (the share may sit on a rounding boundary)
    assert abs(int(said.group(1)) - 100 * chained / (steady + chained)) <= 0.5 + 1e-9
    a, b, m, c = sorted(want)[0]
    chain = Trajectory.read(out / f"chain_{a:g}to{b:g}x{m}to{c:g}rpm.h5")
    job = next(j for j in result.jobs if j.rpm == a)
    end = dem.Bed.read(sorted((out / "jobs" / job.key).glob("seg_*.bed.h5"))[-1])
    # the DEM continued from the steady bed at a: m revolutions at b, then c
    via = dem.run(scene, bed=end, rpm=b, warmup_revolutions=0, revolutions=m, progress=False)
    np.testing.assert_array_equal(chain.positions[0], via.positions[-1])
    np.testing.assert_array_equal(chain.rpm, c)
    assert chain.n_samples == 2 * spr + 1
    # the folder hands them to the surrogate; a second run finds them finished
    assert {p.name for p, _ in sweep_files(out).chains} == {o.key for o in result.chains}
    again = run_sweep(scene, speeds, out, **kw)
    assert {o.status for o in again.chains} == {"skipped"}
    # chains=False plans none
    assert run_sweep(scene, speeds, out, chains=False, **kw).chains == []


def test_the_sweep_says_what_its_step_runs_cost(tmp_path):
    from drumctl.sweep import STEP_REVOLUTIONS, _step_cost_line

    scene = tiny_scene()
    speeds = [60.0, 120.0, 200.0]
    # simulated minutes of the jobs: warm-up, learning and the start-up revolutions recorded
    # beyond the warm-up (as many in all as a step run)
    revs = STEP_REVOLUTIONS + scene.run.revolutions
    steady = sum(revs / w for w in speeds)
    for step_to, targets in (("all", {60.0: [120.0, 200.0], 120.0: [60.0, 200.0],
                                      200.0: [60.0, 120.0]}),
                             ("neighbours", {60.0: [120.0], 120.0: [60.0, 200.0],
                                             200.0: [120.0]})):
        steps = sum(STEP_REVOLUTIONS / b for bs in targets.values() for b in bs)
        line = _step_cost_line(plan(scene, speeds, tmp_path, step_to=step_to), scene, step_to)
        n = sum(len(bs) for bs in targets.values())
        assert line.startswith(f"{n} step runs ({step_to}), "
                               f"{steps / (steady + steps):.0%} of the sweep's simulated time")
        assert "--no-steps" in line


def test_rerun_skips_finished_jobs(reference_sweep):
    out, _ = reference_sweep
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("model_*.h5")}
    result = run_sweep(tiny_scene(), SPEEDS, out, segment_revolutions=2, workers=1,
                       progress=False, log=lambda line: None)
    assert [j.status for j in result.jobs] == ["skipped", "skipped"]
    assert all(j.wall_time > 0 for j in result.jobs)  # kept from the run that made them
    assert before == {p.name: p.stat().st_mtime_ns for p in out.glob("model_*.h5")}


def test_a_sweep_with_a_shorter_start_up_record_records_it_again(reference_sweep, tmp_path):
    import shutil

    from drumctl.sweep import STEP_REVOLUTIONS
    from drumctl.trajectory import Trajectory

    ref_dir, _ = reference_sweep
    out = tmp_path / "older"
    shutil.copytree(ref_dir, out)
    spr = tiny_scene().run.samples_per_revolution
    # as an older drumctl left it: the first revolution out of the settled bed only
    old = out / f"startup_{SPEEDS[0]:g}rpm.h5"
    Trajectory.read(old, samples=slice(0, spr + 1)).write(old)
    result = run_sweep(tiny_scene(), SPEEDS, out, segment_revolutions=2, workers=1,
                       progress=False, log=lambda line: None)
    assert [j.status for j in result.jobs] == ["done", "skipped"]
    again = Trajectory.read(old)
    assert again.n_samples == STEP_REVOLUTIONS * spr + 1
    np.testing.assert_array_equal(
        again.positions, Trajectory.read(ref_dir / old.name).positions)
    _same_models(ref_dir, out)


def test_sigkill_mid_sweep_then_resume_gives_identical_results(reference_sweep, tmp_path):
    ref_dir, _ = reference_sweep
    out = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_sweep import tiny_scene, SPEEDS
        from drumctl.sweep import run_sweep
        run_sweep(tiny_scene(), SPEEDS, {str(out)!r}, segment_revolutions=2, workers=1,
                  progress=False)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    # Kill once the first speed has at least one finished segment, before the sweep ends.
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if list(out.glob("jobs/*/seg_000.bed.h5")):
            break
        time.sleep(0.05)
    killed = proc.poll() is None
    if killed:
        os.kill(proc.pid, signal.SIGKILL)
    output = proc.communicate()[0].decode(errors="replace")
    assert killed, f"the sweep ended before it could be killed:\n{output}"
    # Nothing half-written may read as complete: every model file present must read back.
    for path in out.glob("model_*.h5"):
        TransitionModel.read(path)
    result = run_sweep(tiny_scene(), SPEEDS, out, segment_revolutions=2, workers=1,
                       progress=False, log=lambda line: None)
    assert not result.failed, result.table()
    _same_models(ref_dir, out)


def test_dask_local_cluster_matches_local_processes(reference_sweep, tmp_path):
    pytest.importorskip("distributed")
    ref_dir, _ = reference_sweep
    out = tmp_path / "dask"
    result = run_sweep(tiny_scene(), SPEEDS, out, segment_revolutions=2, workers=2,
                       dask="local", progress=False, log=lambda line: None)
    assert not result.failed, result.table()
    _same_models(ref_dir, out)


def test_one_failing_speed_does_not_stop_the_others(tmp_path, monkeypatch):
    import drumctl.sweep as sweep

    real = sweep._run_job

    def flaky(spec):
        if spec.rpm == 200.0:
            raise RuntimeError("simulated failure at 200 rpm")
        return real(spec)

    monkeypatch.setattr(sweep, "_run_job", flaky)
    result = run_sweep(tiny_scene(), SPEEDS, tmp_path, segment_revolutions=2, workers=1,
                       progress=False, log=lambda line: None)
    assert [j.status for j in result.jobs] == ["done", "failed"]
    assert "simulated failure at 200 rpm" in result.table()
    index = read_index(tmp_path)
    assert index["jobs"][1]["status"] == "failed"


def test_a_job_stopped_as_it_creates_a_temporary_leaves_none_in_its_worker(tmp_path,
                                                                            monkeypatch):
    # a worker process outlives its job, so the exit of the process cannot clean up after it
    import drumctl.sweep as sweep
    from drumctl.store import atomic_write_text

    real_close = os.close

    def close(fd):  # the stop signal handled as the temporary's open returns
        monkeypatch.setattr(os, "close", real_close)
        real_close(fd)
        raise KeyboardInterrupt

    def job(spec):
        monkeypatch.setattr(os, "close", close)
        atomic_write_text(tmp_path / "model_60rpm.h5", "model")

    monkeypatch.setattr(sweep, "_run_job", job)
    with pytest.raises(KeyboardInterrupt):
        sweep.run_job(None)
    assert list(tmp_path.iterdir()) == []


def test_corrupt_truncated_future_files_are_named(reference_sweep, tmp_path):
    ref_dir, _ = reference_sweep
    data = (ref_dir / "model_60rpm.h5").read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(StoreError, match="cut.h5"):
        TransitionModel.read(cut)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(os.urandom(4096))
    with pytest.raises(StoreError, match="junk.h5"):
        TransitionModel.read(junk)
    (tmp_path / "index.json").write_text("{not json")
    with pytest.raises(StoreError, match="damaged sweep index"):
        read_index(tmp_path)
    (tmp_path / "index.json").write_text(json.dumps({"kind": "sweep", "version": 99}))
    with pytest.raises(StoreError, match="newer"):
        read_index(tmp_path)


def test_rpm_parsing_and_plan_errors(tmp_path):
    assert parse_rpm_range("10:320:20")[-1] == 310
    assert parse_rpm_range("10:70:20") == [10, 30, 50, 70]
    assert parse_rpm_list("40,150, 210") == [40, 150, 210]
    with pytest.raises(ValidationError, match="START:STOP:STEP"):
        parse_rpm_range("10:5:1")
    with pytest.raises(ValidationError, match="rpm"):
        plan(tiny_scene(), [-5.0], tmp_path)
    with pytest.raises(ValidationError, match="segment_revolutions"):
        plan(tiny_scene(), [10.0], tmp_path, segment_revolutions=0)
    with pytest.raises(ValidationError, match=r"rpm = 1e\+07 with \[run\] samples_per_rev"):
        plan(tiny_scene(), [10.0, 1e7], tmp_path)
    keys = {s.key for s in plan(tiny_scene(), [10.0, 20.0], tmp_path)}
    assert len(keys) == 2


def test_index_of_another_shape_and_clashing_speeds(tmp_path):
    (tmp_path / "index.json").write_text("[1, 2]")
    with pytest.raises(StoreError, match="not a drumctl sweep index"):
        read_index(tmp_path)
    with pytest.raises(ValidationError, match="too close"):
        plan(tiny_scene(), [100.0001, 100.0002], tmp_path)


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:  # not Linux
        return []


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state in ("Z", "X")  # a zombie computes nothing


def _sweep_process(out: Path, scene_file: Path):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1]), MPLBACKEND="Agg")
    return subprocess.Popen(
        [sys.executable, "-m", "drumctl.cli", "sweep", str(scene_file), "--rpm-list",
         ",".join(f"{r:g}" for r in SPEEDS), "--segment", "2", "--workers", "2", "-o", str(out),
         "--no-progress"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(proc, pattern: str, out: Path, timeout=240.0) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if list(out.glob(pattern)):
            return True
        time.sleep(0.05)
    return False


def test_two_worker_sweep_killed_then_stopped_then_resumed_gives_identical_results(
        reference_sweep, tmp_path):
    ref_dir, _ = reference_sweep
    out = tmp_path / "sweep"
    scene_file = tiny_scene().write_toml(tmp_path / "tiny.toml")

    # SIGKILL of the command once a first segment is checkpointed: its workers die with it
    proc = _sweep_process(out, scene_file)
    assert _wait_for(proc, "jobs/*/seg_000.bed.h5", out), proc.communicate()
    workers = [c for c in _children(proc.pid) if not _gone(c)]
    proc.kill()
    proc.communicate(timeout=60)
    deadline = time.time() + 60
    while time.time() < deadline and not all(_gone(w) for w in workers):
        time.sleep(0.1)
    assert all(_gone(w) for w in workers), "sweep workers outlived their killed parent"
    for path in out.glob("model_*.h5"):
        TransitionModel.read(path)  # nothing half-written reads as complete

    # SIGTERM of a resumed run at its next checkpoint: the running jobs are told to stop
    # rather than waited for (had they been waited for, both speeds would have finished)
    done = set(out.glob("jobs/*/seg_*.bed.h5"))
    proc = _sweep_process(out, scene_file)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None and \
            set(out.glob("jobs/*/seg_*.bed.h5")) <= done:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, (stdout, stderr)
    assert "told to stop (not waited for)" in stdout
    assert stderr.strip().splitlines()[-1] == ("drumctl sweep: stopped by SIGTERM; finished "
                                               "files are kept, temporary files removed")
    assert "Traceback" not in stderr
    assert len(list(out.glob("model_*.h5"))) < len(SPEEDS)
    assert not list(out.rglob("*.drumctl.tmp"))
    for path in out.glob("model_*.h5"):
        TransitionModel.read(path)

    result = run_sweep(tiny_scene(), SPEEDS, out, segment_revolutions=2, workers=1,
                       progress=False, log=lambda line: None)
    assert not result.failed, result.table()
    _same_models(ref_dir, out)


def test_sweep_command_checks_its_flags_before_it_starts(tmp_path, capsys):
    from drumctl.cli import main

    scene_file = tiny_scene().write_toml(tmp_path / "tiny.toml")
    base = ["sweep", str(scene_file), "-o", str(tmp_path / "out")]
    top = 60.0 / (10 * tiny_scene().time_step * 4)  # 10 steps between samples, 4 per rev
    for extra, message in (
        (["--rpm-list", "1e7"], "--rpm/--rpm-list = 1e+07 with [run] samples_per_revolution = 4 "
                                "puts"),
        (["--rpm-list", "60", "--segment", "0"], "--segment = 0 is not allowed"),
        (["--rpm-list", "60", "--workers", "0"], "--workers = 0 is not allowed"),
        (["--rpm-list", "60", "--settle", "-1"], "--settle = -1 is not allowed"),
        (["--rpm-list", "60", "--revolutions", "0"], "--revolutions = 0 is not allowed"),
        (["--rpm-list", "60", "--grid", "hex:3"], "--grid 'hex:3' is not understood"),
        (["--rpm-list", "-5"], "--rpm/--rpm-list: -5 rpm is not allowed"),
        (["--rpm-list", "60", "--cdi-halfwidth=-2%"], "--cdi-halfwidth '-2%' is not allowed"),
        (["--rpm-list", "60", "--max-revolutions", "9"], "give --cdi-halfwidth too"),
        (["--rpm-list", "60", "--cdi-halfwidth", "0.2", "--max-revolutions", "2"],
         "--max-revolutions = 2 is not allowed: it must be >= the 4 learning"),
    ):
        assert main(base + extra) == 1
        err = capsys.readouterr().err
        assert message in err, err
    assert main(base + ["--rpm-list", "1e7"]) == 1
    named = float(capsys.readouterr().err.split("use --rpm/--rpm-list <= ")[1].split(",")[0])
    assert 0.999 * top <= named <= top  # the largest allowed speed, rounded down
    assert list(tmp_path.iterdir()) == [scene_file]  # nothing made, not even the folder


@pytest.mark.parametrize("flag, key", [("--no-chains", "chains"),
                                       ("--no-startup-refinement", "refine_startups")])
def test_opt_out_flags_reach_the_sweep(tmp_path, monkeypatch, capsys, flag, key):
    from drumctl import sweep
    from drumctl.cli import main
    from drumctl.errors import DrumctlError

    seen = []

    def stop(*args, **kwargs):
        seen.append(kwargs[key])
        raise DrumctlError("stopped here")

    monkeypatch.setattr(sweep, "run_sweep", stop)
    scene_file = tiny_scene().write_toml(tmp_path / "tiny.toml")
    for extra in ([], [flag]):
        assert main(["sweep", str(scene_file), "--rpm-list", "60", "-o",
                     str(tmp_path / f"out{len(extra)}")] + extra) == 1
    assert seen == [True, False]
    assert "stopped here" in capsys.readouterr().err


def _revolution_end_beds(traj, grid):
    # the share per cell of the particles at the end of each revolution, among those inside
    # the grid at its start and its end (the particles a start-up's counts follow)
    spr = traj.samples_per_revolution
    cells = np.asarray(grid.assign(traj.cross_section, drop_outside=True))
    out = []
    for j in range((traj.n_samples - 1) // spr):
        a, b = cells[j * spr], cells[(j + 1) * spr]
        inside = (a >= 0) & (b >= 0)
        out.append(np.bincount(b[inside], minlength=grid.n_cells) / inside.sum())
    return np.array(out)


def test_sweep_adds_start_ups_where_neighbouring_start_ups_differ(reference_sweep, tmp_path):
    from drumctl import dem
    from drumctl.cells import CellGrid
    from drumctl.sweep import STARTUP_SPACING, STARTUP_TV, startup_beds, sweep_files
    from drumctl.trajectory import Trajectory

    out, result = reference_sweep
    scene = tiny_scene()
    grid = CellGrid.paper(scene.drum.diameter)
    spacing = STARTUP_SPACING * scene.critical_rpm
    beds = {w: _revolution_end_beds(Trajectory.read(out / f"startup_{w:g}rpm.h5"), grid)
            for w in SPEEDS}
    for w in SPEEDS:  # what the sweep compares: the bed at the end of each revolution
        np.testing.assert_allclose(
            startup_beds(Trajectory.read(out / f"startup_{w:g}rpm.h5"), grid), beds[w],
            atol=1e-12)
    # the rule by hand: split a gap at its middle while the beds at its ends differ by more
    # than STARTUP_TV after some revolution and its halves are at least `spacing` wide
    gaps, expected = [tuple(SPEEDS)], []
    while gaps:
        a, b = gaps.pop()
        mid = (a + b) / 2.0
        differ = np.abs(beds[a] - beds[b]).sum(axis=1).max() / 2.0 > STARTUP_TV
        if differ and mid - a >= spacing:
            run = dem.run(scene, bed=dem.Bed.read(next(out.glob("bed_*.h5"))), rpm=mid,
                          warmup_revolutions=0, revolutions=4, progress=False)
            beds[mid] = _revolution_end_beds(run, grid)
            expected.append(mid)
            gaps += [(a, mid), (mid, b)]
            # the recorded start-up is the DEM run out of the settled bed at that speed
            recorded = Trajectory.read(out / f"startup_{mid:g}rpm.h5")
            np.testing.assert_array_equal(recorded.positions, run.positions)
    assert expected, "the tiny drum's start-ups at 60 and 200 rpm differ: a case to split"
    assert sorted(o.rpm for o in result.startups) == sorted(expected)
    assert all(o.status == "done" for o in result.startups)
    # a surrogate built from the folder uses them, in rpm order
    found = [Trajectory.read(p) for p in sweep_files(out).startup]
    assert [float(t.rpm[0]) for t in found] == sorted(SPEEDS + expected)
    # a rerun finds them finished; without refinement none are run
    again = run_sweep(scene, SPEEDS, out, segment_revolutions=2, workers=1, progress=False,
                      log=lambda line: None)
    assert {o.status for o in again.startups} == {"skipped"}
    assert run_sweep(scene, SPEEDS, out, segment_revolutions=2, workers=1, progress=False,
                     refine_startups=False, log=lambda line: None).startups == []


def test_a_failed_start_up_run_is_reported_and_resumes(reference_sweep, tmp_path, monkeypatch):
    import shutil

    from drumctl import sweep

    out, result = reference_sweep
    folder = tmp_path / "copy"
    shutil.copytree(out, folder)
    added = sorted(o.rpm for o in result.startups)
    for w in added:
        (folder / f"startup_{w:g}rpm.h5").unlink()

    def broken(spec):
        raise RuntimeError(f"no start-up at {spec.rpm:g} rpm")

    monkeypatch.setattr(sweep, "_run_startup", broken)
    lines = []
    failed = run_sweep(tiny_scene(), SPEEDS, folder, segment_revolutions=2, workers=1,
                       progress=False, log=lines.append)
    assert [o.rpm for o in failed.failed] == [added[len(added) // 2]]  # the first midpoint
    assert any("FAILED" in line and "no start-up at" in line for line in lines)
    assert [j.status for j in failed.jobs] == ["skipped", "skipped"]  # the speeds are kept
    monkeypatch.undo()
    again = run_sweep(tiny_scene(), SPEEDS, folder, segment_revolutions=2, workers=1,
                      progress=False, log=lambda line: None)
    assert not again.failed and sorted(o.rpm for o in again.startups) == added


def test_start_up_refinement_splits_only_gaps_that_differ_and_are_wide_enough():
    from drumctl.sweep import startup_refinement

    e = np.eye(3)
    same = np.stack([e[0], e[0]])
    lifted = np.stack([e[0], 0.8 * e[0] + 0.2 * e[1]])  # 0.2 apart from `same` in revolution 2
    near = np.stack([e[0], 0.95 * e[0] + 0.05 * e[1]])  # 0.05 apart from `same`
    beds = {40.0: same, 60.0: near, 100.0: same, 180.0: lifted, 190.0: same}
    # 40-60 and 60-100 are within the distance; 100-180 differs and is split; 180-190
    # differs but its halves (5 rpm) are narrower than the spacing
    assert startup_refinement(beds, spacing=10.0, tv=0.1) == [140.0]
    assert startup_refinement(beds, spacing=10.0, tv=0.01) == [50.0, 80.0, 140.0]
    assert startup_refinement(beds, spacing=5.0, tv=0.1) == [140.0, 185.0]
    # beds compared over the revolutions both have
    assert startup_refinement({100.0: same[:1], 180.0: lifted}, spacing=10.0, tv=0.1) == []


def test_sweep_files_keep_the_speeds_asked_for_and_the_start_ups_between(tmp_path):
    from drumctl.sweep import sweep_files

    names = ["model_60rpm.h5", "model_120rpm.h5", "model_200rpm.h5", "startup_60rpm.h5",
             "startup_90rpm.h5", "startup_120rpm.h5", "startup_200rpm.h5", "startup_250rpm.h5",
             "step_60to200rpm.h5", "step_200to60rpm.h5", "step_60to120rpm.h5",
             "chain_60to200x1to120rpm.h5", "chain_120to200x1to60rpm.h5",
             "chain_200to60x2to200rpm.h5", "notes.txt"]
    for name in names:
        (tmp_path / name).touch()
    found = sweep_files(tmp_path, [200.0, 60.0])
    assert [p.name for p in found.models] == ["model_60rpm.h5", "model_200rpm.h5"]
    # every start-up within the speeds asked for, the unasked identified speed's included
    assert [p.name for p in found.startup] == ["startup_60rpm.h5", "startup_90rpm.h5",
                                               "startup_120rpm.h5", "startup_200rpm.h5"]
    assert [(p.name, a) for p, a in found.steps] == [("step_200to60rpm.h5", 200.0),
                                                     ("step_60to200rpm.h5", 60.0)]
    assert [(p.name, c) for p, c in found.chains] == [("chain_200to60x2to200rpm.h5",
                                                       (200.0, 60.0, 2))]
    everything = sweep_files(tmp_path)
    assert len(everything.models) == 3 and len(everything.steps) == 3
    assert len(everything.chains) == 3 and len(everything.startup) == 4
    with pytest.raises(ValidationError, match="no identified speed"):
        sweep_files(tmp_path, [75.0])


def test_a_learning_window_that_began_before_the_bed_settled_is_named():
    from drumctl.sweep import drift_warning

    text = drift_warning(210.0, {"warmup_drift": 0.54})
    assert "at 210 rpm the bed had not settled" in text and "0.54" in text
    assert "--warmup" in text
    assert drift_warning(40.0, {"warmup_drift": 0.01}) is None
    assert drift_warning(40.0, {"warmup_drift": float("nan")}) is None
    assert drift_warning(40.0, {}) is None


def test_settling_adds_warm_up_until_the_share_on_the_wall_stops_changing():
    from drumctl.kinematics import DRIFT_LIMIT, settled

    assert not settled([0.45])  # one revolution says nothing yet
    assert not settled([0.08, 0.45, 0.82])  # locking onto the wall
    assert settled([0.82, 0.97, 0.98])
    assert settled([0.33, 0.33 + 0.4 * DRIFT_LIMIT])
    assert not settled([0.33, 0.33 + 0.6 * DRIFT_LIMIT])


def test_a_sweep_with_settling_records_what_it_added(tmp_path):
    scene = tiny_scene().updated(run={"warmup_revolutions": 3})
    out = tmp_path / "s"
    result = run_sweep(scene, [90.0], out, segment_revolutions=2, step_revolutions=0,
                       settle_revolutions=2, workers=1, progress=False, log=lambda *_: None)
    job = result.jobs[0]
    record = json.loads((out / "jobs" / job.key / "settle.json").read_text())
    assert 0 <= record["added_revolutions"] <= 2
    assert job.summary["settle_revolutions"] == record["added_revolutions"]
    # what was measured: the scene's warm-up after the start-up revolution, then the added ones
    n = scene.run.warmup_revolutions - 1 + record["added_revolutions"]
    assert len(record["co_rotating_per_revolution"]) == n
    # a finished job resumed by a later run reports what it added, as the run that did it
    again = run_sweep(scene, [90.0], out, segment_revolutions=2, step_revolutions=0,
                      settle_revolutions=2, workers=1, progress=False, log=lambda *_: None)
    assert again.jobs[0].status == "skipped"
    assert again.jobs[0].summary == job.summary
    # settling is part of the job: another key than the same sweep without it
    plain = plan(scene, [90.0], out, segment_revolutions=2, step_revolutions=0)
    assert plain[0].key != job.key
    with pytest.raises(ValidationError, match="settle_revolutions needs velocities"):
        plan(scene, [90.0], out, velocities=False, settle_revolutions=2)


def test_settling_goes_on_from_the_recorded_start_up_revolutions(tmp_path):
    from drumctl import dem
    from drumctl.kinematics import regime_meta

    # 3 warm-up revolutions, 2 of them in the start-up record (step runs of 2 revolutions);
    # at 30 rpm the share on the wall differs from one of them to the next
    scene = tiny_scene().updated(run={"warmup_revolutions": 3})
    out = tmp_path / "s"
    result = run_sweep(scene, [30.0], out, segment_revolutions=2, step_revolutions=2,
                       chains=False, settle_revolutions=2, workers=1, progress=False,
                       log=lambda *_: None)
    job = result.jobs[0]
    record = json.loads((out / "jobs" / job.key / "settle.json").read_text())
    # the shares settling reads: every warm-up revolution after the first, measured on one
    # uninterrupted run from rest
    bed = dem.Bed.read(next(out.glob("bed_*.h5")))
    n = scene.run.warmup_revolutions + record["added_revolutions"]
    whole = dem.run(scene, bed=bed, rpm=30.0, warmup_revolutions=0, revolutions=n,
                    velocities=True, progress=False)
    expected = regime_meta(whole)["co_rotating_per_revolution"][1:]
    np.testing.assert_allclose(record["co_rotating_per_revolution"], expected, rtol=1e-12)


def test_a_sweep_learns_until_the_cdi_is_known_or_stops_at_the_cap_and_says_so(tmp_path):
    scene = tiny_scene().updated(run={"revolutions": 2})
    lines = []
    # a target no run of this size meets: learning goes on to the cap, a segment at a time
    out = tmp_path / "cap"
    result = run_sweep(scene, [90.0], out, segment_revolutions=2, step_revolutions=0,
                       cdi_target="1e-6", max_revolutions=5, workers=1, progress=False,
                       log=lines.append)
    job = result.jobs[0]
    assert job.summary["learning_revolutions"] == 5
    assert sorted(p.name for p in (out / "jobs" / job.key).glob("seg_*[0-9].h5")) == [
        "seg_000.h5", "seg_001.h5", "seg_002.h5"]  # 2 + 2 + the last 1 up to the cap
    assert job.summary["cdi_target_met"] is False
    model = TransitionModel.read(job.result_path)
    assert model.meta["n_samples"] == 5 * scene.run.samples_per_revolution + 1
    warning = next(line for line in lines if line.startswith("warning: at 90 rpm the CDI"))
    assert f"+- {job.summary['cdi_halfwidth']:.3f} after the cap of 5" in warning
    assert "target was +- 1e-06" in warning
    # a target any run meets: the scene's revolutions only, no warning
    lines.clear()
    easy = run_sweep(scene, [90.0], tmp_path / "easy", segment_revolutions=2,
                     step_revolutions=0, cdi_target="1000%", workers=1, progress=False,
                     log=lines.append).jobs[0]
    assert easy.summary["learning_revolutions"] == 2 and easy.summary["cdi_target_met"]
    assert not any(line.startswith("warning") for line in lines)
    # the target is part of the job: another key than the same sweep without it
    assert plan(scene, [90.0], out, step_revolutions=0)[0].key != job.key
    with pytest.raises(ValidationError, match="max_revolutions = 1 is not allowed"):
        plan(scene, [90.0], out, cdi_target="0.1", max_revolutions=1)
    with pytest.raises(ValidationError, match="give cdi_target too"):
        plan(scene, [90.0], out, max_revolutions=10)
