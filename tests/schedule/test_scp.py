"""Sequential convex programming (drumctl.schedule.scp)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drumctl import regions
from drumctl import schedule as sch
from drumctl.errors import ScheduleInfeasibleError, ValidationError
from drumctl.schedule.problem import _run_lengths
from drumctl.schedule.scp import _sensitivity


def test_sensitivity_matches_finite_differences(model, cataract):
    p = sch.make_problem(model, cataract, from_rpm=40.0, horizon=6, max_ramp=None)
    rpm = np.array([55.0, 70.0, 95.0, 130.0, 150.0, 170.0])  # between identified speeds
    B = np.eye(6)
    G = _sensitivity(p, rpm, p.simulate(rpm), B)
    h = 1e-4
    for j in range(6):
        up, dn = rpm.copy(), rpm.copy()
        up[j] += h
        dn[j] -= h
        fd = (p.errors(p.simulate(up))[1:] - p.errors(p.simulate(dn))[1:]) / (2 * h)
        assert np.allclose(G[:, :, j], fd, atol=1e-9, rtol=1e-5)
    assert np.abs(G).max() > 1e-5  # the check is not vacuous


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
    runs = _run_lengths(r.rpm, 1e-6)
    assert min(runs[:-1]) >= 3


def test_mixing_target_is_reached(model):
    tagged = regions.tag(model, np.arange(0, 88, 2), rpm=40.0)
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
    r = sch.solve_scp(p, max_iter=15)
    assert p.violations(r.rpm) == []


def test_scp_between_identified_speeds(model):
    # Bounds that hold no identified speed: the level start does not exist, SCP still works.
    tgt = sch.distribution_target(model, model.stationary(160.0))
    p = sch.make_problem(model, tgt, from_rpm=40.0, horizon=8, max_ramp=5.0, bounds=(41.0, 61.0))
    r = sch.solve_scp(p, max_iter=15)
    assert p.violations(r.rpm) == []


@pytest.mark.parametrize("norm", ["sq", "l1"])
def test_scp_improves_on_a_start_that_never_moves(model, norm):
    # staying at 40 rpm is the best level schedule here, but not a stationary point of the
    # continuous problem: its linearisation points towards 120 rpm, and SCP must follow it
    tgt = sch.distribution_target(model, model.stationary(120.0))
    p = sch.make_problem(model, tgt, from_rpm=40.0, horizon=8, max_ramp=20.0, norm=norm,
                         lam=1e-4)
    stay = np.full(8, 40.0)
    r = sch.solve_scp(p, start=stay)
    assert p.violations(r.rpm) == []
    assert r.cost < 0.95 * p.cost(stay)
    assert r.rpm[-1] > 45.0
    one = sch.solve_scp(p, start=stay, max_iter=1)   # a single iteration is allowed
    assert one.iterations == 1 and one.cost <= p.cost(stay)


def test_scp_with_a_single_allowed_speed_returns_it_at_once(model):
    import time

    tgt = sch.distribution_target(model, model.stationary(200.0))
    p = sch.make_problem(model, tgt, from_rpm=120.0, horizon=4, max_ramp=40.0,
                         bounds=(120.0, 120.0))
    t0 = time.perf_counter()
    r = sch.solve_scp(p)
    elapsed = time.perf_counter() - t0
    np.testing.assert_array_equal(r.rpm, np.full(4, 120.0))
    assert 0.0 < r.seconds <= elapsed
