"""The exact level search (drumctl.schedule.levels)."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drumctl import schedule as sch
from drumctl.errors import ScheduleInfeasibleError, ValidationError
from drumctl.surrogate import SpeedScheduledModel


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


@pytest.mark.parametrize("norm, dwell", [("l1", 1), ("sq", 1), ("sq", 2)])
def test_level_search_is_the_global_optimum(model, cataract, norm, dwell):
    levels = [80.0, 160.0, 200.0]
    p = sch.make_problem(model, cataract, from_rpm=80.0, horizon=5, max_ramp=80.0,
                         bounds=(80.0, 200.0), norm=norm, dwell=dwell)
    r = sch.solve_milp(p, levels=levels)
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
    a = sch.solve_milp(p)
    b = sch.solve_milp(p, engine="cvxpy", time_limit=60)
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


def test_unreachable_band_is_dropped_alike_by_both_engines(small_model):
    # Levels 40, 120, 200 rpm: in one revolution from 40 rpm the cataracting band (200) is out
    # of reach; both engines design without the final-band constraint and agree.
    tgt = sch.regime_target(small_model, "cataracting")
    p = sch.make_problem(small_model, tgt, from_rpm=40.0, horizon=1, max_ramp=80.0,
                         norm="l1")
    a = sch.solve_milp(p)
    b = sch.solve_milp(p, engine="cvxpy")
    assert not a.reached and not b.reached
    assert a.cost == pytest.approx(b.cost, rel=1e-6)
    assert a.cost == pytest.approx(min(p.cost([40.0]), p.cost([120.0])), rel=1e-12)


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
    r = sch.solve_milp(p)
    cost, _ = brute_force(p, p.model.rpms)
    assert r.converged
    assert r.cost == pytest.approx(cost, rel=1e-9, abs=1e-15)


@pytest.fixture(scope="module")
def tiny_entries_model(small_model):
    """small_model with a few transitions of 1e-8 (below the MILP's data grid of 1e-6)."""
    Ps = np.array(small_model.P_stack)
    Ps[:, 0, 1:4] = 1e-8
    return SpeedScheduledModel.from_matrices(small_model.rpms, Ps / Ps.sum(axis=1, keepdims=True))


@pytest.mark.parametrize("speed, dwell", [(40.0, 1), (120.0, 2), (200.0, 1), (200.0, 2)])
def test_cvxpy_milp_finds_the_brute_force_optimum_for_each_target(tiny_entries_model, speed,
                                                                   dwell):
    import time

    # the bed of each speed as the target: each has its own best schedule
    model = tiny_entries_model
    tgt = sch.distribution_target(model, model.stationary(speed))
    p = sch.make_problem(model, tgt, from_rpm=120.0, horizon=3, max_ramp=80.0,
                         norm="l1", lam=1e-4, dwell=dwell)
    t0 = time.perf_counter()
    r = sch.solve_milp(p, engine="cvxpy", time_limit=60)
    elapsed = time.perf_counter() - t0
    cost, best = brute_force(p, model.rpms)
    assert r.converged
    assert r.cost == pytest.approx(cost, rel=1e-6, abs=1e-9)
    assert np.array_equal(r.rpm, best) and p.violations(r.rpm) == []
    assert 0.0 < r.seconds <= elapsed
    if r.bound is not None:
        # the bound is of the program on the rounded data (entries of P below 1e-6 zeroed,
        # S0 on a 1e-6 grid), which can move an l1 cost by up to K n 1e-6 (3.6e-5 here)
        assert r.bound <= r.cost + 3 * 12 * 1e-6


def test_cvxpy_milp_refuses_a_first_level_out_of_ramp(small_model):
    tgt = sch.distribution_target(small_model, small_model.stationary(200.0))
    p = sch.make_problem(small_model, tgt, from_rpm=120.0, horizon=2, max_ramp=30.0,
                         norm="l1", bounds=(40.0, 200.0))
    with pytest.raises(ScheduleInfeasibleError, match="within max_ramp = 30"):
        sch.solve_milp(p, engine="cvxpy", levels=[40.0, 200.0])


def test_a_band_reached_only_after_several_ramps_is_kept(small_model):
    # 40 -> 120 -> 200 rpm: the cataracting band (200) is two ramps of 80 away, so the search
    # must keep it (the shortcut for an unreachable band must not fire) and end in it, although
    # the speed-change penalty alone would keep the drum at 40 rpm
    tgt = sch.regime_target(small_model, "cataracting")
    p = sch.make_problem(small_model, tgt, from_rpm=40.0, horizon=4, max_ramp=80.0, norm="l1",
                         lam=1.0)
    free = sch.solve_milp(replace(p, end_in_band=False))
    assert free.rpm[-1] < 200.0
    r = sch.solve_milp(p)
    assert r.rpm[0] <= 120.0 and r.rpm[-1] == 200.0
    cost, _ = brute_force(p, p.model.rpms)
    assert r.cost == pytest.approx(cost, rel=1e-12)


def _undominated_one_by_one(Y, cost, lev, run, Ck, mask):
    """The dominance rule as stated: in order of cost, a node is dropped when a node kept
    before it, of the same level and dwell count, bounds its cost."""
    out = mask.copy()
    for key in {(a, b) for a, b, m in zip(lev, run, mask) if m}:
        idx = [i for i in np.argsort(cost, kind="stable")
               if mask[i] and (lev[i], run[i]) == key]
        kept = []
        for b in idx:
            if any(cost[a] + Ck * np.abs(Y[a] - Y[b]).sum() <= cost[b] for a in kept):
                out[b] = False
            else:
                kept.append(b)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_block_dominance_drops_what_the_one_by_one_rule_drops(seed):
    from drumctl.schedule.levels import _undominated

    rng = np.random.default_rng(seed)
    N, n = 700, 5  # groups larger than one block of candidates
    Y = rng.dirichlet(np.ones(n), size=60)[rng.integers(0, 60, N)]  # repeated states too
    cost = rng.random(N)
    lev, run = rng.integers(0, 2, N), rng.integers(1, 3, N)
    mask = rng.random(N) < 0.9
    # the two cheapest nodes of a group in one state: the second is dominated by the first
    cost = 0.01 + cost
    cost[:2], Y[1], lev[1], run[1], mask[:2] = (0.0, 0.001), Y[0], lev[0], run[0], True
    Ck = [0.05, 0.3, 1.0, 3.0, 0.5, 0.1][seed]
    got = _undominated(Y, cost, lev, run, Ck, mask)
    want = _undominated_one_by_one(Y, cost, lev, run, Ck, mask)
    assert 0 < got.sum() < mask.sum()  # some nodes dropped, some kept
    np.testing.assert_array_equal(got, want)


def test_a_node_budget_stops_the_search_where_it_says(small_model):
    tgt = sch.regime_target(small_model, "cataracting")
    p = sch.make_problem(small_model, tgt, from_rpm=40.0, horizon=8, norm="l1")
    full = sch.solve_milp(p)
    assert full.converged and full.iterations > 10
    limit = full.iterations // 2
    cut = sch.solve_milp(p, node_limit=limit)
    assert not cut.converged and limit <= cut.iterations < full.iterations
    assert cut.cost >= full.cost - 1e-12 and cut.bound <= full.cost + 1e-12
    again = sch.solve_milp(p, node_limit=limit)
    np.testing.assert_array_equal(again.rpm, cut.rpm)
    with pytest.raises(ValidationError, match="node_limit = 0"):
        sch.solve_milp(p, node_limit=0)
