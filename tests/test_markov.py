"""Counting, estimation, posterior, Chapman-Kolmogorov and files of TransitionModel."""

import numpy as np
import pytest

from drumctl import markov as mk
from drumctl.analysis import cdi
from drumctl.cells import CellGrid
from drumctl.errors import StoreError, ValidationError
from drumctl.scene import Scene
from drumctl.trajectory import Trajectory, read_liggghts_dump


def simulate_chain(P, n_particles, n_samples, rng, start=None):
    """Cell trajectories of independent walkers under column-stochastic P."""
    n = P.shape[0]
    cum = np.cumsum(P, axis=0)
    x = np.empty((n_samples, n_particles), dtype=np.int64)
    x[0] = rng.integers(0, n, n_particles) if start is None else start
    for t in range(1, n_samples):
        u = rng.random(n_particles)
        x[t] = np.minimum((u[None, :] > cum[:, x[t - 1]]).sum(axis=0), n - 1)
    return x


def random_P(n, rng, power=1.0):
    A = rng.random((n, n)) ** power
    return A / A.sum(axis=0)


def count_reference(traj, lag, mode, start_mask=None, n_cells=None):
    traj = np.asarray(traj)
    n = traj.max() + 1 if n_cells is None else n_cells
    C = np.zeros((n, n), dtype=int)
    step = 1 if mode == "sliding" else lag
    for t in range(0, traj.shape[0] - lag, step):
        if start_mask is not None and not start_mask[t]:
            continue
        for p in range(traj.shape[1]):
            a, b = traj[t, p], traj[t + lag, p]
            if a >= 0 and b >= 0:
                C[b, a] += 1
    return C


# ---------------------------------------------------------------------- counting
@pytest.mark.parametrize("mode", ["sliding", "strided"])
@pytest.mark.parametrize("lag", [1, 3, 7])
def test_counts_match_slow_reference(mode, lag):
    rng = np.random.default_rng(lag)
    traj = rng.integers(-1, 6, size=(50, 9))
    mask = rng.random(50) < 0.6
    assert np.array_equal(mk.count_transitions(traj, lag, mode), count_reference(traj, lag, mode))
    assert np.array_equal(mk.count_transitions(traj, lag, mode, start_mask=mask, n_cells=8),
                          count_reference(traj, lag, mode, mask, n_cells=8))


def test_strided_counts_by_hand():
    # one particle: cells 0 1 2 0 1 2 0; lag 2 strided: starts 0, 2, 4 -> 0->2, 2->1, 1->0
    traj = np.array([0, 1, 2, 0, 1, 2, 0])[:, None]
    C = mk.count_transitions(traj, 2, "strided")
    expect = np.zeros((3, 3), int)
    expect[2, 0] = expect[1, 2] = expect[0, 1] = 1
    assert np.array_equal(C, expect)
    assert mk.count_transitions(traj, 2, "sliding").sum() == 5


@pytest.mark.parametrize("bad, match", [
    (dict(cell_traj=[[0, -2]], lag=1), ">= 0"),
    (dict(cell_traj=[[0, 1], [1, 0]], lag=0), "lag"),
    (dict(cell_traj=[[0, 5], [1, 0]], lag=1, n_cells=3), "n_cells = 3"),
    (dict(cell_traj=[[0.5, 1]], lag=1), "integer"),
    (dict(cell_traj=np.zeros((2, 2, 2), int), lag=1), "shape"),
    (dict(cell_traj=[[0], [1]], lag=1, mode="overlap"), "mode"),
    (dict(cell_traj=[[0], [1]], lag=1, start_mask=[True]), "start_mask"),
])
def test_count_validation(bad, match):
    with pytest.raises(ValidationError, match=match):
        mk.count_transitions(**bad)


# ---------------------------------------------------------------------- estimation
def test_estimate_is_stochastic_keeps_self_loops_and_records_visits():
    traj = np.array([[0, 1], [1, 1], [0, 1], [1, 3]])
    m = mk.estimate(traj, 1, n_cells=5)
    assert np.allclose(m.P.sum(axis=0), 1.0)
    assert m.visited.tolist() == [True, True, False, True, False]
    assert m.P[2, 2] == 1.0 and m.P[4, 4] == 1.0
    # cell 3 is visited but never left within the data: self-loop as well
    assert m.P[3, 3] == 1.0
    assert m.P[:, 0].tolist() == [0, 1, 0, 0, 0]
    assert m.P[:, 1].tolist() == pytest.approx([1 / 4, 2 / 4, 0, 1 / 4, 0])


def test_estimate_recovers_the_generating_chain():
    rng = np.random.default_rng(0)
    P = random_P(6, rng, power=3)
    traj = simulate_chain(P, 400, 300, rng)
    m = mk.estimate(traj, 1)
    n_from = m.counts.sum(axis=0)
    se = np.sqrt(P * (1 - P) / n_from)
    assert np.all(np.abs(m.P - P) < 5 * se + 1e-12)
    # at lag 3 the chain is P^3
    m3 = mk.estimate(traj, 3)
    assert np.abs(m3.P - np.linalg.matrix_power(P, 3)).max() < 0.02


def test_estimate_from_counts_and_model_validation():
    C = np.array([[3, 0], [1, 0]])
    m = mk.estimate_from_counts(C, lag=2, samples_per_revolution=4, rpm=10.0)
    assert m.P.tolist() == [[0.75, 0.0], [0.25, 1.0]]
    assert m.lag_revolutions == 0.5
    assert np.allclose(m.effective_counts, C / 2)
    with pytest.raises(ValidationError, match="column-stochastic"):
        mk.TransitionModel(np.ones((2, 2)), C, [True, True], 1, 1)
    with pytest.raises(ValidationError, match="counts"):
        mk.estimate_from_counts([[1, -1], [0, 1]], lag=1, samples_per_revolution=1)
    with pytest.raises(ValidationError, match="grid has 88"):
        mk.estimate_from_counts(C, lag=1, samples_per_revolution=1, grid=CellGrid.paper(0.1))


def test_parse_lag():
    assert mk.parse_lag("1rev", 10) == 10
    assert mk.parse_lag("0.5rev", 10) == 5
    assert mk.parse_lag("7", 10) == 7
    assert mk.parse_lag(3, 10) == 3
    for bad in ("0.25rev", "abc", "0", "1.5"):
        with pytest.raises(ValidationError):
            mk.parse_lag(bad, 10)


def _rigid_rotation(spr, n_rev, n_particles, rng, radius=0.045):
    """Particles turning with the drum as a solid body (a centrifuging bed)."""
    r = radius * np.sqrt(rng.random(n_particles))
    a0 = rng.random(n_particles) * 2 * np.pi
    angle = 2 * np.pi * np.arange(n_rev * spr + 1) / spr
    a = a0[None, :] + angle[:, None]
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=2)


def test_rigid_rotation_gives_identity_per_revolution_and_flip_per_half():
    rng = np.random.default_rng(5)
    spr = 8
    pos = _rigid_rotation(spr, 4, 300, rng)
    scene = Scene.paper()
    traj = Trajectory.from_arrays(pos, spr, rpm=250.0, scene=scene)
    m = mk.estimate_from_trajectory(traj)  # paper grid from the scene, lag one revolution
    assert m.grid == CellGrid.paper(0.1) and m.rpm == 250.0 and m.lag == spr
    assert np.allclose(m.P, np.eye(88))
    assert cdi(m.P) == pytest.approx(0.0, abs=1e-12)
    half = mk.estimate_from_trajectory(traj, lag="0.5rev")
    # half a turn maps every point to minus itself, and the square grid onto itself: P is the
    # permutation taking each visited cell to its mirror cell through the axis
    grid = CellGrid.paper(0.1)
    mirror = grid.assign(-grid.centres)
    v = np.flatnonzero(half.visited)
    assert np.allclose(half.P[:, v], np.eye(88)[:, mirror[v]])
    # each cell <-> mirror pair is a two-cell flip with eigenvalues 1 and -1: pi per pair
    assert np.all(mirror[v] != v)
    assert cdi(half.P) == pytest.approx(np.pi * v.size / 2, rel=1e-9)


def test_trajectory_without_scene_needs_a_grid_and_mixed_rpm_gives_none():
    rng = np.random.default_rng(6)
    pos = _rigid_rotation(4, 2, 10, rng)
    traj = Trajectory.from_arrays(pos, 4, rpm=np.linspace(10, 20, pos.shape[0]))
    with pytest.raises(ValidationError, match="grid is required"):
        mk.estimate_from_trajectory(traj)
    m = mk.estimate_from_trajectory(traj, CellGrid.polar(0.1, 2, 4))
    assert m.rpm is None and m.n_cells == 8


def test_liggghts_dump_and_arrays_give_the_same_model(tmp_path):
    rng = np.random.default_rng(7)
    pos = _rigid_rotation(4, 3, 12, rng)
    pos += rng.normal(scale=0.004, size=pos.shape)
    pos = np.clip(pos, -0.035, 0.035)
    ids = rng.permutation(12) + 100
    lines = []
    for k, frame in enumerate(pos):
        order = rng.permutation(12)  # dumps list atoms in any order
        lines += ["ITEM: TIMESTEP", str(1000 * k), "ITEM: NUMBER OF ATOMS", "12",
                  "ITEM: BOX BOUNDS pp pp pp", "-0.05 0.05", "-0.05 0.05", "0 0.01",
                  "ITEM: ATOMS id type x y z radius"]
        lines += [f"{ids[p]} 1 {float(frame[p, 0])!r} {float(frame[p, 1])!r} 0.005 0.0015"
                  for p in order]
    (tmp_path / "dump.drum").write_text("\n".join(lines) + "\n")
    dumped = read_liggghts_dump(tmp_path / "dump.drum", 4, rpm=30.0, time_step=1e-5)
    grid = CellGrid.paper(0.1)
    from_dump = mk.estimate_from_trajectory(dumped, grid)
    # the dump reader sorts particles by id
    direct = mk.estimate(grid.assign(pos[:, np.argsort(ids)]), 4, grid=grid)
    assert np.array_equal(from_dump.counts, direct.counts)
    assert from_dump.rpm == 30.0


# ---------------------------------------------------------------------- deeptime
def test_agreement_with_deeptime_after_transposition():
    deeptime = pytest.importorskip("deeptime")
    from deeptime.markov import TransitionCountEstimator
    from deeptime.markov.msm import MaximumLikelihoodMSM

    rng = np.random.default_rng(8)
    P = random_P(7, rng, power=2)
    traj = simulate_chain(P, 40, 400, rng)
    dtrajs = [traj[:, p] for p in range(traj.shape[1])]
    for lag in (1, 4):
        for ours, theirs in (("sliding", "sliding"), ("strided", "sample")):
            est = TransitionCountEstimator(lag, theirs, n_states=7).fit(dtrajs).fetch_model()
            C = mk.count_transitions(traj, lag, ours)
            assert np.array_equal(np.asarray(est.count_matrix), C.T)
            msm = MaximumLikelihoodMSM(reversible=False).fit(est).fetch_model()
            assert np.allclose(msm.transition_matrix, mk.estimate(traj, lag, mode=ours).P.T,
                               rtol=0, atol=1e-12)
        eff = TransitionCountEstimator(lag, "sliding-effective", n_states=7).fit(dtrajs)
        assert np.allclose(np.asarray(eff.fetch_model().count_matrix),
                           mk.estimate(traj, lag).effective_counts.T)
    assert deeptime.__version__


# ---------------------------------------------------------------------- posterior
def test_posterior_samples_are_stochastic_on_the_support_with_dirichlet_moments():
    C = np.array([[30, 0, 5], [10, 0, 0], [0, 0, 15]])
    m = mk.estimate_from_counts(C, lag=2, samples_per_revolution=2, mode="sliding")
    S = m.sample_P(4000, rng=1)
    assert S.shape == (4000, 3, 3)
    assert np.allclose(S.sum(axis=1), 1.0)
    zero = (C == 0)
    zero[1, 1] = False  # column 1 has no exits: self-loop 1
    assert np.all(S[:, zero] == 0.0) and np.all(S[:, 1, 1] == 1.0)
    # Dirichlet(alpha) with alpha = C / lag: mean C/sum, var p (1 - p) / (alpha0 + 1)
    alpha0 = C[:, 0].sum() / 2
    p = 30 / 40
    assert S[:, 0, 0].mean() == pytest.approx(p, abs=4 * np.sqrt(p * (1 - p) / alpha0 / 4000))
    assert S[:, 0, 0].var() == pytest.approx(p * (1 - p) / (alpha0 + 1), rel=0.1)
    # reproducible from a seed
    assert np.array_equal(m.sample_P(3, rng=5), m.sample_P(3, rng=5))


def _coverage(P1, lag, rng, reps=12, n_particles=60, n_samples=200):
    Ptrue = np.linalg.matrix_power(P1, lag)
    cover = {"lag": [], "none": []}
    for rep in range(reps):
        traj = simulate_chain(P1, n_particles, n_samples, rng)
        for corr in cover:
            m = mk.estimate(traj, lag, count_correction=corr)
            lo, hi = m.credible_interval(lambda p: p, 0.95, n=400, rng=rep, batched=True)
            cover[corr].append(((Ptrue >= lo) & (Ptrue <= hi)).mean())
    return np.mean(cover["lag"]), np.mean(cover["none"])


def test_sliding_correction_gives_calibrated_intervals_for_finely_sampled_chains():
    """A chain sampled finely (it moves little per sample, as a drum sampled many times per
    revolution): sliding windows overlap almost completely, the raw counts overstate the
    information about lag times, and the lag correction restores about 95 % coverage."""
    rng = np.random.default_rng(9)
    P1 = 0.85 * np.eye(4) + 0.15 * random_P(4, rng, power=2)
    with_corr, without = _coverage(P1, 5, rng)
    assert 0.88 <= with_corr <= 1.0
    assert without < with_corr - 0.15


def test_sliding_correction_is_conservative_for_fast_mixing_chains():
    """When the chain forgets within one sample the windows are nearly independent: raw counts
    are then about right and the lag correction errs on the wide side (documented)."""
    rng = np.random.default_rng(19)
    with_corr, without = _coverage(random_P(4, rng, power=2), 5, rng)
    assert with_corr >= 0.95
    assert 0.85 <= without <= 0.99


def test_cdi_interval_contains_the_estimate_and_narrows_with_data():
    rng = np.random.default_rng(10)
    P = random_P(5, rng, power=4)
    small = mk.estimate(simulate_chain(P, 30, 40, rng), 1)
    big = mk.estimate(simulate_chain(P, 600, 200, rng), 1)
    lo_s, hi_s = small.cdi_interval(n=300, rng=0)
    lo_b, hi_b = big.cdi_interval(n=300, rng=0)
    assert lo_b <= big.cdi <= hi_b
    assert hi_b - lo_b < 0.5 * (hi_s - lo_s)
    assert lo_b - 0.05 <= cdi(P) <= hi_b + 0.05


# ---------------------------------------------------------------------- Chapman-Kolmogorov
def test_chapman_kolmogorov_passes_a_markov_chain_and_fails_a_hidden_cycle():
    rng = np.random.default_rng(11)
    P = random_P(4, rng, power=2)
    good = mk.chapman_kolmogorov(simulate_chain(P, 300, 60, rng), 1, 4, rng=0)
    assert good.passed, good.table()
    assert good.k.tolist() == [1, 2, 3, 4] and good.predicted.shape == (4, 4, 4)
    # hidden 4-cycle 0 -> 1 -> 2 -> 3 seen through two cells {0, 1} -> 0 and {2, 3} -> 1
    phase = rng.integers(0, 4, 300)
    hidden = (phase[None, :] + np.arange(60)[:, None]) % 4
    bad = mk.chapman_kolmogorov(hidden // 2, 1, 3, rng=0)
    assert not bad.passed
    assert bad.error[1] > 0.4  # predicts a 50/50 split where P(2) is a sure flip
    assert "mean TV" in bad.table()


# ---------------------------------------------------------------------- files
def test_model_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(12)
    grid = CellGrid.paper(0.1)
    traj = rng.integers(0, 88, size=(30, 50))
    m = mk.estimate(traj, 2, rpm=150.0, scene=Scene.paper().updated(run={"rpm": 150.0}),
                    grid=grid, samples_per_revolution=2, meta={"note": "synthetic"})
    path = m.write(tmp_path / "model.h5")
    back = mk.TransitionModel.read(path)
    for name in ("P", "counts", "effective_counts", "visited"):
        assert np.array_equal(getattr(back, name), getattr(m, name))
    assert (back.lag, back.samples_per_revolution, back.rpm, back.mode) == (2, 2, 150.0,
                                                                             "sliding")
    assert back.grid == grid and back.scene == m.scene and back.meta == {"note": "synthetic"}
    bare = mk.estimate_from_counts(np.eye(3), lag=1, samples_per_revolution=1)
    back = mk.TransitionModel.read(bare.write(tmp_path / "bare.h5"))
    assert back.rpm is None and back.grid is None and back.scene is None
    traj_path = Trajectory.from_arrays(np.zeros((2, 1, 3)), 1).write(tmp_path / "t.h5")
    with pytest.raises(StoreError, match="transition_model"):
        mk.TransitionModel.read(traj_path)


# ---------------------------------------------------------------------- CDI bias
def _drum_like(grid, theta, width):
    c = grid.centres
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    d2 = ((c[:, None, :] - (c @ rot.T)[None, :, :]) ** 2).sum(axis=-1)
    K = np.exp(-d2 / (2 * width**2))
    K[K < 1e-3 * K.max(axis=0)] = 0.0
    return K / K.sum(axis=0)


def test_cdi_summary_exposes_the_upward_bias_of_the_cdi():
    """Few transitions per cell inflate the CDI of a slowly moving bed; the summary shows it:
    positive bias and a corrected value closer to the truth. The resolved CDI drops the modes
    below the noise radius, true ones included, and here undershoots (0.75 against 1.25)."""
    rng = np.random.default_rng(13)
    grid = CellGrid.polar(0.1, 3, 12)
    P = _drum_like(grid, 0.3, 0.02)
    true = cdi(P)
    m = mk.estimate(simulate_chain(P, 200, 20, rng), 1, grid=grid)
    s = m.cdi_summary(0.95, 300, rng=0)
    assert s.value == pytest.approx(m.cdi)
    assert s.low <= s.median <= s.high
    # the basic bootstrap reflects the interval about the estimate: 2 CDI - (high, low)
    assert s.corrected == pytest.approx(2 * s.value - s.median)
    assert s.corrected_low == pytest.approx(2 * s.value - s.high)
    assert s.corrected_high == pytest.approx(2 * s.value - s.low)
    assert s.corrected_low <= s.corrected <= s.corrected_high
    assert s.value > true and s.bias > 0
    assert abs(s.corrected - true) < abs(s.value - true)
    assert s.resolved < true < s.value
    assert 0 < s.noise_radius < 0.5
    assert s.resolved == pytest.approx(cdi(m.P, r_min=s.noise_radius))
    assert "bias-corrected" in str(s)


def test_paper_eq8_averages_per_step_fractions():
    # step 1: cell 0 holds 2 particles, one moves to 1; step 2: cell 0 holds 1, it stays
    traj = np.array([[0, 0, 1], [0, 1, 1], [0, 1, 1]])
    P8 = mk.paper_eq8(traj, 1)
    assert P8[:, 0].tolist() == pytest.approx([(1 / 2 + 1) / 2, (1 / 2 + 0) / 2])
    pooled = mk.estimate(traj, 1, mode="strided").P
    assert pooled[:, 0].tolist() == pytest.approx([2 / 3, 1 / 3])
    assert np.allclose(P8.sum(axis=0), 1.0)
    # with the same occupancy at every step (a permutation of particles), both agree
    rng = np.random.default_rng(14)
    perm = np.array([rng.permutation(6) for _ in range(30)])
    assert np.allclose(mk.paper_eq8(perm, 1), mk.estimate(perm, 1, mode="strided").P)


def test_paper_eq8_skips_steps_in_which_a_cell_is_empty():
    """Cell 0 is occupied at the start of steps 1 and 3 only: eq. 8 averages over those two.
    Step 1: its particle moves to 1; step 2: cell 0 empty; step 3: its particle stays."""
    traj = np.array([[0, 1],
                     [1, 1],
                     [1, 0],
                     [2, 0]])
    P8 = mk.paper_eq8(traj, 1)
    assert P8[:, 0] == pytest.approx([1 / 2, 1 / 2, 0.0])
    # cell 1 is occupied at every start: the mean of its three per-step fractions
    per_step = [np.array([0.0, 1.0, 0.0]),   # step 1: the particle in 1 stays
                np.array([0.5, 0.5, 0.0]),   # step 2: of two in 1, one goes to 0
                np.array([0.0, 0.0, 1.0])]   # step 3: the one in 1 goes to 2
    assert P8[:, 1] == pytest.approx(np.mean(per_step, axis=0))
    assert P8[:, 2] == pytest.approx([0.0, 0.0, 1.0])  # never occupied at a start: self-loop
    assert np.allclose(P8.sum(axis=0), 1.0)


def _ck(error, noise):
    k = np.arange(1, len(error) + 1)
    z = np.zeros((len(error), 2, 2))
    return mk.CKResult(k, z, z, np.asarray(error, float), np.asarray(error, float),
                       np.asarray(noise, float), 1)


def test_chapman_kolmogorov_decision_on_both_sides_of_twice_the_noise():
    noise = [0.010, 0.020, 0.040]
    assert _ck([0.019, 0.039, 0.079], noise).passed
    assert _ck(2.0 * np.array(noise), noise).passed  # the threshold itself passes
    assert not _ck([0.019, 0.041, 0.079], noise).passed  # one k above twice the noise
    assert not _ck([0.021, 0.0, 0.0], noise).passed


def test_model_properties_of_a_two_cell_chain_by_hand():
    # counts C[to, from]: from 0: 3 stay, 1 to cell 1; from 1: 2 to cell 0, 2 stay; cell 2 idle
    C = np.array([[3, 2, 0], [1, 2, 0], [0, 0, 0]])
    m = mk.estimate_from_counts(C, lag=1, samples_per_revolution=2, rpm=90.0)
    P = np.array([[0.75, 0.5, 0.0], [0.25, 0.5, 0.0], [0.0, 0.0, 1.0]])
    assert m.P == pytest.approx(P)
    assert m.to_row_stochastic() == pytest.approx(P.T)
    assert m.active.tolist() == [0, 1] and m.visited.tolist() == [True, True, False]
    assert m.lag_revolutions == 0.5 and m.n_transitions == 8
    # stationary of the pair: pi0 * 0.25 = pi1 * 0.5, so (2/3, 1/3); the idle cell is left out
    assert m.stationary == pytest.approx([2 / 3, 1 / 3, 0.0])
    # eigenvalues 1, 1 (idle cell), 0.25 (trace 1.25 of the pair); P - I singular values
    assert m.eigen.r == pytest.approx([1.0, 1.0, 0.25])
    sigma, _ = m.spatial
    assert sigma == pytest.approx(np.linalg.svd(P - np.eye(3), compute_uv=False))
    assert "3 cells (2 visited)" in m.summary() and "rpm 90" in m.summary()
    # posterior one matrix at a time equals the batched form for the same seed
    one = m.posterior(lambda S: S[0, 0], n=5, rng=3)
    many = m.posterior(lambda S: S[:, 0, 0], n=5, rng=3, batched=True)
    assert one == pytest.approx(many)
    lo, hi = m.credible_interval(lambda S: S[0, 0], 0.9, n=400, rng=4)
    assert lo < 0.75 < hi
    empty = mk.estimate_from_counts(np.zeros((2, 2)), lag=1, samples_per_revolution=1)
    assert empty.noise_radius() == 0.0 and empty.cdi_samples(3).tolist() == [0.0, 0.0, 0.0]
    assert np.array_equal(empty.sample_P(2)[1], np.eye(2))


@pytest.mark.parametrize("call, match", [
    (lambda: mk.estimate([[-1, -1]], 1, n_cells=None), "no cell index"),
    (lambda: mk.estimate([[0], [1]], 1, n_cells=0), "n_cells = 0"),
    (lambda: mk.estimate([[0]], 1), "at least lag"),
    (lambda: mk.estimate([[0], [1]], 1, n_cells=2, grid=CellGrid.paper(0.1)), "disagrees"),
    (lambda: mk.estimate_from_counts(np.ones((2, 3)), lag=1, samples_per_revolution=1),
     "square"),
    (lambda: mk.TransitionModel(np.eye(2), np.eye(3), [True] * 2, 1, 1), "counts has shape"),
    (lambda: mk.TransitionModel(np.eye(2), np.eye(2), [True] * 3, 1, 1), "visited"),
    (lambda: mk.TransitionModel(np.eye(2), np.eye(2), [True] * 2, 1, 0),
     "samples_per_revolution = 0"),
    (lambda: mk.TransitionModel(np.eye(2), np.eye(2), [True] * 2, 1, 1, mode="x"), "mode"),
    (lambda: mk.TransitionModel(np.eye(2), np.eye(2), [True] * 2, 1, 1,
                                count_correction="x"), "count_correction"),
    (lambda: mk.TransitionModel(np.eye(2), np.eye(2), [True] * 2, 1, 1, prior=-1.0), "prior"),
    (lambda: mk.TransitionModel(np.eye(2), np.eye(2), [True] * 2, 1, 1,
                                effective_counts=np.eye(3)), "effective_counts"),
    (lambda: mk.TransitionModel(np.ones(2), np.eye(2), [True] * 2, 1, 1), "square"),
    (lambda: mk.check_stochastic(np.ones(3)), "square"),
    (lambda: mk.estimate_from_counts(np.eye(2), lag=1, samples_per_revolution=1).sample_P(0),
     "n = 0"),
    (lambda: mk.estimate_from_counts(np.eye(2), lag=1, samples_per_revolution=1).posterior(
        np.sum, 0), "n = 0"),
    (lambda: mk.estimate_from_counts(np.eye(2), lag=1, samples_per_revolution=1)
     .credible_interval(np.sum, 1.0), "level"),
    (lambda: mk.estimate_from_counts(np.eye(2), lag=1, samples_per_revolution=1)
     .cdi_interval(0.0), "level"),
    (lambda: mk.estimate_from_counts(np.eye(2), lag=1, samples_per_revolution=1)
     .cdi_summary(2.0), "level"),
    (lambda: mk.chapman_kolmogorov([[0], [1]], 1, 0), "k_max = 0"),
    (lambda: mk.chapman_kolmogorov([[0], [1], [0]], 1, 3), "k_max \\* lag"),
])
def test_bad_arguments_are_named(call, match):
    with pytest.raises(ValidationError, match=match):
        call()


def test_float_and_one_dimensional_cell_trajectories_are_accepted():
    one_particle = [0, 1, 1, 0]
    as_float = np.array([[0.0], [1.0], [1.0], [0.0]])
    a = mk.count_transitions(one_particle, 1)
    assert np.array_equal(a, mk.count_transitions(as_float, 1))
    assert a.tolist() == [[0, 1], [1, 1]]  # 0->1, 1->1, 1->0
