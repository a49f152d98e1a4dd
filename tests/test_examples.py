"""The gallery's examples run on their small scenes and write what they say they write."""

import csv
import math
import re
import runpy
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(name, out, monkeypatch, capsys) -> str:
    monkeypatch.setattr(sys, "argv", [str(EXAMPLES / name), str(out)])
    runpy.run_path(str(EXAMPLES / name), run_name="__main__")
    return capsys.readouterr().out


def test_every_example_is_tested():
    tested = {"first_drum.py", "bed_movie.py", "own_data.py", "speed_sweep.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_first_drum(tmp_path, monkeypatch, capsys):
    out = _run("first_drum.py", tmp_path, monkeypatch, capsys)
    m = re.search(r"CDI (\d+\.\d\d) \[(\d+\.\d\d), (\d+\.\d\d)\] \(95 %\)", out)
    assert m, out
    value, low, high = map(float, m.groups())
    assert low <= value <= high
    for png in ("bed.png", "u1.png"):
        assert (tmp_path / png).stat().st_size > 1000


def test_bed_movie(tmp_path, monkeypatch, capsys):
    from PIL import Image

    _run("bed_movie.py", tmp_path, monkeypatch, capsys)
    # one revolution at 12 samples per revolution: 13 samples, each a frame and a .vtp file
    for gif in ("bed.gif", "mixing.gif"):
        with Image.open(tmp_path / gif) as im:
            assert im.n_frames == 13
    entries = ET.parse(tmp_path / "vtk" / "bed.pvd").getroot().findall(".//DataSet")
    assert len(entries) == 13


def test_own_data_finds_the_rotation(tmp_path, monkeypatch, capsys):
    out = _run("own_data.py", tmp_path, monkeypatch, capsys)
    # the bed turns 2 pi / 10 per step; the slowest rotating mode of P turns by about that
    omega = float(re.search(r"\|omega\| = ([\d.]+)", out).group(1))
    assert omega == pytest.approx(2 * math.pi / 10, abs=0.03)
    for png in ("u1.png", "eigenvalues.png"):
        assert (tmp_path / png).stat().st_size > 1000


def test_speed_sweep(tmp_path, monkeypatch, capsys):
    out = _run("speed_sweep.py", tmp_path, monkeypatch, capsys)
    assert "SpeedScheduledModel(3 speeds" in out and "schedule (rpm):" in out
    with open(tmp_path / "schedule.csv") as fh:
        rows = list(csv.reader(fh))
    assert len(rows) == 1 + 8  # a header and the horizon's 8 revolutions
    assert (tmp_path / "cdi_vs_rpm.png").stat().st_size > 1000
