"""studies/paper/reproduce.py on a tiny drum: killed, stopped, resumed, the same results."""

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from test_sweep import tiny_scene  # noqa: E402

REPO = Path(__file__).parents[1]
STUDY = REPO / "studies" / "paper" / "reproduce.py"


def _args(out: Path, scene_file: Path) -> list[str]:
    # one speed asked for; the study adds the four of the paper's Fig. 4
    return ["--out", str(out), "--scene", str(scene_file), "--rpm-list", "150",
            "--revolutions", "2", "--warmup", "1", "--workers", "1", "--no-progress"]


def _main(argv) -> int:
    spec = importlib.util.spec_from_file_location("reproduce", STUDY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main(argv)


def _process(argv):
    env = dict(os.environ, PYTHONPATH=str(REPO), MPLBACKEND="Agg")
    return subprocess.Popen([sys.executable, str(STUDY), *argv], env=env, cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _until_new(proc, out: Path, before: set, timeout=300.0) -> bool:
    """Wait for a checkpoint not in ``before``; False if the process ended first."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if set(out.glob("sweep/jobs/*/seg_*.bed.h5")) - before:
            return True
        time.sleep(0.05)
    return False


def _rows(out: Path) -> str:
    """The per-speed results without their wall times, as text (NaN equals NaN there)."""
    rows = json.loads((out / "results.json").read_text())["speeds"]
    return json.dumps([{k: v for k, v in r.items() if k != "wall_time"} for r in rows],
                      sort_keys=True)


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    return tiny_scene().write_toml(tmp_path_factory.mktemp("scene") / "tiny.toml")


def test_paper_study_killed_then_stopped_then_resumed_gives_the_same_results(tmp_path,
                                                                             scene_file):
    ref, out = tmp_path / "ref", tmp_path / "cut"
    assert _main(_args(ref, scene_file)) == 0
    assert len(json.loads(_rows(ref))) == 4

    proc = _process(_args(out, scene_file))
    assert _until_new(proc, out, set()), proc.communicate()
    proc.kill()
    proc.communicate(timeout=60)
    # a killed process cannot remove the temporary it was writing; a stopped one must
    left_by_kill = set(out.rglob("*.drumctl.tmp"))

    proc = _process(_args(out, scene_file))
    assert _until_new(proc, out, set(out.glob("sweep/jobs/*/seg_*.bed.h5"))), \
        proc.communicate()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == ("reproduce.py: stopped (SIGTERM); finished speeds "
                                            "are kept and resume on the next run")
    assert set(out.rglob("*.drumctl.tmp")) <= left_by_kill
    assert not (out / "results.json").exists()

    assert _main(_args(out, scene_file)) == 0
    assert _rows(out) == _rows(ref)
