"""design_schedule and its diagnosis of unreachable targets (drumctl.schedule.design)."""

from __future__ import annotations

import numpy as np
import pytest

from drumctl import schedule as sch
from drumctl.errors import ScheduleInfeasibleError, ValidationError


def test_solve_problem_is_design_schedule_on_a_prepared_problem(model, cataract):
    kw = dict(from_rpm=40.0, horizon=10)
    p = sch.make_problem(model, cataract, **kw)
    a = sch.solve_problem(p, "milp")
    b = sch.design_schedule(model, cataract, method="milp", **kw)
    assert a.reached and np.array_equal(a.rpm, b.rpm) and a.cost == b.cost
    with pytest.raises(ScheduleInfeasibleError):
        sch.solve_problem(p.relaxed(max_ramp=20.0), "milp")  # the levels are 40 rpm apart
    for call in (lambda: sch.solve_problem(p, "newton"),
                 lambda: sch.design_schedule(model, cataract, method="newton", **kw)):
        with pytest.raises(ValidationError, match="method = 'newton' is not allowed"):
            call()


def test_short_horizon_raises_with_closest_and_binding(model, cataract):
    p = sch.make_problem(model, cataract, from_rpm=40.0, horizon=4, max_ramp=20.0)
    with pytest.raises(ScheduleInfeasibleError) as info:
        sch.design_schedule(model, cataract, from_rpm=40.0, horizon=4, max_ramp=20.0)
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
    with pytest.raises(ScheduleInfeasibleError) as info:
        sch.design_schedule(model, tgt, from_rpm=40.0, horizon=30, max_ramp=20.0,
                            bounds=(40.0, 160.0))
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
    with pytest.raises(ScheduleInfeasibleError) as info:
        sch.design_schedule(model, cataract, from_rpm=40.0, horizon=6, max_ramp=20.0,
                            method="milp")
    assert info.value.binding == "ramp"
    assert np.all(info.value.closest.rpm == 40.0)


def test_unholdable_distribution_binds_target(model):
    point = np.zeros(88)
    point[int(np.argmin(model.stationary(120.0)))] = 1.0  # all particles in an empty cell
    with pytest.raises(ScheduleInfeasibleError) as info:
        sch.design_schedule(model, sch.distribution_target(model, point), from_rpm=40.0,
                            horizon=5, max_ramp=40.0)
    assert info.value.binding == "target"


# ------------------------------------------------------------------------------ regimes


# ------------------------------------------------------------------------------ files and CLI
