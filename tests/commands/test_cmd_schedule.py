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
    assert "--to-regime 'sideways' is not allowed" in capsys.readouterr().err


def test_cli_names_flags_and_replaces_outputs_only_with_force(tmp_path, model, capsys):
    from drumctl.cli import main

    path = tmp_path / "sur.h5"
    model.write(path)
    base = ["schedule", str(path), "--from-rpm", "40", "--to-regime", "cataracting",
            "--no-plot", "-o", str(tmp_path / "out")]
    for extra, message in ((["--horizon", "0"], "--horizon 0 is not allowed"),
                           (["--horizon", "5", "--dwell", "9"], "[1, --horizon 5]"),
                           (["--horizon", "5", "--max-ramp", "-1"], "--max-ramp -1.0"),
                           (["--horizon", "5", "--tolerance", "2"], "--tolerance 2.0"),
                           (["--horizon", "5", "--avoid-regime", "spinning"],
                            "--avoid-regime 'spinning' is not allowed"),
                           (["--horizon", "5", "--avoid-regime", "rolling"],
                            "--from-rpm 40 is labelled rolling")):
        assert main(base + extra) == 1
        err = capsys.readouterr().err
        assert message in err and "_" not in err.split("error: ")[1].split(" ")[0], err
    assert not (tmp_path / "out").exists()
    assert main(["schedule", str(path), "--from-rpm", "5", "--to-regime", "rolling",
                 "--horizon", "5", "-o", str(tmp_path / "out")]) == 1
    assert "--from-rpm 5 lies outside" in capsys.readouterr().err
    assert main(base + ["--horizon", "20", "--max-ramp", "20"]) == 0
    assert capsys.readouterr().out.startswith(f"drumctl: created folder {tmp_path / 'out'}\n")
    assert main(base + ["--horizon", "20", "--max-ramp", "20"]) == 1
    assert f"{tmp_path / 'out' / 'schedule.csv'} exists; pass --force" in \
        capsys.readouterr().err
    assert main(base + ["--horizon", "20", "--max-ramp", "20", "--force"]) == 0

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
