"""The main job end to end on a tiny drum: every stage runs and the report links its figures,
including the bed in every observed regime; killed or stopped half-way, it resumes to the same
results; the command takes the user's own scene."""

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

sys.path.insert(0, str(Path(__file__).parent))

from test_sweep import tiny_scene  # noqa: E402

from drumctl import quickstart as qs  # noqa: E402
from drumctl.cli import main  # noqa: E402
from drumctl.quickstart import quick_speeds, quickstart  # noqa: E402
from drumctl.scene import Scene  # noqa: E402

SPEEDS = (60.0, 150.0, 250.0)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("quickstart")
    report = quickstart(out, scene=tiny_scene(), speeds=SPEEDS, workers=1, progress=False,
                        log=lambda line: None, command="drumctl quickstart x")
    return out, report


def test_quickstart_pipeline_on_a_tiny_drum(reference):
    tmp_path, report = reference
    text = report.read_text()
    for section in ("Identified operators", "The bed in each regime", "Surrogate",
                    "designed speed schedule", "Run time"):
        assert section in text
    for image in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (tmp_path / image).stat().st_size > 1000, image
    assert "(beds.png)" in text
    # one snapshot per regime the sweep observed, each at a speed that showed it
    from drumctl.sweep import read_index

    observed = {j["rpm"]: j["summary"]["regime"] for j in read_index(tmp_path / "sweep")["jobs"]}
    shown = re.findall(r"(\w+) at (\d+) rpm", text.split("## The bed in each regime")[1]
                       .split("\n\n")[1])
    assert sorted(lab for lab, _ in shown) == sorted(set(observed.values()) - {"unknown"})
    for lab, rpm in shown:
        assert observed[float(rpm)] == lab
    assert (tmp_path / "surrogate.h5").exists()
    # the sweep's start-up revolutions give the surrogate its start-up operator
    from drumctl.surrogate import SpeedScheduledModel

    model = SpeedScheduledModel.read(tmp_path / "surrogate.h5")
    assert model.startup is not None and set(SPEEDS) <= set(model.startup.rpms.tolist())
    between = sorted(set(model.startup.rpms.tolist()) - set(SPEEDS))
    assert all(SPEEDS[0] < w < SPEEDS[-1] for w in between)
    assert "start-up operator" in text and "--from-rest" in text
    if between:  # the tiny drum's start-ups differ between its speeds
        assert f"at {len(between)} speeds between them" in text
    assert "the scene's own (4 learning revolutions" in text and "SHORT RUNS" not in text
    assert "Reproduce: `drumctl quickstart x`" in text


def _quickstart_process(out: Path):
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_sweep import tiny_scene
        from drumctl.quickstart import quickstart
        from drumctl.signals import Terminated, stop_on_signals
        try:
            with stop_on_signals():  # as the drumctl command does
                quickstart({str(out)!r}, scene=tiny_scene(), speeds={SPEEDS!r}, workers=1,
                           progress=False)
        except Terminated as exc:
            sys.exit(exc.exit_status)
    """)
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1]), MPLBACKEND="Agg")
    return subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _when(proc, ready, timeout=300.0) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if ready():
            return True
        time.sleep(0.05)
    return False


def _every_finished_file_reads(out: Path):
    import h5py

    from drumctl.dem import Bed
    from drumctl.markov import TransitionModel
    from drumctl.store import attr_text
    from drumctl.surrogate import SpeedScheduledModel
    from drumctl.trajectory import Trajectory

    readers = {"trajectory": Trajectory.read, "transition_model": TransitionModel.read,
               "surrogate": SpeedScheduledModel.read, "bed": Bed.read}
    for path in out.rglob("*.h5"):
        with h5py.File(path, "r") as fh:
            kind = attr_text(fh.attrs["drumctl_kind"])
        readers[kind](path)


def test_quickstart_killed_then_stopped_then_resumed_gives_the_same_results(reference,
                                                                            tmp_path):
    from drumctl.markov import TransitionModel
    from drumctl.surrogate import SpeedScheduledModel

    ref, _ = reference
    out = tmp_path / "qs"
    # SIGKILL once the first segment of the first speed is checkpointed
    proc = _quickstart_process(out)
    assert _when(proc, lambda: list(out.glob("sweep/jobs/*/seg_000.bed.h5"))), \
        proc.communicate()
    proc.kill()
    proc.communicate(timeout=60)
    _every_finished_file_reads(out)
    # a killed process cannot remove the temporary it was writing; a stopped one must
    left_by_kill = set(out.rglob("*.drumctl.tmp"))
    # SIGTERM of the resumed run once its first speed is finished
    proc = _quickstart_process(out)
    assert _when(proc, lambda: list(out.glob("sweep/model_*.h5"))), proc.communicate()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert set(out.rglob("*.drumctl.tmp")) <= left_by_kill
    assert not (out / "report.md").exists()
    _every_finished_file_reads(out)

    report = quickstart(out, scene=tiny_scene(), speeds=SPEEDS, workers=1, progress=False,
                        log=lambda line: None)
    assert report.exists()
    for rpm in SPEEDS:
        a = TransitionModel.read(ref / "sweep" / f"model_{rpm:g}rpm.h5")
        b = TransitionModel.read(out / "sweep" / f"model_{rpm:g}rpm.h5")
        np.testing.assert_array_equal(a.counts, b.counts)
    a, b = (SpeedScheduledModel.read(d / "surrogate.h5") for d in (ref, out))
    np.testing.assert_array_equal(a.P_stack, b.P_stack)
    np.testing.assert_array_equal(a.startup.counts, b.startup.counts)
    # the tiny drum's schedule design may fail (then both runs say so and write no CSV)
    csv = [d / "schedule.csv" for d in (ref, out)]
    assert csv[0].exists() == csv[1].exists()
    if csv[0].exists():
        assert csv[0].read_text() == csv[1].read_text()


def test_quick_speeds_keep_the_froude_number():
    # critical speed ~ 1/sqrt(diameter): a drum 4x as wide turns half as fast
    wide = Scene.paper().updated(drum={"diameter": 0.4})
    assert quick_speeds(wide) == tuple(r / 2 for r in qs.QUICK_SPEEDS)
    assert quick_speeds(Scene.paper()) == qs.QUICK_SPEEDS


def test_default_speeds_follow_the_scene(tmp_path, monkeypatch):
    """Without speeds, the sweep runs the quick speeds of the scene it is given."""
    import drumctl.sweep

    class StopSweepError(Exception):
        pass

    def fake_sweep(scene, speeds, *args, **kwargs):
        raise StopSweepError(scene, speeds)

    monkeypatch.setattr(drumctl.sweep, "run_sweep", fake_sweep)
    wide = Scene.paper().updated(drum={"diameter": 0.4})
    with pytest.raises(StopSweepError) as info:
        quickstart(tmp_path, scene=wide, progress=False, log=lambda line: None)
    assert info.value.args == (wide, quick_speeds(wide))
    with pytest.raises(StopSweepError) as info:
        quickstart(tmp_path, progress=False, log=lambda line: None)
    assert info.value.args[1] == qs.QUICK_SPEEDS


def test_cli_quickstart_takes_a_scene(tmp_path, monkeypatch, capsys):
    with pytest.raises(SystemExit):
        main(["quickstart", "--help"])
    assert "SCENE.toml" in capsys.readouterr().out
    calls = []
    monkeypatch.setattr(qs, "quickstart", lambda out, **kw: calls.append((out, kw)) or
                        Path(out) / "report.md")
    scene = Scene.paper().updated(drum={"diameter": 0.4})
    path = tmp_path / "wide.toml"
    path.write_text(scene.to_toml())
    assert main(["quickstart", str(path), "-o", str(tmp_path / "q")]) == 0
    out, kw = calls[-1]
    assert kw["scene"] == Scene.from_toml(path) and kw["speeds"] is None
    assert kw["command"] == f"drumctl quickstart {path}"
    assert main(["quickstart", "-o", str(tmp_path / "q"), "--rpm-list", "40,90"]) == 0
    assert calls[-1][1]["scene"] is None and calls[-1][1]["speeds"] == [40.0, 90.0]
    capsys.readouterr()
    assert main(["quickstart", str(path), "--full"]) == 1
    assert "--full" in capsys.readouterr().err
    assert main(["quickstart", str(tmp_path / "missing.toml")]) == 1
    assert "missing.toml" in capsys.readouterr().err
