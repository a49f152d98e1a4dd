"""Tests for drumctl.schedule (speed-schedule design), drumctl.regimes and the CLI command."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drumctl import schedule as sch
from drumctl.errors import ScheduleInfeasibleError, ValidationError
from drumctl.regimes import RegimeClassifier, froude
from drumctl.surrogate import SpeedScheduledModel


@pytest.fixture(scope="module")
def model():
    return sch.synthetic_surrogate()


@pytest.fixture(scope="module")
def small_model():
    """A 12-cell drifting rotation-like model at 3 speeds (for the slow MILP engine)."""
    n = 12
    rng = np.random.default_rng(3)
    rpms = np.array([40.0, 120.0, 200.0])
    Ps = []
    for i, _ in enumerate(rpms):
        shift = np.roll(np.eye(n), i + 1, axis=0)  # cells move i+1 places per revolution
        noise = rng.random((n, n))
        P = 0.7 * shift + 0.3 * noise / noise.sum(axis=0)
        Ps.append(P / P.sum(axis=0))
    return SpeedScheduledModel.from_matrices(rpms, np.stack(Ps),
                                             regimes=["rolling", "cascading", "cataracting"])


@pytest.fixture(scope="module")
def cataract(model):
    return sch.regime_target(model, "cataracting")


def brute_force(problem, levels):
    best = (np.inf, None)
    for s in itertools.product(levels, repeat=problem.horizon):
        s = np.array(s, dtype=float)
        if problem.violations(s):
            continue
        band = problem.final_band
        if band is not None and not band[0] <= s[-1] <= band[1]:
            continue
        c = problem.cost(s)
        if c < best[0]:
            best = (c, s)
    return best


# ------------------------------------------------------------------------------ targets / input

def test_synthetic_model_is_stochastic_and_labelled_in_order(model):
    assert model.n_cells == 88
    assert np.allclose(model.P_stack.sum(axis=1), 1.0)
    labels = [lab for _, lab, _ in sch.speed_labels(model)]
    assert labels == ["rolling", "rolling", "cascading", "cascading", "cataracting",
                      "centrifuging"]


def test_regime_target_uses_identified_stationary_bed(model, cataract):
    assert cataract.rpm == 200.0
    assert np.allclose(cataract.state, model.stationary(200.0))
    assert cataract.cdi_band[0] <= cataract.cdi_band[1]
    tgt = sch.regime_target(model, "rolling")
    assert tgt.rpm in (40.0, 80.0) and tgt.rpm_band == (40.0, 80.0)


@pytest.mark.parametrize("bad", [np.ones(5) / 5, -np.ones(88) / 88, np.full(88, 0.5),
                                 np.full((88, 2), 1 / 88), [np.nan] * 88])
def test_bad_distribution_targets_raise_validation_error(model, bad):
    with pytest.raises(ValidationError, match="target"):
        sch.distribution_target(model, bad)


def test_unknown_or_unidentified_regime_raises(model):
    with pytest.raises(ValidationError, match="one of rolling"):
        sch.regime_target(model, "avalanching")
    with pytest.raises(ValidationError, match="no identified speed"):
        sch.regime_target(sch.synthetic_surrogate(rpms=(40.0, 80.0)), "cataracting")
    with pytest.raises(ValidationError, match="tolerance"):
        sch.regime_target(model, "rolling", tolerance=1.5)


@pytest.mark.parametrize("kw, match", [
    ({"horizon": 0}, "horizon"),
    ({"horizon": 2.5}, "horizon"),
    ({"max_ramp": -1.0}, "max_ramp"),
    ({"bounds": (10.0, 200.0)}, "identified on"),
    ({"bounds": (200.0, 100.0)}, "bounds"),
    ({"dwell": 50}, "dwell"),
    ({"norm": "linf"}, "norm"),
    ({"lam": -1.0}, "lam"),
    ({"weights": np.ones(3)}, "weights"),
    ({"interpolation": "nearest"}, "nearest"),
    ({"from_rpm": "fast"}, "from_rpm"),
    ({"from_rpm": 300.0, "max_ramp": None}, "outside the identified range"),
])
def test_make_problem_validates(model, cataract, kw, match):
    args = {"from_rpm": 40.0, "horizon": 10, "max_ramp": 20.0}
    args.update(kw)
    with pytest.raises(ValidationError, match=match):
        sch.make_problem(model, cataract, **args)


def test_no_feasible_first_speed_is_infeasible(model, cataract):
    with pytest.raises(ScheduleInfeasibleError) as info:
        sch.make_problem(model, cataract, from_rpm=40.0, horizon=10, max_ramp=20.0,
                         bounds=(120.0, 240.0))
    assert info.value.binding == "ramp+bounds"


def test_mixing_needs_the_tagged_distribution(model):
    with pytest.raises(ValidationError, match="S0 is required"):
        sch.make_problem(model, sch.mixing_target(model), from_rpm=40.0, horizon=5)


# ------------------------------------------------------------------------------ linearisation

def test_sensitivity_matches_finite_differences(model, cataract):
    p = sch.make_problem(model, cataract, from_rpm=40.0, horizon=6, max_ramp=None)
    rpm = np.array([55.0, 70.0, 95.0, 130.0, 150.0, 170.0])  # between identified speeds
    B = np.eye(6)
    G = sch._sensitivity(p, rpm, p.simulate(rpm), B)
    h = 1e-4
    for j in range(6):
        up, dn = rpm.copy(), rpm.copy()
        up[j] += h
        dn[j] -= h
        fd = (p.errors(p.simulate(up))[1:] - p.errors(p.simulate(dn))[1:]) / (2 * h)
        assert np.allclose(G[:, :, j], fd, atol=1e-9, rtol=1e-5)
    assert np.abs(G).max() > 1e-5  # the check is not vacuous


# ------------------------------------------------------------------------------ SCP

def test_scp_reaches_regime_and_respects_constraints(model, cataract):
    p = sch.make_problem(model, cataract, from_rpm=40.0, horizon=30, max_ramp=20.0)
    r = sch.solve_scp(p)
    assert r.reached and r.converged
    assert p.violations(r.rpm) == []
    steps = np.diff(np.concatenate([[40.0], r.rpm]))
    assert np.abs(steps).max() <= 20.0 + 1e-6
    assert r.rpm.min() >= 40.0 - 1e-9 and r.rpm.max() <= 240.0 + 1e-9
    # 40 -> ~200 rpm at 20 rpm per revolution takes 8 revolutions at least.
    assert 7 <= r.reached_at <= 12
    assert np.all(r.distance[r.held_from:] <= cataract.tolerance)
    assert r.distance[0] > 0.3  # it really had somewhere to go
    hist = np.array(r.history)
    assert np.all(np.diff(hist) < 0)  # accepted steps lower the true cost
    assert r.cost <= sch.evaluate(p, sch.initial_schedule(p)).cost
    with pytest.raises(ValidationError, match="start"):
        sch.solve_scp(p, start="random")


def test_scp_l1_norm_and_bounds(model, cataract):
    p = sch.make_problem(model, cataract, from_rpm=100.0, horizon=12, max_ramp=30.0,
                         bounds=(80.0, 220.0), norm="l1")
    r = sch.solve_scp(p)
    assert r.reached and p.violations(r.rpm) == []


def test_scp_dwell_holds_each_speed(model):
    tgt = sch.distribution_target(model, model.stationary(120.0))
    p = sch.make_problem(model, tgt, from_rpm=40.0, horizon=20, max_ramp=30.0, dwell=3)
    r = sch.solve_scp(p)
    assert r.reached and p.violations(r.rpm) == []
    runs = sch._run_lengths(r.rpm, 1e-6)
    assert min(runs[:-1]) >= 3


def test_mixing_target_is_reached(model):
    tagged = model.tag(np.arange(0, 88, 2), rpm=40.0)
    p = sch.make_problem(model, sch.mixing_target(model), from_rpm=40.0, horizon=15,
                         max_ramp=40.0, S0=tagged)
    r = sch.solve_scp(p)
    assert r.reached
    tag_k, bed_k = r.states[:, :, 0], r.states[:, :, 1]
    assert np.allclose(r.distance, 0.5 * np.abs(tag_k - bed_k).sum(axis=1))
    assert r.distance[0] > 2 * r.distance[-1]


@settings(max_examples=8, deadline=None)
@given(ramp=st.floats(5.0, 80.0), lo=st.floats(40.0, 120.0), span=st.floats(20.0, 120.0),
       start=st.floats(40.0, 240.0))
def test_scp_schedule_is_always_feasible(model, ramp, lo, span, start):
    hi = min(lo + span, 240.0)
    tgt = sch.distribution_target(model, model.stationary(160.0))
    try:
        p = sch.make_problem(model, tgt, from_rpm=start, horizon=8, max_ramp=ramp,
                             bounds=(lo, hi))
    except ScheduleInfeasibleError as exc:
        assert max(lo - start, start - hi) > ramp and exc.binding == "ramp+bounds"
        return
    r = sch.solve_scp(p, raise_infeasible=False, max_iter=15)
    assert p.violations(r.rpm) == []


# ------------------------------------------------------------------------------ level program

@pytest.mark.parametrize("norm, dwell", [("l1", 1), ("sq", 1), ("sq", 2)])
def test_level_search_is_the_global_optimum(model, cataract, norm, dwell):
    levels = [80.0, 160.0, 200.0]
    p = sch.make_problem(model, cataract, from_rpm=80.0, horizon=5, max_ramp=80.0,
                         bounds=(80.0, 200.0), norm=norm, dwell=dwell)
    r = sch.solve_milp(p, levels=levels, raise_infeasible=False)
    cost, best = brute_force(p, levels)
    assert r.converged
    assert r.cost == pytest.approx(cost, rel=1e-12)
    assert np.array_equal(r.rpm, best)
    assert p.violations(r.rpm) == []


@pytest.mark.parametrize("kind, dwell", [("distribution", 1), ("regime", 2)])
def test_cvxpy_milp_agrees_with_tree_search(small_model, kind, dwell):
    if kind == "regime":
        tgt = sch.regime_target(small_model, "cascading")
    else:
        tgt = sch.distribution_target(small_model, small_model.stationary(200.0))
    p = sch.make_problem(small_model, tgt, from_rpm=40.0, horizon=3, max_ramp=80.0,
                         norm="l1", lam=1e-3, dwell=dwell)
    a = sch.solve_milp(p, raise_infeasible=False)
    b = sch.solve_milp(p, engine="cvxpy", raise_infeasible=False, time_limit=60)
    assert b.converged
    assert b.cost == pytest.approx(a.cost, rel=1e-6, abs=1e-6)
    assert brute_force(p, small_model.rpms)[0] == pytest.approx(a.cost, rel=1e-12)


def test_milp_sq_via_cvxpy_needs_miqp_solver(small_model):
    import cvxpy as cp

    if any(s in cp.installed_solvers() for s in sch.MIQP_SOLVERS):
        pytest.skip("an MIQP solver is installed")
    tgt = sch.distribution_target(small_model, small_model.stationary(200.0))
    p = sch.make_problem(small_model, tgt, from_rpm=40.0, horizon=3, max_ramp=80.0)
    with pytest.raises(ValidationError, match="mixed-integer QP"):
        sch.solve_milp(p, engine="cvxpy")


def test_scp_and_level_program_agree(model, cataract):
    """SCP (continuous speeds) within 10 % of the level optimum; the level optimum never worse
    than the SCP schedule rounded onto the levels when that is feasible."""
    p = sch.make_problem(model, cataract, from_rpm=40.0, horizon=12, max_ramp=40.0)
    scp = sch.solve_scp(p, start="ramp")  # not from the level optimum: an independent result
    lvl = sch.solve_milp(p)
    assert lvl.converged and scp.reached and lvl.reached
    assert scp.cost <= 1.10 * lvl.cost
    # Started from the level optimum (the default when it is cheaper), SCP cannot end worse.
    assert sch.solve_scp(p).cost <= lvl.cost * (1 + 1e-12)
    levels = model.rpms
    rounded = levels[np.argmin(np.abs(scp.rpm[:, None] - levels[None, :]), axis=1)]
    if not p.violations(rounded):
        assert lvl.cost <= p.cost(rounded) + 1e-12


def test_levels_must_be_identified(model, cataract):
    p = sch.make_problem(model, cataract, from_rpm=40.0, horizon=5, max_ramp=40.0)
    with pytest.raises(ValidationError, match="not an identified speed"):
        sch.solve_milp(p, levels=[40.0, 100.0])
    with pytest.raises(ValidationError, match="engine"):
        sch.solve_milp(p, engine="gurobi")


# ------------------------------------------------------------------------------ infeasible

def test_short_horizon_raises_with_closest_and_binding(model, cataract):
    p = sch.make_problem(model, cataract, from_rpm=40.0, horizon=4, max_ramp=20.0)
    with pytest.raises(ScheduleInfeasibleError) as info:
        sch.solve_scp(p)
    exc = info.value
    assert set(exc.binding.split(",")) == {"ramp", "horizon"}
    assert isinstance(exc.closest, sch.ScheduleResult)
    assert p.violations(exc.closest.rpm) == []
    assert exc.closest.distance[-1] > cataract.tolerance
    assert "closest predicted state" in str(exc)


def test_bounds_bind(model, cataract):
    with pytest.raises(ScheduleInfeasibleError) as info:
        sch.make_problem(model, cataract, from_rpm=40.0, horizon=30, max_ramp=20.0,
                         bounds=(40.0, 160.0))
    assert info.value.binding == "bounds" and "outside the bounds" in str(info.value)
    tgt = sch.distribution_target(model, model.stationary(200.0))
    p = sch.make_problem(model, tgt, from_rpm=40.0, horizon=30, max_ramp=20.0,
                         bounds=(40.0, 160.0))
    with pytest.raises(ScheduleInfeasibleError) as info:
        sch.solve_scp(p)
    assert info.value.binding == "bounds"
    assert info.value.closest.rpm.max() <= 160.0 + 1e-9


def test_regime_target_ends_in_the_regime_band(model):
    # The cascading bed is identified at 120 and 160 rpm; ending at 115 rpm would leave the
    # bed close to it but the drum rolling.
    tgt = sch.regime_target(model, "cascading")
    for solve in (sch.solve_scp, sch.solve_milp):
        p = sch.make_problem(model, tgt, from_rpm=40.0, horizon=12, max_ramp=40.0)
        r = solve(p)
        assert 120.0 - 1e-9 <= r.rpm[-1] <= 160.0 + 1e-9
        assert r.reached


def test_level_program_ramp_binds(model, cataract):
    # Levels are 40 rpm apart; a 20 rpm ramp cannot leave 40 rpm.
    p = sch.make_problem(model, cataract, from_rpm=40.0, horizon=6, max_ramp=20.0)
    with pytest.raises(ScheduleInfeasibleError) as info:
        sch.solve_milp(p)
    assert info.value.binding == "ramp"
    assert np.all(info.value.closest.rpm == 40.0)


def test_unholdable_distribution_binds_target(model):
    point = np.zeros(88)
    point[int(np.argmin(model.stationary(120.0)))] = 1.0  # all particles in an empty cell
    p = sch.make_problem(model, sch.distribution_target(model, point), from_rpm=40.0,
                         horizon=5, max_ramp=40.0)
    with pytest.raises(ScheduleInfeasibleError) as info:
        sch.solve_scp(p)
    assert info.value.binding == "target"


# ------------------------------------------------------------------------------ regimes

def _sweep(model):
    return [(r, c, lab) for r, lab, c in sch.speed_labels(model)]


def test_classifier_calibrates_edges_between_sweep_points(model):
    clf = RegimeClassifier.calibrate(_sweep(model))
    assert clf.labels == ("rolling", "cascading", "cataracting", "centrifuging")
    assert clf.errors == 0
    f = froude([80.0, 120.0], clf.radius)
    assert f[0] < clf.edges[0] < f[1]
    assert clf.edge_uncertainty_rpm[0] == pytest.approx(20.0)
    call = clf.classify(100.0)
    assert call.trusted and call.label in ("rolling", "cascading")
    assert clf.classify(60.0, 3.0).label == "rolling"
    assert not clf.classify(300.0, 0.01).trusted  # outside the calibrated range
    assert not clf.trusted(20.0)


def test_classifier_uses_cdi_near_an_edge():
    sweep = [(40, 2.0, "rolling"), (80, 4.0, "rolling"), (120, 6.0, "cascading"),
             (160, 7.0, "cascading"), (200, 10.0, "cataracting"),
             (240, 0.02, "centrifuging")]
    clf = RegimeClassifier.calibrate(sweep)
    # 215 rpm lies on the cataracting side of the edge, but a collapsed CDI says centrifuging.
    assert clf.classify(215.0).label == "cataracting"
    assert clf.classify(215.0, 0.02).label == "centrifuging"
    assert clf.classify(215.0, 10.0).label == "cataracting"
    odd = clf.classify(100.0, 50.0)
    assert not odd.trusted


def test_classifier_tolerates_a_mislabelled_point():
    sweep = [(40, 2.0, "rolling"), (60, 2.5, "cascading"), (80, 4.0, "rolling"),
             (100, 4.5, "rolling"), (120, 6.0, "cascading"), (160, 7.0, "cascading")]
    clf = RegimeClassifier.calibrate(sweep)
    assert clf.errors == 1
    f = froude([100.0, 120.0], clf.radius)
    assert f[0] < clf.edges[0] < f[1]


@pytest.mark.parametrize("sweep", [[(40, 1.0, "rolling")], [(40, 1.0, "flowing"),
                                   (80, 2.0, "rolling")], [(40, -1.0, "rolling"),
                                                          (80, 2.0, "rolling")], [(1, 2)]])
def test_classifier_rejects_bad_sweeps(sweep):
    with pytest.raises(ValidationError):
        RegimeClassifier.calibrate(sweep)


def test_regime_target_with_a_classifier(model):
    clf = RegimeClassifier.calibrate(_sweep(model))
    tgt = sch.regime_target(model, "cascading", classifier=clf)
    assert tgt.rpm_band == (120.0, 160.0)
    p = sch.make_problem(model, tgt, from_rpm=40.0, horizon=15, max_ramp=30.0)
    r = sch.solve_scp(p)
    assert r.reached
    assert clf.classify(r.rpm[r.held_from - 1]).label == "cascading"


# ------------------------------------------------------------------------------ files and CLI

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
                           (["--horizon", "5", "--tolerance", "2"], "--tolerance 2.0")):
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


def test_unreachable_band_is_dropped_alike_by_both_engines(small_model):
    # Levels 40, 120, 200 rpm: in one revolution from 40 rpm the cataracting band (200) is out
    # of reach; both engines design without the final-band constraint and agree.
    tgt = sch.regime_target(small_model, "cataracting")
    p = sch.make_problem(small_model, tgt, from_rpm=40.0, horizon=1, max_ramp=80.0,
                         norm="l1")
    a = sch.solve_milp(p, raise_infeasible=False)
    b = sch.solve_milp(p, engine="cvxpy", raise_infeasible=False)
    assert not a.reached and not b.reached
    assert a.cost == pytest.approx(b.cost, rel=1e-6)
    assert a.cost == pytest.approx(min(p.cost([40.0]), p.cost([120.0])), rel=1e-12)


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


def test_calibration_refuses_regimes_out_of_speed_order():
    sweep = [(40, 5.0, "rolling"), (80, 6.0, "cataracting"), (120, 7.0, "cascading"),
             (160, 8.0, "rolling")]
    with pytest.raises(ValidationError, match="does not order the regimes"):
        RegimeClassifier.calibrate(sweep)


def test_scp_between_identified_speeds(model):
    # Bounds that hold no identified speed: the level start does not exist, SCP still works.
    tgt = sch.distribution_target(model, model.stationary(160.0))
    p = sch.make_problem(model, tgt, from_rpm=40.0, horizon=8, max_ramp=5.0, bounds=(41.0, 61.0))
    r = sch.solve_scp(p, raise_infeasible=False, max_iter=15)
    assert p.violations(r.rpm) == []


def test_band_distance_counts_speeds_below_and_above_the_band(model, cataract):
    p = sch.make_problem(model, cataract, from_rpm=80.0, horizon=3)
    lo, hi = p.final_band
    assert p.band_weight > 0
    got = p.band_distance([lo - 5.0, 0.5 * (lo + hi), lo, hi, hi + 7.0])
    assert got == pytest.approx([5.0, 0.0, 0.0, 0.0, 7.0])
    assert np.all(p.relaxed(band_weight=0.0).band_distance([lo - 5.0, hi + 7.0]) == 0.0)
    other = sch.make_problem(model, sch.distribution_target(model, model.stationary(200.0)),
                             from_rpm=80.0, horizon=3)
    assert np.all(other.band_distance([0.0, 500.0]) == 0.0)


@st.composite
def level_problems(draw):
    """Small random level problems: 4-6 cells, 3 speeds, slowly mixing rotation-like P (a
    permutation mixed with noise: states keep their differences for several revolutions, which
    is what the dominance pruning has to bound), random start and target. Brute force over
    3^5 schedules at most."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(4, 6))
    keep = draw(st.sampled_from([0.95, 1.0]))
    Ps = []
    for _ in range(3):
        noise = rng.random((n, n)) ** 3
        P = keep * np.eye(n)[rng.permutation(n)] + (1 - keep) * noise / noise.sum(axis=0)
        Ps.append(P / P.sum(axis=0))
    m = SpeedScheduledModel.from_matrices(np.array([40.0, 120.0, 200.0]), np.stack(Ps))
    # concentrated targets and starts (small Dirichlet parameter) give errors of order 1, where
    # the future costs of two nodes differ most (a loose dominance constant shows only there)
    alpha = draw(st.sampled_from([0.1, 0.3]))
    target = sch.distribution_target(m, rng.dirichlet(np.full(n, alpha)))
    kw = dict(norm=draw(st.sampled_from(["l1", "sq"])), dwell=draw(st.sampled_from([1, 2])),
              lam=draw(st.sampled_from([0.0, 1e-5, 1e-4])),
              max_ramp=draw(st.sampled_from([None, 80.0])))
    return sch.make_problem(m, target, from_rpm=float(draw(st.sampled_from([40.0, 200.0]))),
                            horizon=draw(st.integers(4, 5)), S0=rng.dirichlet(np.full(n, alpha)),
                            **kw)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(level_problems())
def test_level_search_matches_brute_force_on_random_problems(p):
    r = sch.solve_milp(p, raise_infeasible=False)
    cost, _ = brute_force(p, p.model.rpms)
    assert r.converged
    assert r.cost == pytest.approx(cost, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("call, match", [
    (lambda m, c: sch.mixing_target(m, bed=np.full((m.n_cells, 2), 1 / m.n_cells)),
     "bed has shape"),
    (lambda m, c: sch.mixing_target("model"), "model is a str"),
    (lambda m, c: sch.distribution_target(m, np.ones(m.n_cells) / m.n_cells, tolerance=0.0),
     "tolerance = 0.0"),
    (lambda m, c: sch.make_problem(m, "target", from_rpm=40.0, horizon=3), "target is a str"),
    (lambda m, c: sch.make_problem(m, c, from_rpm=-1.0, horizon=3), "from_rpm = -1.0"),
    (lambda m, c: sch.make_problem(m, c, from_rpm=40.0, horizon=3, band_weight=-1.0),
     "band_weight"),
    (lambda m, c: sch.make_problem(m, c, from_rpm=40.0, horizon=3, lam=float("nan")),
     "finite number"),
    (lambda m, c: sch.make_problem(m, c, from_rpm=40.0, horizon=3,
                                   S0=np.full((m.n_cells, 2), 1 / m.n_cells)), "S0 has shape"),
    (lambda m, c: sch.make_problem(m, c, from_rpm=40.0, horizon=3, bounds="fast"), "bounds"),
    (lambda m, c: sch.evaluate(sch.make_problem(m, c, from_rpm=40.0, horizon=3), [40.0]),
     "rpm has shape"),
    (lambda m, c: sch.solve_scp(sch.make_problem(m, c, from_rpm=40.0, horizon=3), tol=0.0),
     "tol = 0.0"),
    (lambda m, c: sch.solve_scp(sch.make_problem(m, c, from_rpm=40.0, horizon=3), max_iter=0),
     "max_iter = 0"),
])
def test_bad_arguments_are_named(model, cataract, call, match):
    with pytest.raises(ValidationError, match=match):
        call(model, cataract)


def test_violations_name_each_broken_constraint(model, cataract):
    p = sch.make_problem(model, cataract, from_rpm=80.0, horizon=3, max_ramp=40.0,
                         bounds=(80.0, 200.0), dwell=2)
    assert p.violations([80.0, 120.0]) == ["schedule has shape (2,); (3,) required"]
    got = p.violations([40.0, 120.0, 160.0])
    assert [v.split(":")[0] for v in got] == ["bounds", "ramp", "dwell"]
    assert p.violations([120.0, 120.0, 160.0]) == []
