"""Counting cell transitions (drumctl.markov.counting)."""

import numpy as np
import pytest

from drumctl import markov as mk
from drumctl.errors import ValidationError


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


def test_parse_lag():
    assert mk.parse_lag("1rev", 10) == 10
    assert mk.parse_lag("0.5rev", 10) == 5
    assert mk.parse_lag("7", 10) == 7
    assert mk.parse_lag(3, 10) == 3
    for bad in ("0.25rev", "abc", "0", "1.5"):
        with pytest.raises(ValidationError):
            mk.parse_lag(bad, 10)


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

def test_occupancy_and_distributions_per_revolution_by_hand():
    cells = np.array([[0, 1, 1, -1], [2, 2, 0, 1], [1, 1, 1, 1]])
    np.testing.assert_allclose(mk.occupancy(cells, 4), [2 / 11, 7 / 11, 2 / 11, 0.0])
    np.testing.assert_array_equal(mk.visited_cells(cells, 4), [True, True, True, False])
    D = mk.cell_distributions(cells, 4, every=2)  # samples 0 and 2
    np.testing.assert_allclose(D, [[1 / 3, 2 / 3, 0, 0], [0, 1, 0, 0]])
    D = mk.cell_distributions(cells, 4, particles=[0, 3])
    np.testing.assert_allclose(D[1], [0, 0.5, 0.5, 0])
    with pytest.raises(ValidationError, match="every"):
        mk.cell_distributions(cells, 4, every=0)


def test_float_and_one_dimensional_cell_trajectories_are_accepted():
    one_particle = [0, 1, 1, 0]
    as_float = np.array([[0.0], [1.0], [1.0], [0.0]])
    a = mk.count_transitions(one_particle, 1)
    assert np.array_equal(a, mk.count_transitions(as_float, 1))
    assert a.tolist() == [[0, 1], [1, 1]]  # 0->1, 1->1, 1->0
