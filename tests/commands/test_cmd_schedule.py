"""drumctl schedule, in-process."""

from __future__ import annotations

import numpy as np
import pytest

from drumctl.testing import synthetic_surrogate


@pytest.fixture(scope="module")
def model():
    return synthetic_surrogate()


def test_cli_writes_schedule_trajectory_and_plot(tmp_path, model):
    from drumctl.cli import main
    from drumctl.store import open_h5

    path = tmp_path / "sur.h5"
    model.write(path)
    out = tmp_path / "out"
    rc = main(["schedule", str(path), "--from-rpm", "40", "--to-regime", "cataracting",
               "--horizon", "20", "--max-ramp", "20", "-o", str(out)])
    assert rc == 0
    lines = (out / "schedule.csv").read_text().splitlines()
    assert lines[0].startswith("revolution,rpm") and len(lines) == 21
    rpm = np.array([float(x.split(",")[1]) for x in lines[1:]])
    assert np.abs(np.diff(np.concatenate([[40.0], rpm]))).max() <= 20.0 + 1e-4
    with open_h5(out / "predicted.h5", "schedule") as fh:
        assert fh["states"].shape == (21, 88, 1)
        assert fh.attrs["held_from"] >= 0
    assert (out / "schedule.png").stat().st_size > 1000


def test_cli_unreachable_target_exits_1_and_keeps_closest(tmp_path, model, capsys):
    from drumctl.cli import main

    path = tmp_path / "sur.h5"
    model.write(path)
    out = tmp_path / "out"
    rc = main(["schedule", str(path), "--from-rpm", "40", "--to-regime", "cataracting",
               "--horizon", "3", "--max-ramp", "20", "--method", "milp", "--norm", "l1",
               "--no-plot", "-o", str(out)])
    assert rc == 1
    assert "binding constraint" in capsys.readouterr().err
    assert (out / "closest_schedule.csv").exists()
    rc = main(["schedule", str(path), "--from-rpm", "40", "--to-regime", "sideways",
               "--horizon", "3", "-o", str(out)])
    assert rc == 1


def test_cli_regimes_from_a_calibration_sweep(tmp_path, model):
    from drumctl.cli import main

    path = tmp_path / "sur.h5"
    model.write(path)
    sweep = tmp_path / "sweep.csv"
    # Calibrated labels that differ from the paper's table: cascading from 80 rpm on.
    sweep.write_text("rpm,cdi,label\n40,1.9,rolling\n80,4.0,cascading\n120,5.9,cascading\n"
                     "160,7.4,cataracting\n200,10.6,cataracting\n240,0.02,centrifuging\n")
    out = tmp_path / "out"
    rc = main(["schedule", str(path), "--from-rpm", "40", "--to-regime", "cascading",
               "--calibration", str(sweep), "--horizon", "10", "--max-ramp", "20",
               "--no-plot", "-o", str(out)])
    assert rc == 0
    rpm = [float(x.split(",")[1]) for x in (out / "schedule.csv").read_text().splitlines()[1:]]
    assert 80.0 - 1e-6 <= rpm[-1] <= 120.0 + 1e-6  # the calibrated cascading band
    sweep.write_text("rpm,cdi,label\n40,x,rolling\n")
    assert main(["schedule", str(path), "--from-rpm", "40", "--to-regime", "cascading",
                 "--calibration", str(sweep), "--horizon", "10", "-o", str(out)]) == 1
