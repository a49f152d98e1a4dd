"""Tests of the speed-scheduled surrogate on plain matrices (fast; no DEM)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drumctl import markov, regions
from drumctl.analysis import stationary_distribution
from drumctl.cells import CellGrid
from drumctl.errors import StoreError, ValidationError
from drumctl.stochastic import counts_to_P, project_columns_to_simplex
from drumctl.surrogate import METHODS, SpeedScheduledModel, along_speed

from factories import RPMS, N, random_counts, random_surrogate, ref_counts_to_P


@pytest.fixture
def model():
    return random_surrogate()


# -- construction ------------------------------------------------------------------------------

def test_from_matrices_sorts_speeds_and_keeps_pairs(model):
    perm = [2, 0, 3, 1]
    m2 = SpeedScheduledModel.from_matrices(np.array(RPMS)[perm], model.P_stack[perm],
                                           model.counts[perm])
    assert m2.rpms.tolist() == RPMS
    np.testing.assert_array_equal(m2.P_stack, model.P_stack)
    np.testing.assert_array_equal(m2.counts, model.counts)
    np.testing.assert_array_equal(m2.visited, model.visited)
    assert not model.visited[0, 3] and not model.visited[3, 5] and model.visited[1].all()


@pytest.mark.parametrize("bad, match", [
    (dict(rpms=[40.0, 40.0, 150.0, 220.0]), "appears twice"),
    (dict(rpms=[40.0, 100.0, 150.0]), "one matrix per speed"),
    (dict(rpms=[40.0, np.nan, 150.0, 220.0]), "finite"),
    (dict(P_scale=1.1), "sums to"),
    (dict(P_neg=True), "< 0"),
    (dict(counts_shape=True), "counts has shape"),
    (dict(method="spline9"), "method"),
])
def test_from_matrices_rejects_bad_input(model, bad, match):
    rpms = bad.get("rpms", RPMS)
    P = model.P_stack.copy()
    if "P_scale" in bad:
        P[1, :, 2] *= bad["P_scale"]
    if bad.get("P_neg"):
        P[1, 0, 2] = -0.1
        P[1, 1, 2] += 0.1
    counts = model.counts[:, :-1] if bad.get("counts_shape") else None
    with pytest.raises(ValidationError, match=match):
        SpeedScheduledModel.from_matrices(rpms, P, counts, method=bad.get("method", "linear"))


def test_count_weighted_needs_counts(model):
    m = SpeedScheduledModel.from_matrices(RPMS, model.P_stack)
    with pytest.raises(ValidationError, match="needs counts"):
        m.P(120.0, method="count-weighted")


def _fake_tm(P, rpm, lag=10, spr=10, grid=None, counts=None):
    return SimpleNamespace(P=P, rpm=rpm, lag=lag, samples_per_revolution=spr, grid=grid,
                           counts=counts, visited=None, scene=None)


def test_from_models_checks_consistency(model):
    tms = [_fake_tm(model.P_stack[i], r, counts=model.counts[i]) for i, r in enumerate(RPMS)]
    m = SpeedScheduledModel.from_models(tms)
    np.testing.assert_array_equal(m.P_stack, model.P_stack)
    assert m.lag_revolutions == 1.0
    # the same lag in revolutions at another sampling rate is fine
    tms[1] = _fake_tm(model.P_stack[1], RPMS[1], lag=20, spr=20)
    assert SpeedScheduledModel.from_models(tms).counts is None
    bad = list(tms)
    bad[2] = _fake_tm(model.P_stack[2], RPMS[2], lag=5, spr=10)
    with pytest.raises(ValidationError, match=r"models\[2\].*0.5 revolutions"):
        SpeedScheduledModel.from_models(bad)
    bad = list(tms)
    bad[3] = _fake_tm(np.eye(N + 1), RPMS[3])
    with pytest.raises(ValidationError, match=r"models\[3\].*13 cells"):
        SpeedScheduledModel.from_models(bad)
    bad = list(tms)
    bad[1] = _fake_tm(model.P_stack[1], RPMS[1], grid="other grid")
    with pytest.raises(ValidationError, match="different cell grid"):
        SpeedScheduledModel.from_models(bad)
    bad = list(tms)
    bad[0] = _fake_tm(model.P_stack[0], None)
    with pytest.raises(ValidationError, match="rpm = None"):
        SpeedScheduledModel.from_models(bad)
    # models on grids: equal grids combine, two different ones do not
    gridded = [_fake_tm(model.P_stack[i], r, grid=("polar", 3)) for i, r in enumerate(RPMS)]
    assert SpeedScheduledModel.from_models(gridded).grid == ("polar", 3)
    gridded[2] = _fake_tm(model.P_stack[2], RPMS[2], grid=("polar", 4))
    with pytest.raises(ValidationError, match=r"models\[2\].*different cell grid"):
        SpeedScheduledModel.from_models(gridded)


def test_visited_cells_from_matrices_alone_are_those_not_left_as_self_loops():
    # cell 0 empties into cell 1 at 10 rpm; cell 1 keeps its particles (a self-loop: never
    # seen to move) while it receives them; at 20 rpm both move
    P10 = np.array([[0.0, 0.0], [1.0, 1.0]])
    P20 = np.array([[0.5, 0.3], [0.5, 0.7]])
    m = SpeedScheduledModel.from_matrices([10.0, 20.0], [P10, P20])
    assert m.visited.tolist() == [[True, False], [True, True]]
    for name in ("rpms", "P_stack", "visited"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(m, name)[0] = 0
    with_counts = SpeedScheduledModel.from_matrices([10.0, 20.0], [P10, P20], np.ones((2, 2, 2)))
    with pytest.raises(ValueError, match="read-only"):
        with_counts.counts[0] = 0


# -- interpolation -----------------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
def test_P_reproduces_identified_speeds(model, method):
    for i, r in enumerate(RPMS):
        np.testing.assert_allclose(model.P(r, method=method), model.P_stack[i], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(w=st.floats(40.0, 220.0), method=st.sampled_from(METHODS))
def test_P_is_column_stochastic_everywhere(w, method):
    rng = np.random.default_rng(7)
    C = random_counts(rng, unvisited=[(1, 4)])
    m = SpeedScheduledModel.from_matrices(RPMS, ref_counts_to_P(C), C)
    P = m.P(w, method=method)
    assert P.min() >= 0.0
    np.testing.assert_allclose(P.sum(axis=0), 1.0, atol=1e-12)


def test_linear_is_elementwise_interpolation(model):
    np.testing.assert_allclose(model.P(70.0), 0.5 * (model.P_stack[0] + model.P_stack[1]))
    np.testing.assert_allclose(model.P(112.5), 0.75 * model.P_stack[1] + 0.25 * model.P_stack[2])


def test_count_weighted_equals_pooled_counts(model):
    # Independent reference: normalise the linearly weighted counts column by column.
    for w in (55.0, 120.0, 200.0):
        i = np.searchsorted(RPMS, w) - 1
        t = (w - RPMS[i]) / (RPMS[i + 1] - RPMS[i])
        pooled = (1 - t) * model.counts[i] + t * model.counts[i + 1]
        np.testing.assert_allclose(model.P(w, method="count-weighted"),
                                   ref_counts_to_P(pooled[None])[0], atol=1e-12)
    # a cell without data at 40 rpm takes its 100 rpm column as soon as the speed moves off 40
    np.testing.assert_allclose(model.P(41.0, method="count-weighted")[:, 3],
                               model.P_stack[1][:, 3])
    assert model.P(41.0, method="linear")[3, 3] > 0.9


def test_nearest_picks_nearest_lower_on_tie(model):
    np.testing.assert_array_equal(model.P(69.0, method="nearest"), model.P_stack[0])
    np.testing.assert_array_equal(model.P(70.0, method="nearest"), model.P_stack[0])
    np.testing.assert_array_equal(model.P(71.0, method="nearest"), model.P_stack[1])


def test_smooth_variant_differs_from_linear_and_needs_projection(model):
    spl = model._spline("cubic")(120.0)
    P = model.P(120.0, method="cubic")
    assert not np.allclose(P, model.P(120.0, method="linear"))
    # the raw spline is not stochastic; the projection is the nearest stochastic column
    assert np.abs(spl.sum(axis=0) - 1).max() > 1e-6 or spl.min() < 0
    np.testing.assert_allclose(P, project_columns_to_simplex(spl))


def test_outside_range_raises_unless_clamped(model):
    with pytest.raises(ValidationError, match=r"rpm = 250.0 .*\[40, 220\]"):
        model.P(250.0)
    with pytest.raises(ValidationError, match=r"rpm = 10"):
        model.dP(10)
    np.testing.assert_array_equal(model.P(250.0, clamp=True), model.P_stack[-1])
    np.testing.assert_array_equal(model.P(-5.0, clamp=True), model.P_stack[0])
    assert not model.dP(250.0, clamp=True).any()
    for bad in ("fast", np.nan, None, True):
        with pytest.raises(ValidationError, match="rpm"):
            model.P(bad)


@pytest.mark.parametrize("method", ["linear", "count-weighted", "pchip", "cubic"])
def test_dP_matches_finite_differences(model, method):
    for w in (57.3, 133.0, 190.1):
        h = 1e-4
        fd = (model.P(w + h, method=method) - model.P(w - h, method=method)) / (2 * h)
        d = model.dP(w, method=method)
        np.testing.assert_allclose(d, fd, atol=1e-6)
        np.testing.assert_allclose(d.sum(axis=0), 0.0, atol=1e-12)
        assert np.abs(d).max() > 0


def test_dP_at_a_knot_is_mean_of_one_sided_slopes(model):
    left = (model.P_stack[1] - model.P_stack[0]) / 60.0
    right = (model.P_stack[2] - model.P_stack[1]) / 50.0
    np.testing.assert_allclose(model.dP(100.0), 0.5 * (left + right))
    np.testing.assert_allclose(model.dP(40.0), left)
    last = (model.P_stack[3] - model.P_stack[2]) / 70.0
    np.testing.assert_allclose(model.dP(220.0), last)   # the upper end: its one side
    assert not model.dP(120.0, method="nearest").any()
    # count-weighted: the slope changes along an interval, so the mean of the two sides at
    # the knot is the mean of one-sided finite differences there
    h = 1e-6
    P0 = model.P(100.0, method="count-weighted")
    fd_left = (P0 - model.P(100.0 - h, method="count-weighted")) / h
    fd_right = (model.P(100.0 + h, method="count-weighted") - P0) / h
    np.testing.assert_allclose(model.dP(100.0, method="count-weighted"),
                               0.5 * (fd_left + fd_right), atol=1e-6)


def test_two_speeds_are_enough_for_the_smooth_variants(model):
    two = SpeedScheduledModel.from_matrices(RPMS[:2], model.P_stack[:2], model.counts[:2])
    for method in ("pchip", "cubic"):
        P = two.P(70.0, method=method)
        np.testing.assert_allclose(P.sum(axis=0), 1.0, atol=1e-12)
        assert P.min() >= 0.0


def test_count_weighted_columns_without_counts_at_either_speed_blend_linearly():
    # column 1 has no counts at 10 or 20 rpm (its P given, say, from elsewhere): the weights
    # fall back to the linear ones there
    P10 = np.array([[1.0, 0.2], [0.0, 0.8]])
    P20 = np.array([[0.5, 0.6], [0.5, 0.4]])
    C = np.zeros((2, 2, 2))
    C[0, 0, 0], C[1, :, 0] = 2.0, [1.0, 1.0]
    m = SpeedScheduledModel.from_matrices([10.0, 20.0], [P10, P20], C, method="count-weighted")
    np.testing.assert_allclose(m.P(12.5)[:, 1], 0.75 * P10[:, 1] + 0.25 * P20[:, 1])


# -- simulation -------------------------------------------------------------------------------

def test_simulate_matches_naive_loop_and_stays_stochastic(model):
    rng = np.random.default_rng(5)
    S0 = rng.dirichlet(np.ones(N), size=7).T
    sched = [40.0, 40.0, 75.0, 150.0, 150.0, 219.0, 120.0]
    S = model.simulate(S0, sched)
    assert S.shape == (len(sched) + 1, N, 7)
    ref = [S0]
    for w in sched:
        ref.append(model.P(w) @ ref[-1])
    np.testing.assert_allclose(S, np.array(ref), atol=1e-13)
    np.testing.assert_allclose(S.sum(axis=1), 1.0, atol=1e-12)
    assert S.min() >= 0
    one = model.simulate(S0[:, 2], sched, method="pchip")
    np.testing.assert_allclose(one, model.simulate(S0, sched, method="pchip")[:, :, 2])


def test_simulate_outputs_both_paths_agree(model):
    rng = np.random.default_rng(6)
    C = np.zeros((2, N))
    C[0, :5] = 1
    C[1, 5:] = 1
    sched = np.linspace(40, 220, 9)
    few = rng.dirichlet(np.ones(N), size=3).T      # m <= n + p: propagate the states
    many = rng.dirichlet(np.ones(N), size=40).T    # m > n + p: propagator path
    for S0 in (few, many):
        Y = model.simulate(S0, sched, outputs=C)
        np.testing.assert_allclose(Y, np.matmul(C, model.simulate(S0, sched)), atol=1e-13)


def test_simulate_validates(model):
    S0 = np.full(N, 1.0 / N)
    with pytest.raises(ValidationError, match="sums to"):
        model.simulate(2 * S0, [100.0])
    with pytest.raises(ValidationError, match=r"S0 has shape \(5,\)"):
        model.simulate(np.full(5, 0.2), [100.0])
    with pytest.raises(ValidationError, match="rpm = 300"):
        model.simulate(S0, [100.0, 300.0])
    with pytest.raises(ValidationError, match="outputs"):
        model.simulate(S0, [100.0], outputs=np.ones((2, 3)))
    assert model.simulate(S0, []).shape == (1, N)


def test_stationary_distribution_and_isolated_cells(model):
    P = model.P_stack[0]  # cell 3 unvisited: isolated self-loop
    s = stationary_distribution(P)
    np.testing.assert_allclose(P @ s, s, atol=1e-10)
    assert s[3] == 0 and abs(s.sum() - 1) < 1e-12


def test_stationary_ignores_cells_entered_but_never_left():
    # a particle's last move went into cell 5, which no particle was seen to leave: the
    # self-loop P keeps there must not become a trap that the whole bed drains into
    rng = np.random.default_rng(3)
    C = random_counts(rng)
    C[:, :, 5] = 0.0
    C[:, 5, :] = 0.0
    C[:, 5, 2] = 1.0
    m = SpeedScheduledModel.from_matrices(RPMS, ref_counts_to_P(C), C)
    P = m.P(RPMS[1])
    assert P[5, 5] == 1.0 and P[5, 2] > 0.0
    s = m.stationary(RPMS[1])
    assert s[5] == 0.0 and s.max() < 0.5
    # the stationary distribution of the chain without the move into the dead end
    C[:, 5, 2] = 0.0
    np.testing.assert_allclose(s, stationary_distribution(ref_counts_to_P(C)[1]), atol=1e-12)


# -- files -----------------------------------------------------------------------------------

def test_write_read_roundtrip(model, tmp_path):
    p = model.write(tmp_path / "s.h5")
    m2 = SpeedScheduledModel.read(p)
    np.testing.assert_array_equal(m2.rpms, model.rpms)
    np.testing.assert_array_equal(m2.P_stack, model.P_stack)
    np.testing.assert_array_equal(m2.counts, model.counts)
    np.testing.assert_array_equal(m2.visited, model.visited)
    assert m2.lag_revolutions == model.lag_revolutions and m2.method == model.method
    (tmp_path / "junk.h5").write_bytes(b"not hdf5 at all")
    with pytest.raises(StoreError, match="not a readable HDF5"):
        SpeedScheduledModel.read(tmp_path / "junk.h5")


def test_write_read_roundtrip_with_grid_and_scene(model, tmp_path):
    cells = pytest.importorskip("drumctl.cells")
    from drumctl.scene import Scene

    scene = Scene.paper()
    grid = cells.CellGrid.paper(2 * scene.drum.radius)
    P = np.stack([np.eye(grid.n_cells)] * 2)
    m = SpeedScheduledModel.from_matrices([40.0, 80.0], P, grid=grid, scene=scene)
    m2 = SpeedScheduledModel.read(m.write(tmp_path / "g.h5"))
    assert m2.grid == grid
    assert m2.scene.to_toml() == scene.to_toml()


def test_observed_regimes_follow_their_speeds_and_round_trip(tmp_path):
    P = np.stack([np.eye(3)] * 4)
    # given out of speed order: each label must stay with its speed
    m = SpeedScheduledModel.from_matrices(
        [150.0, 40.0, 260.0, 210.0], P,
        regimes=["cascading", "rolling", "centrifuging", "unknown"])
    assert m.regimes == ("rolling", "cascading", "unknown", "centrifuging")
    # nearest identified speed, the lower on a tie; nothing outside the identified range
    assert m.regime(94.0) == "rolling" and m.regime(96.0) == "cascading"
    assert m.regime(95.0) == "rolling" and m.regime(240.0) == "centrifuging"
    assert m.regime(30.0) == "unknown" and m.regime(300.0) == "unknown"
    assert SpeedScheduledModel.read(m.write(tmp_path / "r.h5")).regimes == m.regimes
    assert SpeedScheduledModel.from_matrices([1.0, 2.0], P[:2]).regimes == ("unknown",) * 2
    with pytest.raises(ValidationError, match="'slumping' is not allowed"):
        SpeedScheduledModel.from_matrices([1.0, 2.0], P[:2], regimes=["rolling", "slumping"])
    with pytest.raises(ValidationError, match="one per speed"):
        SpeedScheduledModel.from_matrices([1.0, 2.0], P[:2], regimes=["rolling"])


def test_from_models_takes_the_regime_each_model_observed():
    rng = np.random.default_rng(2)
    models = []
    for rpm, label in ((40.0, "rolling"), (250.0, None)):
        m = markov.estimate(rng.integers(0, 4, size=(30, 8)), 1, rpm=rpm, n_cells=4)
        if label is not None:
            m.meta["regime"] = label
        models.append(m)
    assert SpeedScheduledModel.from_models(models).regimes == ("rolling", "unknown")


# -- analysis along the speed and transient identification ---------------------------------------

def test_along_speed_matches_analysis_of_interpolated_P(model):
    from drumctl import analysis

    res = along_speed(model, [40.0, 77.0, 150.0], method="pchip")
    assert res.cdi.shape == (3,) and res.u1.shape == (3, N)
    for q, w in enumerate(res.rpm):
        P = model.P(w, method="pchip")
        assert res.cdi[q] == pytest.approx(analysis.cdi(P), rel=1e-10)
        np.testing.assert_allclose(res.u1[q], analysis.u1(P))
        np.testing.assert_allclose(res.r[q], analysis.modes(P)[0])
    assert along_speed(model).rpm.size == 50


# -- the command line (in-process) ------------------------------------------------------------


def test_smooth_variants_keep_the_sparsity_of_the_neighbouring_speeds():
    # Regression: projecting a spline column that sums to < 1 onto the whole simplex raised
    # every entry, so particles leaked into cells the bed never visits, which then trapped them.
    rng = np.random.default_rng(12)
    n = 10
    Ps = []
    for _ in range(5):
        P = np.eye(n)
        P[:6, :6] = rng.dirichlet(np.ones(6) * 0.5, size=6).T  # the bed: cells 0-5
        Ps.append(P)
    Ps[4][:8, :8] = rng.dirichlet(np.ones(8) * 0.5, size=8).T  # fastest speed reaches 6, 7
    m = SpeedScheduledModel.from_matrices([30.0, 60.0, 90.0, 120.0, 150.0], np.stack(Ps))
    for method in ("pchip", "cubic"):
        P = m.P(75.0, method=method)
        assert not P[6:, :6].any() and not P[:6, 6:].any()
        np.testing.assert_allclose(P.sum(axis=0), 1.0, atol=1e-12)
        s = m.stationary(75.0, method=method)
        assert s[6:].sum() == 0 and abs(s.sum() - 1) < 1e-12
        d = m.dP(75.0, method=method)
        assert not d[6:, :6].any()
    X = rng.normal(size=(5, 3))
    sup = rng.random((5, 3)) < 0.6
    sup[0] = True
    Y = project_columns_to_simplex(X, sup)
    assert not Y[~sup].any()
    for j in range(3):  # equals the plain projection of the allowed entries alone
        np.testing.assert_allclose(Y[sup[:, j], j],
                                   project_columns_to_simplex(X[sup[:, j], j][:, None])[:, 0])


@pytest.mark.parametrize("method", METHODS)
def test_identified_speeds_give_the_identified_matrix_bit_for_bit(model, method):
    for i, r in enumerate(RPMS):
        assert np.array_equal(model.P(r, method=method), model.P_stack[i])


def test_stationary_of_a_centrifuging_bed_is_the_observed_bed():
    # At a centrifuging speed every particle stays in its cell: P is the identity on the visited
    # cells, the stationary distribution is not unique, and the bed observed there is the answer.
    n = 4
    counts = np.zeros((2, n, n))
    counts[0] = [[5, 1, 0, 0], [1, 5, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]  # mixes cells 0 and 1
    counts[1] = np.diag([30.0, 10.0, 20.0, 0.0])                       # frozen bed
    P = np.zeros((2, n, n))
    for k in range(2):
        tot = counts[k].sum(axis=0)
        P[k] = np.where(tot > 0, counts[k] / np.where(tot > 0, tot, 1), np.eye(n))
    model = SpeedScheduledModel.from_matrices([100.0, 300.0], P, counts)
    np.testing.assert_allclose(model.stationary(300.0), [0.5, 1 / 6, 1 / 3, 0.0])
    np.testing.assert_allclose(model.stationary(100.0), [0.5, 0.5, 0.0, 0.0])


# -- start-up operator: the first revolution out of a bed at rest ------------------------------


def test_from_rest_uses_the_startup_operator_for_the_first_step_only(model):
    rng = np.random.default_rng(5)
    Cs = random_counts(rng, k=2)
    m = model.with_startup([60.0, 180.0], Cs)
    Ps = ref_counts_to_P(Cs)
    S0 = rng.dirichlet(np.ones(N))
    sched = [120.0, 120.0, 200.0]
    S = m.simulate(S0, sched, from_rest=True)
    t = (120.0 - 60.0) / 120.0
    S1 = ((1 - t) * Ps[0] + t * Ps[1]) @ S0
    np.testing.assert_allclose(S[1], S1, rtol=1e-13)
    np.testing.assert_allclose(S[2:], model.simulate(S1, sched[1:])[1:], rtol=1e-12)
    # without from_rest the start-up operator is not used; outside its speeds it clamps
    np.testing.assert_array_equal(m.simulate(S0, sched), model.simulate(S0, sched))
    S_hi = m.simulate(S0, [220.0], from_rest=True)
    np.testing.assert_allclose(S_hi[1], Ps[1] @ S0, rtol=1e-13)
    # the bed at rest is where the start-up runs began
    occ = Cs.sum(axis=(0, 1))
    np.testing.assert_allclose(m.rest_occupancy(), occ / occ.sum())


def test_startup_moves_cells_the_steady_bed_never_visits():
    # Cell 2 is a corner of the flat settled bed: the moving bed never visits it, so the steady
    # operator keeps its self-loop and freezes whatever starts there; at start-up, particles in
    # it are observed to flow to cells 0 and 1.
    steady = np.array([[[0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [0.0, 0.0, 1.0]]] * 2)
    C = np.array([[5.0, 5.0, 0.0], [5.0, 5.0, 0.0], [0.0, 0.0, 0.0]])
    m = SpeedScheduledModel.from_matrices([40.0, 80.0], steady, C[None].repeat(2, 0))
    up = np.array([[[4.0, 4.0, 3.0], [4.0, 4.0, 3.0], [0.0, 0.0, 0.0]]] * 2)
    m = m.with_startup([40.0, 80.0], up)
    S0 = np.array([0.4, 0.4, 0.2])
    frozen = m.simulate(S0, [60.0] * 3)
    moving = m.simulate(S0, [60.0] * 3, from_rest=True)
    assert frozen[-1][2] == pytest.approx(0.2)
    assert moving[1][2] == 0.0 and moving[-1] == pytest.approx([0.5, 0.5, 0.0])


def test_startup_validation_and_files(model, tmp_path):
    with pytest.raises(ValidationError, match="no start-up operator"):
        model.simulate(np.full(N, 1.0 / N), [100.0], from_rest=True)
    with pytest.raises(ValidationError, match="shape"):
        model.with_startup([60.0], np.ones((1, N, N + 1)))
    with pytest.raises(ValidationError, match="cell grid"):
        markov.with_startup_runs(model, [])
    with pytest.raises(ValidationError, match="without any transition"):
        model.with_startup([60.0, 90.0], np.stack([np.ones((N, N)), np.zeros((N, N))]))
    rng = np.random.default_rng(2)
    Cs = random_counts(rng, k=2)
    m = model.with_startup([60.0, 180.0], Cs)
    assert model.startup is None  # a copy: the original is unchanged
    back = SpeedScheduledModel.read(m.write(tmp_path / "s.h5"))
    np.testing.assert_array_equal(back.startup.counts, m.startup.counts)
    np.testing.assert_array_equal(back.startup.rpms, [60.0, 180.0])
    S0 = np.full(N, 1.0 / N)
    np.testing.assert_array_equal(back.simulate(S0, [100.0] * 3, from_rest=True),
                                  m.simulate(S0, [100.0] * 3, from_rest=True))
    # combining more counts keeps the start-up operator
    assert markov.with_transients(m, np.zeros_like(m.counts)).startup is m.startup


def test_a_model_of_one_speed_is_that_matrix_everywhere_it_is_defined():
    P = np.array([[0.9, 0.2], [0.1, 0.8]])
    m = SpeedScheduledModel.from_matrices([100.0], P[None])
    assert np.array_equal(m.P(100.0), P)
    # stationary of the pair: pi0 * 0.1 = pi1 * 0.2
    assert m.stationary(100.0) == pytest.approx([2 / 3, 1 / 3])
    with pytest.raises(ValidationError, match="at least 2 identified speeds"):
        m.dP(100.0)


@pytest.mark.parametrize("call, match", [
    (lambda m: project_columns_to_simplex(np.full((2, 2), np.nan)), "X has shape"),
    (lambda m: SpeedScheduledModel.from_matrices(RPMS, m.P_stack, -np.ones(m.P_stack.shape)),
     "negative"),
    (lambda m: SpeedScheduledModel.from_matrices(RPMS, m.P_stack, visited=np.ones((2, 2))),
     "visited has shape"),
    (lambda m: SpeedScheduledModel.from_matrices(RPMS, m.P_stack, method="count-weighted"),
     "needs counts"),
    (lambda m: SpeedScheduledModel.from_matrices(RPMS, m.P_stack, lag_revolutions=0.0),
     "lag_revolutions"),
    (lambda m: SpeedScheduledModel.from_matrices(RPMS, m.P_stack, grid=CellGrid.paper(0.1)),
     "grid has 88 cells"),
    (lambda m: SpeedScheduledModel.from_models([]), "models is empty"),
    (lambda m: m.P(100.0, method="cubic-ish"), "method = 'cubic-ish'"),
    (lambda m: regions.tag(m, [0, 1], rpm=100.0, weights="heavy"), "weights = 'heavy'"),
    (lambda m: regions.tag(m, [0, 1], weights="stationary"), "needs rpm"),
    (lambda m: regions.tag(m, "left-half"), "needs a model with a cell grid"),
    (lambda m: regions.tag(m, np.ones(3, bool)), "cells mask has shape"),
    (lambda m: regions.tag(m, 2.5), "cells = 2.5"),
    (lambda m: markov.with_transients(m, -np.ones(m.P_stack.shape)), "negative"),
    (lambda m: counts_to_P(np.ones(3)), "counts has shape"),
    (lambda m: counts_to_P(-np.ones((2, 2))), "negative"),
    (lambda m: markov.pool_counts_by_speed(np.zeros((5, 2), int), np.ones(4), RPMS, 1),
     "shape"),
    (lambda m: m.simulate(np.full(N, 1 / N), [[100.0]]), "rpm_schedule"),
])
def test_bad_arguments_are_named(model, call, match):
    with pytest.raises(ValidationError, match=match):
        call(model)
