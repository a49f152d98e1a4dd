"""Estimation and files of TransitionModel (drumctl.markov.model)."""

import numpy as np
import pytest

from drumctl import markov as mk
from drumctl.analysis import cdi
from drumctl.cells import CellGrid
from drumctl.errors import StoreError, ValidationError
from drumctl.scene import Scene
from drumctl.trajectory import Trajectory, read_liggghts_dump

from factories import random_P, simulate_chain

# ---------------------------------------------------------------------- counting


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


# ---------------------------------------------------------------------- Chapman-Kolmogorov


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
    one = m.posterior.apply(lambda S: S[0, 0], n=5, rng=3)
    many = m.posterior.apply(lambda S: S[:, 0, 0], n=5, rng=3, batched=True)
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
    (lambda: mk.estimate_from_counts(np.eye(2), lag=1, samples_per_revolution=1).posterior
     .apply(np.sum, 0), "n = 0"),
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


def test_a_model_is_read_only_and_stores_small_unit_counts_as_int32():
    C = np.array([[3, 1], [2, 4]])
    U = np.zeros((2, 1, 2, 2), dtype=np.int64)
    U[0, 0], U[1, 0] = [[1, 1], [2, 2]], [[2, 0], [0, 2]]
    m = mk.estimate_from_counts(C, lag=1, samples_per_revolution=1, effective_counts=0.5 * C,
                                 unit_counts=U)
    for name in ("P", "counts", "effective_counts", "visited", "unit_counts"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(m, name)[0, 0] = 7
    assert m.unit_counts.dtype == np.int32     # 4 bytes a count, as files store them
    many = mk.estimate_from_counts(100 * C, lag=1, samples_per_revolution=1,
                                   unit_counts=100 * U)
    assert many.unit_counts.dtype == np.int32
    U[0, 0, 0, 0] += 2**31                     # counts beyond int32 keep 64 bits
    C2 = C.copy().astype(np.int64)
    C2[0, 0] += 2**31
    big = mk.estimate_from_counts(C2, lag=1, samples_per_revolution=1, unit_counts=U)
    assert big.unit_counts.dtype == np.int64
    with pytest.raises(ValueError, match="read-only"):
        m.posterior.active[0] = 1


def test_a_cell_only_entered_counts_as_visited():
    # particles moved into cell 2 but the data ended before any left it
    C = np.array([[4, 0, 0], [1, 3, 0], [2, 1, 0]])
    m = mk.estimate_from_counts(C, lag=1, samples_per_revolution=1)
    assert m.visited.tolist() == [True, True, True]
    assert m.exits.tolist() == [True, True, False]
    # one transition 0 -> 1 and nothing else: both cells were visited, once each
    one = mk.estimate_from_counts(np.array([[0, 0], [1, 0]]), lag=1, samples_per_revolution=1)
    assert one.visited.tolist() == [True, True]
    assert one.regime is None   # bare counts: no flow regime observed


def test_the_cdi_interval_draws_1000_posterior_samples_by_default():
    rng = np.random.default_rng(8)
    m = mk.estimate(simulate_chain(random_P(4, rng), 50, 12, rng), 1)
    assert m.cdi_interval(rng=5) == m.cdi_interval(n=1000, rng=5)
    assert m.cdi_interval(rng=5) != m.cdi_interval(n=999, rng=5)


def test_samples_outside_the_drum_are_refused_unless_dropped(grid88):
    from drumctl.trajectory import Trajectory

    rng = np.random.default_rng(4)
    pos = rng.uniform(-0.03, 0.03, (9, 20, 2))
    pos[3, 5] = [0.2, 0.0]  # outside the 100 mm drum
    traj = Trajectory.from_arrays(pos, 4, rpm=30.0)
    with pytest.raises(ValidationError, match="outside"):
        mk.estimate_from_trajectory(traj, grid88)
    m = mk.estimate_from_trajectory(traj, grid88, drop_outside=True)
    assert m.counts.sum() == 20 * (9 - 4) - 1  # the one transition that starts there
