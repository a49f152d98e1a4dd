"""drumctl surrogate build|simulate|info, in-process."""

from __future__ import annotations

import numpy as np
import pytest

from drumctl import markov, regions
from drumctl.cli import main
from drumctl.markov import pool_counts_by_speed
from drumctl.surrogate import SpeedScheduledModel

from factories import random_surrogate


@pytest.fixture
def model():
    return random_surrogate()


CLI_RPMS = (40.0, 120.0, 200.0)


def _model_files(tmp_path, grid, lag=10, spr=10):
    rng = np.random.default_rng(0)
    n = grid.n_cells
    bed = np.asarray(grid.centres)[:, 1] < 0  # the bed lives in the lower half
    paths = []
    for w in CLI_RPMS:
        C = np.zeros((n, n))
        C[np.ix_(bed, bed)] = rng.integers(0, 20, size=(bed.sum(), bed.sum()))
        tm = markov.estimate_from_counts(C, lag=lag, samples_per_revolution=spr, rpm=w,
                                         grid=grid)
        paths.append(tm.write(tmp_path / f"model_{int(w)}.h5"))
    return paths


def test_build_simulate_info(tmp_path, grid88, capsys):
    paths = _model_files(tmp_path, grid88)
    out = tmp_path / "surrogate.h5"
    assert main(["surrogate", "build", *map(str, paths), "-o", str(out)]) == 0
    model = SpeedScheduledModel.read(out)
    assert model.rpms.tolist() == list(CLI_RPMS) and model.grid == grid88
    np.testing.assert_allclose(model.P_stack[1], markov.TransitionModel.read(paths[1]).P)

    csv, png = tmp_path / "out.csv", tmp_path / "out.png"
    assert main(["surrogate", "simulate", str(out), "--schedule", "40x3,120x4",
                 "--tag", "left-half", "-o", str(csv), "--plot", str(png)]) == 0
    rows = [line.split(",") for line in csv.read_text().splitlines()]
    assert rows[0][:4] == ["revolution", "rpm", "fraction_in_start_cells", "tv_to_steady"]
    assert len(rows) == 1 + 8 and rows[1][1] == "40.0" and rows[5][1] == "120.0"
    got = np.array([[float(x) for x in r[4:]] for r in rows[1:]])
    ref = model.simulate(regions.tag(model, "left-half", rpm=40.0), [40.0] * 3 + [120.0] * 4)
    np.testing.assert_allclose(got, ref, rtol=1e-15)
    assert float(rows[1][2]) == pytest.approx(1.0) and float(rows[-1][2]) < 1.0
    assert png.stat().st_size > 1000

    assert main(["surrogate", "info", str(out)]) == 0
    assert "CDI" in capsys.readouterr().out


def test_build_reports_what_differs(tmp_path, grid88, capsys):
    paths = _model_files(tmp_path, grid88)
    odd = _model_files(tmp_path / "odd", grid88, lag=5, spr=10)[0]
    assert main(["surrogate", "build", str(paths[1]), str(odd), "-o",
                 str(tmp_path / "s.h5")]) == 1
    err = capsys.readouterr().err
    assert "0.5 revolutions" in err and not (tmp_path / "s.h5").exists()
    assert main(["surrogate", "simulate", str(tmp_path / "missing.h5"), "--schedule", "40"]) == 1
    out = tmp_path / "surrogate.h5"
    assert main(["surrogate", "build", *map(str, paths), "-o", str(out)]) == 0
    capsys.readouterr()
    assert main(["surrogate", "simulate", str(out), "--schedule", "40x2,300x2"]) == 1
    err = capsys.readouterr().err
    assert "--schedule speed 300.0 lies outside the identified range" in err
    assert "pass --clamp" in err and "clamp=True" not in err
    assert main(["surrogate", "simulate", str(out), "--schedule", "40x2,300x2", "--clamp"]) == 0
    assert main(["surrogate", "simulate", str(out), "--schedule", "40", "--tag", "x,y"]) == 1
    assert main(["surrogate", "simulate", str(out), "--schedule", "40", "--tag", "99"]) == 1
    err = capsys.readouterr().err
    assert "--tag [99]: indices must lie in [0, 87]" in err and "cells =" not in err
    assert main(["surrogate", "simulate", str(out), "--schedule", "40", "--method", "x"]) == 1
    assert "--method 'x' is not allowed" in capsys.readouterr().err
    assert main(["surrogate", "simulate", str(out), "--schedule", "40", "--from-rest"]) == 1
    assert "--from-rest: " in capsys.readouterr().err
    # outputs: replaced only with --force
    csv = tmp_path / "p.csv"
    assert main(["surrogate", "simulate", str(out), "--schedule", "40", "-o", str(csv)]) == 0
    assert main(["surrogate", "simulate", str(out), "--schedule", "40", "-o", str(csv)]) == 1
    assert f"{csv} exists; pass --force" in capsys.readouterr().err
    assert main(["surrogate", "simulate", str(out), "--schedule", "40", "-o", str(csv),
                 "--force"]) == 0
    assert main(["surrogate", "build", *map(str, paths), "-o", str(out)]) == 1
    assert main(["surrogate", "build", *map(str, paths), "-o", str(out), "--force"]) == 0


def test_build_with_transient_runs(tmp_path, grid88, capsys):
    from drumctl.trajectory import Trajectory

    paths = _model_files(tmp_path, grid88)
    rng = np.random.default_rng(3)
    centres = np.asarray(grid88.centres)
    bed = np.flatnonzero(centres[:, 1] < 0)
    # a scheduled run, one sample per revolution: 40 rpm for 4 revolutions, then 120 rpm
    n_rev, n_p = 10, 50
    cell_traj = bed[rng.integers(0, bed.size, size=(n_rev + 1, n_p))]
    rpm = np.array([40.0] * 4 + [120.0] * 7)
    traj = Trajectory.from_arrays(centres[cell_traj], 1, rpm=rpm)
    tpath = traj.write(tmp_path / "sched.h5")
    out = tmp_path / "s.h5"
    assert main(["surrogate", "build", *map(str, paths), "-o", str(out),
                 "--transient", str(tpath)]) == 0
    assert "pooled 500 transitions" in capsys.readouterr().out
    base = SpeedScheduledModel.from_models([markov.TransitionModel.read(p) for p in paths])
    extra, _ = pool_counts_by_speed(cell_traj, rpm, base.rpms, 1, n_cells=grid88.n_cells)
    np.testing.assert_array_equal(SpeedScheduledModel.read(out).counts, base.counts + extra)


def test_build_with_startup_runs_and_simulate_from_rest(tmp_path, grid88, capsys):
    from drumctl.markov import startup_counts
    from drumctl.trajectory import Trajectory

    paths = _model_files(tmp_path, grid88)
    rng = np.random.default_rng(4)
    centres = np.asarray(grid88.centres)
    bed = np.flatnonzero(centres[:, 1] < 0)
    runs, counts = [], {}
    for w, name in ((40.0, "a"), (40.0, "b"), (120.0, "c")):
        cell_traj = bed[rng.integers(0, bed.size, size=(3, 30))]  # one sample per revolution
        traj = Trajectory.from_arrays(centres[cell_traj], 1, rpm=np.full(3, w))
        runs.append(traj.write(tmp_path / f"rest_{name}.h5"))
        counts[w] = counts.get(w, 0) + startup_counts(cell_traj, 1, n_cells=grid88.n_cells)
    out = tmp_path / "s.h5"
    assert main(["surrogate", "build", *map(str, paths), "-o", str(out),
                 "--startup", *map(str, runs)]) == 0
    assert "start-up at 40 rpm: 60 transitions" in capsys.readouterr().out
    model = SpeedScheduledModel.read(out)
    np.testing.assert_array_equal(model.startup.counts, np.stack([counts[40.0], counts[120.0]]))
    csv = tmp_path / "rest.csv"
    assert main(["surrogate", "simulate", str(out), "--schedule", "80x3", "--from-rest",
                 "-o", str(csv)]) == 0
    rows = [line.split(",") for line in csv.read_text().splitlines()[1:]]
    got = np.array([[float(x) for x in r[4:]] for r in rows])
    ref = model.simulate(model.rest_occupancy(), [80.0] * 3, from_rest=True)
    np.testing.assert_allclose(got, ref, rtol=1e-15)
    # a surrogate without start-up data says what to do
    plain = tmp_path / "plain.h5"
    assert main(["surrogate", "build", *map(str, paths), "-o", str(plain)]) == 0
    capsys.readouterr()
    assert main(["surrogate", "simulate", str(plain), "--schedule", "80", "--from-rest"]) == 1
    assert "--startup" in capsys.readouterr().err


def test_build_from_a_sweep_folder_finds_models_startups_and_steps(tmp_path, grid88, capsys):
    from drumctl.trajectory import Trajectory

    sweep = tmp_path / "sweep"
    sweep.mkdir()
    for path, w in zip(_model_files(tmp_path, grid88), CLI_RPMS):
        path.rename(sweep / f"model_{w:g}rpm.h5")
    rng = np.random.default_rng(6)
    centres = np.asarray(grid88.centres)
    bed = np.flatnonzero(centres[:, 1] < 0)

    def run(name, w, samples):
        cells = bed[rng.integers(0, bed.size, size=(samples, 40))]  # one sample per revolution
        Trajectory.from_arrays(centres[cells], 1, rpm=np.full(samples, w)).write(sweep / name)
        return cells

    run("startup_40rpm.h5", 40.0, 2)
    step = run("step_40to120rpm.h5", 120.0, 4)  # recorded before runs stored start_rpm
    run("step_40to999rpm.h5", 999.0, 4)  # not between identified speeds: not used
    out = tmp_path / "s.h5"
    assert main(["surrogate", "build", str(sweep), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "3 speeds, 1 start-up runs, 1 step runs" in text
    assert "step 40 -> 120 rpm: 3 revolutions, 120 transitions" in text
    model = SpeedScheduledModel.read(out)
    assert model.startup is not None
    np.testing.assert_array_equal(model.steps.pairs, [[40.0, 120.0]])
    np.testing.assert_array_equal(model.steps.counts[0],
                                  markov.step_counts(step, 1, 1, n_cells=grid88.n_cells))
    # the path rule states its fallback where a schedule needs a step nobody recorded
    csv = tmp_path / "whole.csv"
    assert main(["surrogate", "simulate", str(out), "--schedule", "40x2,120x2,40x2", "-o",
                 str(csv), "--step-rule", "path"]) == 0
    text = capsys.readouterr().out
    # the whole bed starts as the bed observed at the first speed (counted exits per cell)
    first = np.array([float(x) for x in csv.read_text().splitlines()[1].split(",")[4:]])
    C40 = markov.TransitionModel.read(sweep / "model_40rpm.h5").counts
    np.testing.assert_allclose(first, C40.sum(axis=0) / C40.sum())
    assert "note: no step run 120 -> 40 rpm (revolution 4): steady operators" in text
    assert text.count("note:") == 1
    path_rows = np.array([[float(x) for x in line.split(",")[4:]]
                          for line in csv.read_text().splitlines()[1:]])
    sched = [40, 40, 120, 120, 40, 40]
    np.testing.assert_allclose(path_rows, model.simulate(first, sched, step_rule="path"),
                               atol=1e-12)
    # the default nearest-bed rule has no path to miss; it names far records instead
    assert main(["surrogate", "simulate", str(out), "--schedule", "40x2,120x2,40x2", "-o",
                 str(csv), "--force"]) == 0
    assert "no step run" not in capsys.readouterr().out
    rows = np.array([[float(x) for x in line.split(",")[4:]]
                     for line in csv.read_text().splitlines()[1:]])
    np.testing.assert_allclose(rows, model.simulate(first, sched, step_rule="nearest-bed"),
                               atol=1e-12)
    assert not np.allclose(rows, path_rows)
    # --bed-records reaches the rule
    assert main(["surrogate", "simulate", str(out), "--schedule", "40x2,120x2,40x2", "-o",
                 str(csv), "--force", "--bed-records", "3"]) == 0
    capsys.readouterr()
    rows3 = np.array([[float(x) for x in line.split(",")[4:]]
                      for line in csv.read_text().splitlines()[1:]])
    np.testing.assert_allclose(rows3, model.simulate(first, sched, bed_records=3), atol=1e-12)
    assert not np.allclose(rows3, model.simulate(first, sched, bed_records=1))
    assert main(["surrogate", "simulate", str(out), "--schedule", "40x2", "--bed-records",
                 "0"]) == 1
    assert "--bed-records 0 is not allowed" in capsys.readouterr().err
    # a change of speed one revolution after 40 -> 120, before its recorded bed has settled
    # (its first revolution ends farther than 0.05 in TV from the bed observed at 120 rpm),
    # steps from 40 rpm, and no 40 -> 200 run was recorded
    arrivals = model.steps.counts[0, 0].sum(axis=1)
    observed = model.occupancy(120.0)
    assert 0.5 * np.abs(arrivals / arrivals.sum() - observed).sum() > 0.05
    assert main(["surrogate", "simulate", str(out), "--schedule", "40x2,120,200x2",
                 "--step-rule", "path"]) == 0
    assert ("note: no step run 40 -> 200 rpm (revolution 3; the bed had not settled since it "
            "left 40 rpm): steady operators") in capsys.readouterr().out

    plain = tmp_path / "plain.h5"
    assert main(["surrogate", "build", str(sweep), "-o", str(plain), "--steady-only"]) == 0
    assert "(left out: --steady-only)" in capsys.readouterr().out
    assert SpeedScheduledModel.read(plain).steps is None
    assert main(["surrogate", "info", str(out)]) == 0
    assert "step 40 -> 120 rpm" in capsys.readouterr().out
    # bad input
    assert main(["surrogate", "build", str(sweep), str(sweep / "model_40rpm.h5"), "-o",
                 str(tmp_path / "x.h5")]) == 1
    assert "give one sweep folder or model files" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["surrogate", "build", str(tmp_path / "empty"), "-o",
                 str(tmp_path / "x.h5")]) == 1
    assert "no identified speed (model_<rpm>rpm.h5)" in capsys.readouterr().err
    assert main(["surrogate", "build", str(sweep / "model_40rpm.h5"), "--steady-only", "-o",
                 str(tmp_path / "x.h5")]) == 1
    assert "--steady-only goes with a sweep folder" in capsys.readouterr().err
