"""Transients and start-ups pooled by speed (drumctl.markov.pooling)."""

from __future__ import annotations

import numpy as np
import pytest

from drumctl import markov
from drumctl.cells import CellGrid
from drumctl.errors import ValidationError
from drumctl.markov import pool_counts_by_speed
from drumctl.stochastic import counts_to_P
from drumctl.surrogate import SpeedScheduledModel
from drumctl.trajectory import Trajectory

from factories import random_surrogate, ref_counts_to_P


@pytest.fixture
def model():
    return random_surrogate()


def _walk(Ps, speeds_of_step, n_particles, rng):
    """Cell trajectories of independent walkers; step k uses Ps[speeds_of_step[k]]."""
    n = Ps[0].shape[0]
    x = rng.integers(0, n, size=n_particles)
    out = [x]
    cdf = [np.cumsum(P, axis=0) for P in Ps]
    for s in speeds_of_step:
        u = rng.random(n_particles)
        x = np.minimum((u[None, :] > cdf[s][:, x]).sum(axis=0), n - 1)
        out.append(x)
    return np.array(out)


def test_pool_counts_by_speed_recovers_each_speeds_chain():
    rng = np.random.default_rng(11)
    n = 6
    Pa = rng.dirichlet(np.ones(n), size=n).T
    Pb = rng.dirichlet(np.ones(n), size=n).T
    # one sample per revolution, lag 1: the speed alternates every 3 revolutions, with a
    # revolution at 95 rpm (not identified) now and then
    pattern = [0, 0, 0, 1, 1, 1, 2]
    steps = np.array(pattern * 40)
    Ps = [Pa, Pb, np.full((n, n), 1.0 / n)]
    traj = _walk(Ps, steps, 3000, rng)
    rpm_of_sample = np.append(np.array([60.0, 120.0, 95.0])[steps], 60.0)
    counts, unmatched = pool_counts_by_speed(traj, rpm_of_sample, [60.0, 120.0], 1, n_cells=n)
    assert unmatched == 40 * 3000
    assert counts.sum() == (steps.size - 40) * 3000
    est = counts_to_P(counts)
    np.testing.assert_allclose(est[0], Pa, atol=0.02)
    np.testing.assert_allclose(est[1], Pb, atol=0.02)
    # the model combined with these counts
    base_C = np.zeros((2, n, n))
    base_C[0] = np.eye(n) * 5  # a steady-state run that saw nothing move
    m = SpeedScheduledModel.from_matrices([60.0, 120.0], ref_counts_to_P(base_C), base_C)
    m2 = markov.with_transients(m, counts)
    np.testing.assert_array_equal(m2.counts, base_C + counts)
    np.testing.assert_allclose(m2.P(120.0), est[1])
    assert m2.visited.all() and not m.visited[1].any()
    with pytest.raises(ValidationError, match="extra_counts has shape"):
        markov.with_transients(m, counts[:1])
    # without n_cells the cells are those the trajectory visits
    inferred, _ = pool_counts_by_speed(traj, rpm_of_sample, [60.0, 120.0], 1)
    np.testing.assert_array_equal(inferred, counts)


def test_with_counts_fills_traps_from_the_nearest_speed():
    n = 4
    C = np.zeros((3, n, n))
    C[:, :3, :3] = 5.0                        # a bed in cells 0-2 at every speed
    C[2, :, 3] = [1.0, 2.0, 3.0, 0.0]         # at 200 rpm particles leave cell 3
    C[1, :, 3] = [4.0, 0.0, 0.0, 1.0]         # ... and at 120 rpm
    m = SpeedScheduledModel.from_matrices([50.0, 120.0, 200.0], ref_counts_to_P(C), C)
    extra = np.zeros_like(C)
    extra[0, 3, 0] = 2.0  # a scheduled run: entered cell 3 during a 50 rpm revolution
    m2 = markov.with_transients(m, extra)
    np.testing.assert_allclose(m2.P_stack[0][:, 3], m.P_stack[1][:, 3])  # nearest: 120 rpm
    assert not m2.visited[0, 3]          # still not observed at 50 rpm
    raw = markov.with_transients(m, extra, fill_traps=False)
    assert raw.P_stack[0][3, 3] == 1.0   # the trap that filling avoids
    S = raw.simulate(np.array([1.0, 0, 0, 0]), [50.0] * 200)
    assert S[-1, 3] > 0.9                # ... which swallows the bed
    S = m2.simulate(np.array([1.0, 0, 0, 0]), [50.0] * 200)
    assert S[-1, 3] < 0.2


def test_startup_counts_take_only_the_first_step():
    from drumctl.markov import startup_counts

    cells = np.array([[0, 1, 1], [2, 2, 0], [1, 0, -1], [0, 0, 0]])  # 4 samples, 3 particles
    C = startup_counts(cells, 2, n_cells=3)  # sample 0 -> sample 2; particle 2 left the grid
    expected = np.zeros((3, 3))
    expected[1, 0] = 1  # particle 0: cell 0 -> 1
    expected[0, 1] = 1  # particle 1: cell 1 -> 0
    np.testing.assert_array_equal(C, expected)
    with pytest.raises(ValidationError, match="more than lag"):
        startup_counts(cells, 4)


def _runs_on_a_square_grid(rpm_per_sample, cells_per_sample, spr):
    """A trajectory whose particles sit at the centres of given cells of a 2 x 2 grid."""
    grid = CellGrid.square(0.1, 2)
    xy = np.asarray(grid.centres)[:, :2]
    positions = xy[np.asarray(cells_per_sample)]  # (S, N, 2)
    return grid, Trajectory.from_arrays(positions, spr, rpm=np.asarray(rpm_per_sample, float))


def test_startup_runs_pool_by_speed_and_transients_by_start_speed():
    spr = 2
    # two runs at 40 rpm and one at 80: the first revolution (samples 0 -> 2) of each counts
    grid, a = _runs_on_a_square_grid([40.0] * 5, [[0, 1], [2, 3], [1, 1], [0, 0], [0, 0]], spr)
    _, b = _runs_on_a_square_grid([40.0] * 3, [[0, 2], [0, 2], [3, 2]], spr)
    # (the speed of a run is the speed it starts at)
    _, c = _runs_on_a_square_grid([80.0, 80.0, 60.0], [[3, 3], [3, 3], [3, 0]], spr)
    rpms, counts = markov.pool_startups([a, b, c], grid, lag_revolutions=1.0)
    assert rpms == [40.0, 80.0]
    expected = np.zeros((2, 4, 4))
    expected[0, 1, 0] += 1  # run a: 0 -> 1
    expected[0, 1, 1] += 1  #        1 -> 1
    expected[0, 3, 0] += 1  # run b: 0 -> 3
    expected[0, 2, 2] += 1  #        2 -> 2
    expected[1, 3, 3] += 1  # run c: 3 -> 3
    expected[1, 0, 3] += 1  #        3 -> 0
    np.testing.assert_array_equal(counts[:, 0], expected)
    # run a's second revolution (samples 2 -> 4: both particles 1 -> 0); the others have none
    later = np.zeros((2, 4, 4))
    later[0, 0, 1] = 2
    assert counts.shape == (2, 2, 4, 4)
    np.testing.assert_array_equal(counts[:, 1], later)
    # a scheduled run: each transition belongs to the speed at its start sample
    _, d = _runs_on_a_square_grid([40.0, 40.0, 80.0, 80.0, 55.0],
                                  [[0], [1], [2], [3], [0]], spr)
    pooled, unmatched = markov.pool_transients([d, d], grid, [40.0, 80.0], 1.0)
    by_hand = np.zeros((2, 4, 4))
    by_hand[0, 2, 0] = by_hand[0, 3, 1] = 2  # starts 0 and 1 at 40 rpm, both runs
    by_hand[1, 0, 2] = 2                     # start 2 at 80 rpm (start 3 has no t + lag)
    np.testing.assert_array_equal(pooled, by_hand)
    assert unmatched == 0
    with pytest.raises(ValidationError, match="no whole lag"):
        markov.pool_startups([a], grid, lag_revolutions=0.25)


def test_a_trap_entered_once_borrows_the_column_of_a_speed_that_left_it_once():
    # single counts are enough on both sides: one entry makes the trap, one exit the donor
    C = np.zeros((2, 3, 3))
    C[:, :2, :2] = 4.0
    C[1, 0, 2] = 1.0                          # at 100 rpm cell 2 was left once, to cell 0
    m = SpeedScheduledModel.from_matrices([50.0, 100.0], ref_counts_to_P(C), C)
    extra = np.zeros_like(C)
    extra[0, 2, 1] = 1.0                      # at 50 rpm cell 2 was entered once
    filled = markov.with_transients(m, extra)
    np.testing.assert_array_equal(filled.P_stack[0][:, 2], [1.0, 0.0, 0.0])
