"""The schedule problem (drumctl.schedule.problem)."""

from __future__ import annotations

import numpy as np
import pytest

from drumctl import schedule as sch
from drumctl.errors import ScheduleInfeasibleError, ValidationError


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


def test_a_longer_horizon_repeats_the_last_weight(model, cataract):
    p = sch.make_problem(model, cataract, from_rpm=40.0, horizon=3, max_ramp=40.0,
                         weights=[1.0, 2.0, 5.0])
    np.testing.assert_array_equal(p.relaxed(horizon=5).weights,
                                  [1.0, 2.0, 5.0, 5.0, 5.0])
    np.testing.assert_array_equal(p.relaxed(horizon=2).weights, [1.0, 2.0])


def test_small_ramps_and_the_highest_speed_are_valid_starts(model):
    # a ramp below 1 rpm per revolution from inside the bounds is a (slow) problem, not an
    # infeasible one; a mixing target's bed at the highest identified speed is the bed there
    tgt = sch.distribution_target(model, model.stationary(120.0))
    p = sch.make_problem(model, tgt, from_rpm=100.0, horizon=3, max_ramp=0.5)
    assert p.max_ramp == 0.5
    tagged = np.zeros(model.n_cells)
    tagged[:10] = 0.1
    p = sch.make_problem(model, sch.mixing_target(model), from_rpm=240.0, horizon=2,
                         max_ramp=40.0, S0=tagged)
    np.testing.assert_allclose(p.X0[:, 1], sch.steady_bed(model, 240.0), atol=1e-12)


def test_evaluate_counts_no_iterations_and_files_an_unreached_target(model, cataract, tmp_path):
    import h5py

    p = sch.make_problem(model, cataract, from_rpm=40.0, horizon=2, max_ramp=10.0)
    r = sch.evaluate(p, [45.0, 50.0])
    assert r.iterations == 0 and r.method == "given"
    assert r.reached_at is None   # 50 rpm is far from cataracting
    r.write_h5(tmp_path / "s.h5")
    with h5py.File(tmp_path / "s.h5") as fh:
        assert fh.attrs["reached_at"] == -1
        np.testing.assert_array_equal(fh["rpm"][()], [45.0, 50.0])
