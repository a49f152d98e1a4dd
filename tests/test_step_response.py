"""Step responses: counted per revolution after a change of speed, used by the surrogate's rule
(nearest identified speeds, recorded revolutions, steady fallback that is stated)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drumctl import markov
from drumctl.errors import StoreError, ValidationError
from drumctl.markov import pool_steps, step_counts
from drumctl.step_response import StepResponses
from drumctl.surrogate import SpeedScheduledModel
from drumctl.trajectory import Trajectory

# three cells; the steady operators leave the bed where it is, so every change a prediction
# shows comes from a step response
EYE = np.eye(3)
CYCLE = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # 0 -> 1 -> 2 -> 0
SWAP = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 0 <-> 1


def _steady():
    return SpeedScheduledModel.from_matrices([50.0, 100.0, 200.0], np.stack([EYE] * 3))


def test_step_counts_split_the_run_by_revolution():
    # 2 particles, 2 samples per revolution, lag 2 samples, 3 revolutions (7 samples)
    cells = np.array([[0, 1], [1, 1], [2, 0], [2, 1], [0, 2], [1, 2], [1, 0]])
    C = step_counts(cells, 2, 2, n_cells=3)
    # revolution 1 starts at the step only (sample 0), revolution 2 at samples 2 and 3,
    # revolution 3 at 4 only (a transition from 5 would end after the last sample)
    assert C.shape == (3, 3, 3)
    want = np.zeros((3, 3, 3))
    for j, starts in enumerate(([0], [2, 3], [4])):
        for t in starts:
            for p in range(2):
                want[j, cells[t + 2, p], cells[t, p]] += 1
    np.testing.assert_array_equal(C, want)
    assert C[2].sum() == 2 and C[1].sum() == 4 and C[0].sum() == 2


def test_recorded_step_drives_the_revolutions_after_it_then_steady_takes_over():
    counts = np.stack([CYCLE, SWAP])[None] * 10.0  # one step, 2 revolutions recorded
    model = _steady().with_steps([(50.0, 200.0)], counts)
    S0 = np.array([1.0, 0.0, 0.0])
    sched = [50.0, 50.0, 200.0, 200.0, 200.0, 200.0]
    X = model.simulate(S0, sched, step_rule="path")
    # by hand: two steady revolutions, CYCLE then SWAP after the step, steady again
    want = [S0, S0, S0, CYCLE @ S0, SWAP @ CYCLE @ S0, SWAP @ CYCLE @ S0, SWAP @ CYCLE @ S0]
    np.testing.assert_allclose(X, np.array(want), atol=1e-15)
    np.testing.assert_allclose(X[3:5], [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], atol=1e-15)
    # steady operators only: the bed never moves
    np.testing.assert_allclose(model.simulate(S0, sched, steps=False), np.tile(S0, (7, 1)))
    assert model.unrecorded_steps(sched) == []


def test_speeds_stand_for_their_nearest_identified_speed():
    model = _steady().with_steps([(50.0, 200.0)], CYCLE[None, None] * 5.0)
    S0 = np.array([1.0, 0.0, 0.0])
    # 60 -> 180 rpm is the recorded 50 -> 200 step; 60 -> 55 is no step at all
    X = model.simulate(S0, [60.0, 55.0, 180.0, 190.0], step_blend=False, step_rule="path")
    np.testing.assert_allclose(X[3], CYCLE @ S0)
    np.testing.assert_allclose(X[4], CYCLE @ S0)  # one recorded revolution, then steady
    # with the blend, 180 rpm lies 20 of the 150 rpm back towards 50, where the bed stays
    X = model.simulate(S0, [60.0, 55.0, 180.0, 190.0], step_rule="path")
    np.testing.assert_allclose(X[3], (130.0 * CYCLE @ S0 + 20.0 * S0) / 150.0)
    np.testing.assert_allclose(X[4], X[3])


def test_a_speed_between_step_targets_blends_the_two_recorded_steps():
    model = _steady().with_steps([(50.0, 100.0), (50.0, 200.0)],
                                 np.stack([CYCLE, SWAP])[:, None] * 4.0)
    S1 = np.array([0.0, 0.0, 1.0])  # CYCLE takes cell 2 to 0, SWAP keeps it
    # 130 rpm: 30 of the 100 rpm from 100 towards 200, so 0.7 of 50 -> 100 and 0.3 of 50 -> 200
    np.testing.assert_allclose(model.simulate(S1, [50.0, 130.0],
                                              step_rule="path")[2], [0.7, 0.0, 0.3])
    # 80 rpm: 20 of the 50 rpm back towards 50, where the bed stays (the steady 50 rpm operator)
    np.testing.assert_allclose(model.simulate(S1, [50.0, 80.0],
                                              step_rule="path")[2], [0.6, 0.0, 0.4])
    # the recorded target itself is not blended
    np.testing.assert_allclose(model.simulate(S1, [50.0, 100.0], step_rule="path")[2], CYCLE @ S1)
    mats, index = model.schedule_matrices([50.0, 130.0, 80.0, 170.0], step_rule="path")
    np.testing.assert_allclose(mats.sum(axis=1), 1.0)


def test_the_blend_partner_is_the_nearest_speed_beyond_and_the_bed_that_stays_is_at_the_start():
    model = SpeedScheduledModel.from_matrices([50.0, 100.0, 200.0, 300.0],
                                              np.stack([SWAP, EYE, EYE, EYE]))
    model = model.with_steps([(50.0, 100.0), (50.0, 200.0), (50.0, 300.0)],
                             np.stack([CYCLE, SWAP, EYE])[:, None] * 4.0)
    # 130 rpm in 50 -> 100 blends with 50 -> 200 (t = 0.3), not with 50 -> 300 (t = 0.15)
    S1 = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(model.simulate(S1, [130.0], previous_rpm=50.0, step_rule="path")[1],
                               [0.7, 0.0, 0.3])
    # 80 rpm: 0.4 of the bed staying at 50 rpm, P(50) = SWAP, not P(100)
    S2 = np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(model.simulate(S2, [80.0], previous_rpm=50.0, step_rule="path")[1],
                               0.6 * CYCLE @ S2 + 0.4 * SWAP @ S2)


def test_a_blend_without_its_partner_step_uses_the_step_alone():
    model = SpeedScheduledModel.from_matrices([50.0, 100.0, 200.0, 300.0], np.stack([EYE] * 4))
    model = model.with_steps([(50.0, 100.0), (100.0, 200.0), (50.0, 200.0)],
                             np.stack([CYCLE, SWAP, SWAP])[:, None] * 4.0)
    S1 = np.array([0.0, 0.0, 1.0])
    # 170 after 100 is the recorded 100 -> 200; the speed beyond 170 is 100 itself: the bed
    # staying at 100
    np.testing.assert_allclose(model.simulate(S1, [100.0, 170.0], step_rule="path")[2],
                               0.7 * SWAP @ S1 + 0.3 * S1)
    # 240 in 50 -> 200: no recorded step reaches beyond 200, so the step's operator alone
    np.testing.assert_allclose(model.simulate(S1, [50.0, 240.0], step_rule="path")[2], SWAP @ S1)
    # 130 in 50 -> 100 would blend with 50 -> 200: recorded, 0.3 of it
    np.testing.assert_allclose(model.simulate(S1, [50.0, 130.0], step_rule="path")[2],
                               0.7 * CYCLE @ S1 + 0.3 * SWAP @ S1)
    # without 50 -> 200 the partner of 130 in 50 -> 100 is missing
    lone = SpeedScheduledModel.from_matrices([50.0, 100.0, 200.0], np.stack([EYE] * 3))
    lone = lone.with_steps([(50.0, 100.0), (100.0, 200.0)],
                           np.stack([CYCLE, SWAP])[:, None] * 4.0)
    np.testing.assert_allclose(lone.simulate(S1, [50.0, 130.0], step_rule="path")[2], CYCLE @ S1)


def test_blended_columns_without_counts_take_the_steady_column_at_the_speed():
    # steady operators that differ with speed: P(130) = 0.7 CYCLE + 0.3 EYE
    model = SpeedScheduledModel.from_matrices([50.0, 100.0, 200.0], np.stack([EYE, CYCLE, EYE]))
    np.testing.assert_allclose(model.P(130.0), 0.7 * CYCLE + 0.3 * EYE)
    C = np.zeros((2, 1, 3, 3))
    C[0, 0, 1, 0] = 4.0  # 50 -> 100 saw only cell 0 (to cell 1)
    C[1, 0, 2, 1] = 4.0  # 50 -> 200 saw only cell 1 (to cell 2)
    model = model.with_steps([(50.0, 100.0), (50.0, 200.0)], C)
    mats, index = model.schedule_matrices([50.0, 130.0], step_rule="path")
    blend = mats[index[1]]
    # by hand: 0.7 of 50 -> 100 and 0.3 of 50 -> 200, each unseen column from P(130)
    np.testing.assert_allclose(blend[:, 0], 0.7 * np.array([0.0, 1.0, 0.0])
                               + 0.3 * np.array([0.3, 0.7, 0.0]))
    np.testing.assert_allclose(blend[:, 1], 0.7 * np.array([0.0, 0.3, 0.7])
                               + 0.3 * np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(blend[:, 2], [0.7, 0.0, 0.3])


def test_unrecorded_steps_fall_back_to_steady_and_are_listed():
    model = _steady().with_steps([(50.0, 100.0)], CYCLE[None, None] * 5.0)
    sched = [50.0, 200.0, 200.0, 100.0, 50.0, 100.0]
    assert model.unrecorded_steps(sched) == [(1, 50.0, 200.0, None), (3, 200.0, 100.0, None),
                                             (4, 100.0, 50.0, None)]
    S0 = np.array([0.0, 1.0, 0.0])
    X = model.simulate(S0, sched, step_rule="path")
    np.testing.assert_allclose(X[5], S0)  # every unrecorded step kept the bed in place
    np.testing.assert_allclose(X[6], CYCLE @ S0)  # the one recorded step, 50 -> 100
    # a model without step responses lists every change of speed
    assert len(_steady().unrecorded_steps(sched)) == 4


def test_a_step_into_the_same_speed_from_the_same_side_stands_in():
    model = _steady().with_steps([(50.0, 200.0), (200.0, 50.0)],
                                 np.stack([CYCLE, SWAP])[:, None] * 4.0)
    S0 = np.array([1.0, 0.0, 0.0])
    # 100 -> 200 was not recorded: 50 -> 200 (into 200, from below) stands in
    assert model.unrecorded_steps([100.0, 200.0]) == [(1, 100.0, 200.0, (50.0, 200.0))]
    np.testing.assert_allclose(model.simulate(S0, [100.0, 200.0], step_rule="path")[2], CYCLE @ S0)
    # 200 -> 100 and 100 -> 50: nothing recorded into 100; 200 -> 50 comes from the other side
    # of 100 -> 50's start speed but from above too, so it stands in for the step down
    assert model.unrecorded_steps([200.0, 100.0, 50.0]) == [(1, 200.0, 100.0, None),
                                                            (2, 100.0, 50.0, (200.0, 50.0))]
    np.testing.assert_allclose(model.simulate(S0, [200.0, 100.0, 50.0],
                                              step_rule="path")[3], SWAP @ S0)


def test_a_schedule_from_a_running_bed_starts_with_a_step():
    model = _steady().with_steps([(50.0, 200.0)], CYCLE[None, None] * 4.0)
    S0 = np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(model.simulate(S0, [200.0, 200.0], previous_rpm=50.0,
                                              step_rule="path")[1:],
                               [CYCLE @ S0, CYCLE @ S0])
    np.testing.assert_allclose(model.simulate(S0, [200.0, 200.0], step_rule="path")[1:], [S0, S0])
    assert model.unrecorded_steps([200.0, 50.0], previous_rpm=100.0) == [
        (0, 100.0, 200.0, (50.0, 200.0)), (1, 200.0, 50.0, None)]
    assert model.unrecorded_steps([200.0], previous_rpm=200.0) == []


TO_0 = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # everything into cell 0


def _observed_in_cell_0():
    # steady operators that leave the bed where it is, and a bed observed in cell 0 at 50 and
    # 100 rpm, in cell 2 at 200 rpm (counts out of that cell only)
    counts = np.zeros((3, 3, 3))
    counts[:2, 0, 0] = 10.0
    counts[2, 2, 2] = 10.0
    return SpeedScheduledModel.from_matrices([50.0, 100.0, 200.0], np.stack([EYE] * 3),
                                             counts)


def test_a_change_of_speed_before_the_bed_settled_steps_from_the_speed_the_bed_left():
    # recorded, 2 revolutions each: 200 -> 100 (CYCLE), 100 -> 50 (SWAP), 200 -> 50 (CYCLE^T);
    # their beds end spread over the cells, far from the bed observed (cell 0): never settled
    model = _observed_in_cell_0().with_steps(
        [(200.0, 100.0), (100.0, 50.0), (200.0, 50.0)],
        np.stack([np.stack([M, M]) for M in (CYCLE, SWAP, CYCLE.T)]) * 3.0)
    e0, e1, e2 = np.eye(3)
    # 200 -> 100, then 100 -> 50 one revolution later: the bed has not become the steady bed at
    # 100 yet, so the step down is 200 -> 50 (by hand: e0, e0, CYCLE e0 = e1, CYCLE^T e1 = e0,
    # CYCLE^T e0 = e2, steady)
    sched = [200.0, 100.0, 50.0, 50.0, 50.0]
    np.testing.assert_allclose(model.simulate(e0, sched, step_rule="path"),
                               [e0, e0, e1, e0, e2, e2], atol=1e-15)
    # without the memory, 100 -> 50 from the steady bed at 100: SWAP e1 = e0, SWAP e0 = e1
    np.testing.assert_allclose(model.simulate(e0, sched, step_memory=False, step_rule="path"),
                               [e0, e0, e1, e0, e1, e1], atol=1e-15)
    # after the step response's 2 revolutions the bed is the steady one at 100 again
    # (CYCLE twice, then SWAP; 200 -> 50 would have given CYCLE^T e2 = e1)
    np.testing.assert_allclose(model.simulate(e0, [200.0, 100.0, 100.0, 50.0],
                                              step_rule="path")[-1],
                               SWAP @ CYCLE @ CYCLE @ e0, atol=1e-15)
    assert model.unrecorded_steps(sched) == []
    # the step the memory asks for was not recorded: the stand-in is named (into 50 from above)
    partial = _observed_in_cell_0().with_steps(
        [(200.0, 100.0), (100.0, 50.0)],
        np.stack([np.stack([M, M]) for M in (CYCLE, SWAP)]) * 3.0)
    assert partial.unrecorded_steps(sched) == [(2, 200.0, 50.0, (100.0, 50.0))]
    assert partial.unrecorded_steps(sched, step_memory=False) == []


def test_an_unsettled_bed_nearer_the_new_speed_steps_from_there():
    e0, e1, e2 = np.eye(3)
    # 200 -> 100 leaves the bed where it is, and its recorded bed ends 8:1:1 over the cells:
    # 0.2 from the bed observed at 100 (cell 0), never within the tolerance, 0.9 from the one
    # at 200 (cell 2). Stepped on to 50 after one revolution, it is nearer the bed at 100: the
    # step is 100 -> 50 (SWAP e0 = e1), not 200 -> 50 (CYCLE^T e0 = e2)
    rec = np.diag([8.0, 1.0, 1.0])
    steps = np.stack([np.stack([rec, rec]), np.stack([SWAP] * 2) * 3, np.stack([CYCLE.T] * 2) * 3])
    model = _observed_in_cell_0().with_steps([(200.0, 100.0), (100.0, 50.0), (200.0, 50.0)],
                                             steps)
    assert model.steps.settled_after(0, e0) == 2 and model.steps.never_settles(0, e0)
    np.testing.assert_allclose(model.steps.bed_after(0, 1), [0.8, 0.1, 0.1])
    np.testing.assert_allclose(model.simulate(e0, [200.0, 100.0, 50.0],
                                              step_rule="path")[-1], e1, atol=1e-15)


def test_a_bed_that_settled_steps_from_where_it_is():
    e0, e1, e2 = np.eye(3)
    # 200 -> 100 puts every particle in cell 0 in its first revolution: its transitions end in
    # the bed observed at 100, so the bed has settled after one revolution
    steps = np.stack([np.stack([M, M]) for M in (TO_0, SWAP, CYCLE.T)]) * 3.0
    model = _observed_in_cell_0().with_steps([(200.0, 100.0), (100.0, 50.0), (200.0, 50.0)],
                                             steps)
    assert model.steps.settled_after(0, e0) == 1
    assert model.steps.settled_after(1, e0) == 2  # never within the record: J
    assert model.steps.settled_after(0, e1) == 2 and model.steps.settled_after(0, e1, 1.0) == 1
    # 200 -> 100 (TO_0: e1 -> e0), then 100 -> 50 from the settled bed: SWAP e0 = e1
    X = model.simulate(e1, [200.0, 100.0, 50.0], step_rule="path")
    np.testing.assert_allclose(X[-1], SWAP @ TO_0 @ e1, atol=1e-15)
    assert not np.allclose(X[-1], CYCLE.T @ TO_0 @ e1)


def test_a_return_to_the_speed_the_bed_left_steps_from_where_it_is():
    # recorded: 50 -> 200 (CYCLE), 200 -> 50 (SWAP), 100 -> 50 (CYCLE^T), none settled
    model = _observed_in_cell_0().with_steps(
        [(50.0, 200.0), (200.0, 50.0), (100.0, 50.0)],
        np.stack([np.stack([M, M]) for M in (CYCLE, SWAP, CYCLE.T)]) * 3.0)
    e0 = np.eye(3)[0]
    # 50 -> 200 -> 50 within the step response: the way back is the recorded 200 -> 50
    X = model.simulate(e0, [50.0, 200.0, 50.0], step_rule="path")
    np.testing.assert_allclose(X[-1], SWAP @ CYCLE @ e0, atol=1e-15)
    assert model.unrecorded_steps([50.0, 200.0, 50.0]) == []


def _chained_model():
    # recorded, 3 revolutions each, none settled (their beds never come to cell 0 alone):
    # 200 -> 100 (CYCLE), 100 -> 50 (SWAP), 200 -> 50 (CYCLE^T), and the chain 200 -> 100
    # (2 revolutions) -> 50 (SWAP CYCLE, distinct from every other operator here)
    plain = np.stack([np.stack([M] * 3) for M in (CYCLE, SWAP, CYCLE.T)]) * 3.0
    chain = np.stack([SWAP @ CYCLE] * 3)[None] * 3.0
    return _observed_in_cell_0().with_steps(
        [(200.0, 100.0), (100.0, 50.0), (200.0, 50.0), (200.0, 50.0)],
        np.concatenate([plain, chain]), via=[(np.nan, 0), (np.nan, 0), (np.nan, 0), (100.0, 2)])


def test_a_step_from_a_bed_that_had_not_settled_uses_its_recorded_chain():
    model = _chained_model()
    e0, e1, e2 = np.eye(3)
    # 200 -> 100 for 2 revolutions (CYCLE twice: e0 -> e1 -> e2), then 50: the chain, whose
    # operator takes e2 to SWAP CYCLE e2 = SWAP e0 = e1, then e1 -> SWAP CYCLE e1 = SWAP e2 = e2
    X = model.simulate(e0, [200.0, 100.0, 100.0, 50.0, 50.0], step_rule="path")
    np.testing.assert_allclose(X[3:], [e2, e1, e2], atol=1e-15)
    # the same change of speed one revolution after the step has no chain: 200 -> 50 (CYCLE^T)
    X = model.simulate(e0, [200.0, 100.0, 50.0], step_rule="path")
    np.testing.assert_allclose(X[-1], CYCLE.T @ CYCLE @ e0, atol=1e-15)
    # without the memory the chain is not used either: 100 -> 50 (SWAP)
    X = model.simulate(e0, [200.0, 100.0, 100.0, 50.0], step_memory=False, step_rule="path")
    np.testing.assert_allclose(X[-1], SWAP @ CYCLE @ CYCLE @ e0, atol=1e-15)
    assert model.unrecorded_steps([200.0, 100.0, 100.0, 50.0]) == []
    # a plain lookup never returns the chain, and the chain is found by its whole path
    assert model.steps.index(200.0, 50.0) == 2
    assert model.steps.chained(200.0, 100.0, 2, 50.0) == 3
    assert model.steps.chained(200.0, 100.0, 1, 50.0) is None
    assert "step 200 -> 100 rpm (2 revolutions) -> 50 rpm" in model.steps.describe()


def test_after_a_chained_step_the_bed_steps_on_as_the_bed_it_was_nearer():
    e0, e1, e2 = np.eye(3)
    # observed: cell 0 at 50 and 100 rpm, cell 2 at 200. Recorded, 2 revolutions each:
    # 50 -> 200 leaves the bed where it is, its bed after one revolution 1:1:8 over the cells
    # (0.2 from the ring at 200, 0.9 from the bed at 50: unsettled, nearer the ring);
    # 200 -> 100 (SWAP), 100 -> 50 (SWAP CYCLE); the chains 50 -> 200 (1 revolution) -> 100
    # (CYCLE) and 200 -> 100 (1 revolution) -> 50 (CYCLE^T), neither settled
    rec = np.diag([1.0, 1.0, 8.0])
    ops = (rec, SWAP * 3, SWAP @ CYCLE * 3, CYCLE * 3, CYCLE.T * 3)
    model = _observed_in_cell_0().with_steps(
        [(50.0, 200.0), (200.0, 100.0), (100.0, 50.0), (50.0, 100.0), (200.0, 50.0)],
        np.stack([np.stack([M, M]) for M in ops]),
        via=[(np.nan, 0), (np.nan, 0), (np.nan, 0), (200.0, 1), (100.0, 1)])
    # 50, 200, 100, 50: the step to 100 is the chain from 50 (CYCLE e0 = e1); that bed left a
    # ring it was nearer than the bed at 50, so the step to 50 one revolution later is the chain
    # from the ring (CYCLE^T e1 = e0), not the plain 100 -> 50 of a bed from 50 (SWAP CYCLE e1)
    X = model.simulate(e0, [50.0, 200.0, 100.0, 50.0], step_rule="path")
    np.testing.assert_allclose(X, [e0, e0, e0, e1, e0], atol=1e-15)
    assert model.unrecorded_steps([50.0, 200.0, 100.0, 50.0]) == []


def _two_beds():
    # the bed observed in cell 0 at 50 rpm and in cell 2 at 200 rpm (steady operators leave
    # it there); recorded, 2 revolutions each: 50 -> 200 moves cell 0 to 1, then 1 to 2;
    # 200 -> 50 moves cell 2 to 1, then 1 to 0
    steady = np.zeros((2, 3, 3))
    steady[0, 0, 0] = steady[1, 2, 2] = 10.0
    up, down = np.zeros((2, 3, 3)), np.zeros((2, 3, 3))
    up[0, 1, 0] = up[1, 2, 1] = 10.0
    down[0, 1, 2] = down[1, 0, 1] = 10.0
    return SpeedScheduledModel.from_counts([50.0, 200.0], steady).with_steps(
        [(50.0, 200.0), (200.0, 50.0)], np.stack([up, down]))


def test_nearest_bed_rule_uses_the_recorded_revolution_whose_bed_is_the_predicted_one():
    model = _two_beds()
    e0, e1, e2 = np.eye(3)
    # lifted from 50 rpm: cell 1 after the first revolution (the step's bed at the start of its
    # second), cell 2 after the second; the ring is the steady bed at 200
    X = model.simulate(e0, [200.0, 200.0, 200.0, 50.0, 50.0], previous_rpm=50.0,
                       step_rule="nearest-bed")
    np.testing.assert_allclose(X, [e0, e1, e2, e2, e1, e0], atol=1e-15)
    # one revolution into forming and brought down: in cell 1, which the second revolution of
    # the recorded collapse starts from, and falls to cell 0
    X = model.simulate(e0, [200.0, 50.0, 50.0], previous_rpm=50.0, step_rule="nearest-bed")
    np.testing.assert_allclose(X, [e0, e1, e0, e0], atol=1e-15)
    # the path rule reads that bed as a step 200 -> 50 from the ring: its first revolution
    # moves only cell 2, so the bed stays in cell 1 one revolution longer
    X = model.simulate(e0, [200.0, 50.0, 50.0], previous_rpm=50.0, step_rule="path")
    np.testing.assert_allclose(X, [e0, e1, e1, e0], atol=1e-15)


def test_nearest_bed_rule_blends_the_two_identified_speeds_by_distance():
    model = _two_beds()
    e0, e1, _ = np.eye(3)
    # 87.5 rpm is a quarter of the way from 50 to 200: 3/4 the steady bed at 50, 1/4 the
    # first revolution of the recorded lift
    X = model.simulate(e0, [87.5], previous_rpm=50.0, step_rule="nearest-bed")
    np.testing.assert_allclose(X[1], 0.75 * e0 + 0.25 * e1, atol=1e-15)
    # a designed speed within rounding of an identified one is that speed alone
    records = model.nearest_bed_records([200.0 - 1e-11], previous_rpm=50.0)
    assert [(b, w) for b, w, _, _ in records[0][2]] == [(200.0, 1.0)]


def test_nearest_bed_rule_chooses_along_the_start_bed_so_stays_linear():
    model = _two_beds()
    e0, e1, e2 = np.eye(3)
    # the operators are those chosen for the bed at 50 rpm; a second distribution in cell 2
    # meets columns the recorded revolutions did not count, which keep it where it is
    X = model.simulate(np.stack([e0, e2], axis=1), [200.0, 50.0], previous_rpm=50.0,
                       step_rule="nearest-bed")
    np.testing.assert_allclose(X[:, :, 0], [e0, e1, e0], atol=1e-15)
    np.testing.assert_allclose(X[:, :, 1], [e2, e2, e2], atol=1e-15)


def test_nearest_bed_records_name_each_record_and_its_distance():
    # after the blend at 87.5 rpm the bed is 3/4 in cell 0 and 1/4 in cell 1; at 200 rpm the
    # nearest recorded bed is the lift's first (all in cell 0), a quarter of the bed away
    records = _two_beds().nearest_bed_records([87.5, 200.0], previous_rpm=50.0, bed_records=1)
    assert records == [
        (0, 87.5, [(50.0, 0.75, "steady", 0.0), (200.0, 0.25, "50 -> 200 rpm, revolution 1",
                                                  0.0)]),
        (1, 200.0, [(200.0, 1.0, "50 -> 200 rpm, revolution 1", pytest.approx(0.25))])]
    with pytest.raises(ValidationError, match="no step responses"):
        _steady().nearest_bed_records([50.0])


def test_two_records_blend_inversely_to_the_distance_of_their_beds():
    model = _two_beds()
    # after the blend at 87.5 rpm the bed is (3/4, 1/4, 0): at 200 rpm the lift's first
    # revolution (bed in cell 0) is 0.25 from it and its second (cell 1) 0.75, so by hand they
    # weigh 3/4 and 1/4; the first moves cell 0 to 1, the second cell 1 to 2 (the other columns
    # stay where they are, as the steady operator keeps them)
    X = model.simulate(np.eye(3)[0], [87.5, 200.0], previous_rpm=50.0, bed_records=2)
    np.testing.assert_allclose(X[2], [0.1875, 0.75, 0.0625], atol=1e-15)
    # the default
    np.testing.assert_array_equal(model.simulate(np.eye(3)[0], [87.5, 200.0], previous_rpm=50.0),
                                  X)
    records = model.nearest_bed_records([87.5, 200.0], previous_rpm=50.0, bed_records=2)
    # where a recorded bed is the predicted one, it alone is used
    assert records[0][2] == [(50.0, 0.75, "steady", 0.0),
                             (200.0, 0.25, "50 -> 200 rpm, revolution 1", 0.0)]
    assert records[1][2] == [
        (200.0, pytest.approx(0.75), "50 -> 200 rpm, revolution 1", pytest.approx(0.25)),
        (200.0, pytest.approx(0.25), "50 -> 200 rpm, revolution 2", pytest.approx(0.75))]
    for bad in (0, True, 1.5):
        with pytest.raises(ValidationError, match="bed_records = "):
            model.simulate(np.eye(3)[0], [200.0], bed_records=bad)


def _getting_under_way():
    # _two_beds started from rest in cell 0 at 200 rpm, recorded for 4 revolutions: half the
    # bed moves to cell 1 in the first, then on towards cell 2, the ring, which it is within
    # 0.05 of from the fourth on (settled: its record there would only move 0.05 to cell 0)
    up = np.zeros((1, 4, 3, 3))
    up[0, 0, 0, 0] = up[0, 0, 1, 0] = 5.0
    up[0, 1, 1, 0] = up[0, 1, 2, 1] = 5.0
    up[0, 2, 2, 1], up[0, 2, 1, 1], up[0, 2, 2, 2] = 4.5, 0.5, 5.0
    up[0, 3, 0, 1], up[0, 3, 2, 2] = 0.5, 9.5
    return _two_beds().with_startup([200.0], up)


def test_nearest_bed_rule_uses_the_start_up_revolutions_while_the_bed_gets_under_way():
    model = _getting_under_way()
    e0, _, e2 = np.eye(3)
    half = np.array([0.5, 0.5, 0.0])
    # by hand: the start-up's own revolutions 2 and 3 (their beds are the predicted ones), then
    # the steady ring: the fourth's bed is 0.05 from it, within SETTLED_TV
    X = model.simulate(e0, [200.0] * 4, from_rest=True, bed_records=1)
    np.testing.assert_allclose(X, [e0, half, [0.0, 0.5, 0.5], [0.0, 0.05, 0.95],
                                   [0.0, 0.05, 0.95]], atol=1e-15)
    records = model.nearest_bed_records([200.0] * 4, from_rest=True, bed_records=1)
    assert [(k, r[0][2], r[0][3]) for k, _, r in records] == [
        (1, "start-up at 200 rpm, revolution 2", 0.0),
        (2, "start-up at 200 rpm, revolution 3", 0.0),
        (3, "steady", pytest.approx(0.05))]
    # without them the half-lifted bed takes the lift's first revolution (0.5 from it, the
    # first of the nearest), which moves cell 0 on to cell 1 and leaves cell 1 where it is
    plain = _two_beds().with_startup([200.0], model.startup.counts)
    np.testing.assert_allclose(plain.simulate(e0, [200.0] * 2, from_rest=True,
                                              bed_records=1)[2], [0, 1, 0], atol=1e-15)
    # the path rule does not use them; a ring brought down meets beds nearer other records
    np.testing.assert_array_equal(
        model.simulate(e0, [200.0] * 4, from_rest=True, step_rule="path"),
        plain.simulate(e0, [200.0] * 4, from_rest=True, step_rule="path"))
    np.testing.assert_array_equal(model.simulate(e2, [200.0, 50.0], previous_rpm=200.0),
                                  plain.simulate(e2, [200.0, 50.0], previous_rpm=200.0))


def _start_ups_between(*speeds_and_second_revolutions):
    # _two_beds with start-ups from rest in cell 0 at speeds that are not identified, recorded
    # for 2 revolutions: the first lifts the bed to cell 1, the second moves cell 1 as given
    rpms, counts = [], []
    for rpm, second in speeds_and_second_revolutions:
        C = np.zeros((2, 3, 3))
        C[0, 1, 0] = 10.0
        C[1, second, 1] = 10.0
        rpms.append(rpm)
        counts.append(C)
    return _two_beds().with_startup(rpms, np.stack(counts))


def test_start_up_revolutions_are_interpolated_between_the_start_up_speeds():
    e0, e1, e2 = np.eye(3)
    # at 80 rpm the lifted bed stays in cell 1 in revolution 2, at 170 it moves on to 2
    model = _start_ups_between((80.0, 1), (170.0, 2))
    # 102.5 rpm is a quarter of the way from 80 to 170: revolution 2 is 3/4 of the second
    # revolution at 80 and 1/4 of that at 170, by hand (the bed there, cell 1, is far from the
    # steady bed at 102.5 rpm: not settled)
    X = model.simulate(e0, [102.5, 102.5], from_rest=True)
    np.testing.assert_allclose(X, [e0, e1, 0.75 * e1 + 0.25 * e2], atol=1e-15)
    records = model.nearest_bed_records([102.5, 102.5], from_rest=True)
    assert records == [(1, 102.5, [(80.0, 0.75, "start-up at 80 rpm, revolution 2", 0.0),
                                   (170.0, 0.25, "start-up at 170 rpm, revolution 2", 0.0)])]
    # without them the bed in cell 1 takes the records at the identified speeds whose beds are
    # cell 1: the second revolutions of 200 -> 50 (to cell 0, weight 0.65 at 102.5 rpm) and of
    # 50 -> 200 (to cell 2, 0.35)
    old = model.simulate(e0, [102.5, 102.5], from_rest=True, startup_revolutions=False)
    np.testing.assert_allclose(old[2], 0.65 * e0 + 0.35 * e2, atol=1e-15)
    # once the schedule leaves its first speed the nearest-bed rule takes over: at 50 rpm the
    # bed in cell 1 falls to cell 0 (200 -> 50, revolution 2)
    X = model.simulate(e0, [102.5, 50.0], from_rest=True)
    np.testing.assert_allclose(X[2], e0, atol=1e-15)
    # a bed that is not getting under way from rest never uses them
    np.testing.assert_array_equal(
        model.simulate(e1, [102.5, 102.5], previous_rpm=102.5),
        model.simulate(e1, [102.5, 102.5], previous_rpm=102.5, startup_revolutions=False))


def test_a_start_up_revolution_whose_bed_had_settled_is_not_used():
    e0, e1, _ = np.eye(3)
    # a start-up at 55 rpm that stays in cell 0, the steady bed there (1/30 of it in cell 2:
    # within SETTLED_TV), and whose second revolution is made to lift it; its third starts from
    # cell 1, but the start-up ended when its bed settled
    C = np.zeros((1, 3, 3, 3))
    C[0, 0, 0, 0] = C[0, 1, 1, 0] = C[0, 2, 2, 1] = 10.0
    model = _two_beds().with_startup([55.0], C)
    X = model.simulate(e0, [55.0] * 3, from_rest=True)
    # revolution 2 is the nearest-bed rule's, by hand: at 50 rpm (weight 29/30) the steady bed
    # is the predicted one; at 200 rpm (1/30) the first revolution of the lift is
    np.testing.assert_allclose(X[2], 29 / 30 * e0 + 1 / 30 * e1, atol=1e-15)
    np.testing.assert_array_equal(X, model.simulate(e0, [55.0] * 3, from_rest=True,
                                                    startup_revolutions=False))


def test_start_up_revolutions_interpolate_in_any_gap_between_start_up_speeds():
    e0, e1, e2 = np.eye(3)
    model = _start_ups_between((80.0, 1), (120.0, 1), (170.0, 2))
    # 145 rpm is halfway between the second and third start-up speeds: half of each second
    # revolution, by hand
    X = model.simulate(e0, [145.0, 145.0], from_rest=True)
    np.testing.assert_allclose(X[2], 0.5 * e1 + 0.5 * e2, atol=1e-15)
    # a designed speed within rounding below the last one is that one alone
    X = model.simulate(e0, [170.0 - 1e-11] * 2, from_rest=True)
    np.testing.assert_allclose(X[2], e2, atol=1e-15)


def test_a_first_speed_outside_the_start_up_speeds_takes_the_nearest_one():
    e0, e1, _ = np.eye(3)
    # 60 rpm is identified-range but below the start-ups (80 and 170 rpm): both revolutions
    # are those of the start-up at 80 rpm, which lifts the bed to cell 1 and keeps it there
    model = _start_ups_between((80.0, 1), (170.0, 2))
    X = model.simulate(e0, [60.0, 60.0], from_rest=True)
    np.testing.assert_allclose(X, [e0, e1, e1], atol=1e-15)


def test_a_start_up_goes_on_by_the_nearest_bed_rule_after_its_recorded_revolutions():
    e0 = np.eye(3)[0]
    model = _start_ups_between((80.0, 1), (170.0, 2))
    # the start-ups recorded two revolutions; the third starts from the interpolated bed
    # (0, 3/4, 1/4), which the nearest record at each identified speed moves, by hand: at
    # 50 rpm (weight 0.65) 200 -> 50, revolution 2 (bed in cell 1: cell 1 falls to cell 0),
    # at 200 rpm (0.35) 50 -> 200, revolution 2 (bed in cell 1: cell 1 rises to cell 2)
    X = model.simulate(e0, [102.5] * 3, from_rest=True, bed_records=1)
    np.testing.assert_allclose(X[3], 0.65 * np.array([0.75, 0.0, 0.25]) + 0.35 * np.eye(3)[2],
                               atol=1e-15)


def test_start_up_records_join_the_bed_library_at_their_speed():
    model = _getting_under_way()
    e0 = np.eye(3)[0]
    # without the start-up interpolation the same start-up revolutions are found as records
    # of the nearest-bed rule at 200 rpm (their beds are the predicted ones), so the
    # prediction is the one by hand of the test above
    X = model.simulate(e0, [200.0] * 4, from_rest=True, startup_revolutions=False,
                       bed_records=1)
    np.testing.assert_allclose(X, [e0, [0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.0, 0.05, 0.95],
                                   [0.0, 0.05, 0.95]], atol=1e-15)


def test_a_revolution_without_counts_is_no_record_of_the_bed_library():
    # the steps of _two_beds with a third revolution that is empty (the step is shorter than
    # another), and start-ups at 50 and 200 rpm recorded for 2 revolutions, the second at 50
    # rpm empty; at 50 rpm the bed (3/4, 0, 1/4) of a bed running at 87.5 rpm then meets three
    # records, the steady bed (TV 1/4), 200 -> 50 revolution 1 (bed in cell 2, 3/4) and
    # revolution 2 (cell 1, 1), weighed 12/19, 4/19 and 3/19 by hand; the first and third
    # leave it where it is, the second moves cell 2 to cell 1
    two = _two_beds()
    padded = np.concatenate([two.steps.counts, np.zeros((2, 1, 3, 3))], axis=1)
    C = np.zeros((2, 2, 3, 3))
    C[:, 0, 0, 0] = C[1, 1, 2, 2] = 10.0
    model = two.with_steps(two.steps.pairs, padded).with_startup([50.0, 200.0], C)
    X = model.simulate(np.array([0.75, 0.0, 0.25]), [50.0], previous_rpm=87.5, bed_records=10)
    stays = np.array([0.75, 0.0, 0.25])
    np.testing.assert_allclose(X[1], 15 / 19 * stays + 4 / 19 * np.array([0.75, 0.25, 0.0]),
                               atol=1e-15)


def test_a_running_schedule_starts_from_the_steady_bed_of_its_first_speed():
    e0, e1, _ = np.eye(3)
    # no previous speed: the bed at 50 rpm (cell 0) stays, then the step to 200 rpm takes the
    # lift's first revolution (its bed is the steady bed at 50), by hand
    X = _two_beds().simulate(e0, [50.0, 200.0])
    np.testing.assert_allclose(X, [e0, e0, e1], atol=1e-15)


def test_start_up_revolutions_survive_the_file(tmp_path):
    model = _getting_under_way()
    back = SpeedScheduledModel.read(model.write(tmp_path / "s.h5"))
    np.testing.assert_array_equal(back.startup_later, model.startup_later)
    np.testing.assert_array_equal(back.startup.counts, model.startup.counts)
    e0 = np.eye(3)[0]
    np.testing.assert_array_equal(back.simulate(e0, [200.0] * 4, from_rest=True),
                                  model.simulate(e0, [200.0] * 4, from_rest=True))
    with pytest.raises(ValidationError, match=r"startup_later has shape \(1, 2, 3, 2\)"):
        dataclasses.replace(model, startup_later=np.zeros((1, 2, 3, 2)))
    with pytest.raises(ValidationError, match="startup_later has negative"):
        dataclasses.replace(model, startup_later=-model.startup_later)


def test_far_records_are_said(capsys):
    from drumctl.commands.surrogate import say_far_records

    say_far_records(_two_beds(), [87.5, 200.0], previous_rpm=50.0)
    assert capsys.readouterr().out == (
        "note: revolution 1 at 200 rpm: no recorded bed at 200 rpm is within TV 0.07 of the "
        "predicted one; the nearest (50 -> 200 rpm, revolution 1, TV 0.250) is used\n")


def test_an_unknown_step_rule_is_named():
    with pytest.raises(ValidationError, match="step_rule = 'nearest'"):
        _two_beds().simulate(np.eye(3)[0], [50.0], step_rule="nearest")


def test_chained_steps_survive_the_file(tmp_path):
    model = _chained_model()
    back = SpeedScheduledModel.read(model.write(tmp_path / "c.h5"))
    np.testing.assert_array_equal(back.steps.via, model.steps.via)
    sched = [200.0, 100.0, 100.0, 50.0, 50.0]
    np.testing.assert_array_equal(back.simulate(np.ones(3) / 3, sched, step_rule="path"),
                                  model.simulate(np.ones(3) / 3, sched, step_rule="path"))


def test_chained_step_validation_names_what_is_wrong():
    C = np.ones((2, 3, 3, 3))
    pairs = [(200.0, 50.0), (200.0, 50.0)]
    with pytest.raises(ValidationError, match="via has shape"):
        StepResponses(pairs, C, via=[(100.0, 2)])
    with pytest.raises(ValidationError, match="another speed than the step's two"):
        StepResponses(pairs, C, via=[(np.nan, 0), (50.0, 1)])
    with pytest.raises(ValidationError, match="revolutions >= 1"):
        StepResponses(pairs, C, via=[(np.nan, 0), (100.0, 0.5)])
    with pytest.raises(ValidationError, match="below the 3 recorded"):
        StepResponses(pairs, C, via=[(np.nan, 0), (100.0, 3)])
    with pytest.raises(ValidationError, match="distinct"):
        StepResponses(pairs, C, via=[(100.0, 1), (100.0, 1)])
    with pytest.raises(ValidationError, match=r"speeds \[75.0\] that are not identified"):
        _steady().with_steps(pairs, C, via=[(np.nan, 0), (75.0, 1)])


def test_settling_reads_every_recorded_revolution():
    e0 = np.eye(3)[0]
    # 3 revolutions: spread, spread, everything into cell 0 (settles at the last); spread
    # throughout (never: the record's length)
    steps = StepResponses([(50.0, 100.0), (50.0, 200.0)],
                          np.stack([np.stack([CYCLE, CYCLE, TO_0]), np.stack([CYCLE] * 3)]))
    assert steps.settled_after(0, e0) == 3 and not steps.never_settles(0, e0)
    assert steps.settled_after(1, e0) == 3 and steps.never_settles(1, e0)
    assert steps.settled_after(0, e0, tol=1.0) == 1


def test_columns_without_counts_take_the_steady_column():
    steady = SpeedScheduledModel.from_matrices([50.0, 100.0], np.stack([EYE, CYCLE]))
    C = np.zeros((1, 1, 3, 3))
    C[0, 0, 2, 0] = 4.0  # only cell 0 was occupied after the step: it went to cell 2
    model = steady.with_steps([(50.0, 100.0)], C)
    X = model.simulate(np.full(3, 1 / 3), [50.0, 100.0], step_rule="path")
    # cell 0 by the count, cells 1 and 2 by the steady CYCLE at 100 rpm (1 -> 2, 2 -> 0)
    np.testing.assert_allclose(X[2], [1 / 3, 0.0, 2 / 3])


def test_from_rest_then_step():
    model = _steady().with_startup([50.0], SWAP[None] * 3.0).with_steps(
        [(50.0, 100.0)], CYCLE[None, None] * 3.0)
    S0 = np.array([1.0, 0.0, 0.0])
    X = model.simulate(S0, [50.0, 100.0], from_rest=True, step_rule="path")
    np.testing.assert_allclose(X[1], SWAP @ S0)
    np.testing.assert_allclose(X[2], CYCLE @ SWAP @ S0)


def test_validation_names_what_is_wrong():
    with pytest.raises(ValidationError, match=r"speeds \[75.0\] that are not identified"):
        _steady().with_steps([(50.0, 75.0)], np.ones((1, 1, 3, 3)))
    with pytest.raises(ValidationError, match="between two different speeds"):
        StepResponses([(50.0, 50.0)], np.ones((1, 1, 3, 3)))
    with pytest.raises(ValidationError, match="distinct"):
        StepResponses([(50.0, 100.0), (50.0, 100.0)], np.ones((2, 1, 3, 3)))
    with pytest.raises(ValidationError, match="negative"):
        StepResponses([(50.0, 100.0)], -np.ones((1, 1, 3, 3)))
    with pytest.raises(ValidationError, match="same 3 cells"):
        _steady().with_steps([(50.0, 100.0)], np.ones((1, 1, 4, 4)))


def test_steps_survive_the_file(tmp_path):
    counts = np.stack([CYCLE, SWAP])[None] * 7.0
    model = _steady().with_steps([(50.0, 200.0)], counts)
    back = SpeedScheduledModel.read(model.write(tmp_path / "s.h5"))
    np.testing.assert_array_equal(back.steps.pairs, [[50.0, 200.0]])
    np.testing.assert_array_equal(back.steps.counts, counts)
    sched = [50.0, 200.0, 200.0]
    np.testing.assert_array_equal(back.simulate(np.ones(3) / 3, sched, step_rule="path"),
                                  model.simulate(np.ones(3) / 3, sched, step_rule="path"))
    assert SpeedScheduledModel.read(_steady().write(tmp_path / "plain.h5")).steps is None
    import h5py

    with h5py.File(tmp_path / "s.h5", "a") as fh:
        del fh["steps/counts"]
    with pytest.raises(StoreError, match="damaged"):
        SpeedScheduledModel.read(tmp_path / "s.h5")


def test_pool_steps_from_trajectories(grid88):
    centres = np.asarray(grid88.centres)
    rng = np.random.default_rng(5)
    model = SpeedScheduledModel.from_matrices([40.0, 120.0], np.stack([np.eye(88)] * 2),
                                              grid=grid88)
    runs, want = [], 0.0
    for _ in range(2):  # two runs of one step are summed
        cells = rng.integers(0, 88, size=(7, 20))  # 2 samples per revolution, 3 revolutions
        traj = Trajectory.from_arrays(centres[cells], 2, rpm=np.full(7, 120.0))
        runs.append(traj)
        want = want + step_counts(cells, 2, 2, n_cells=88)
    pairs, counts = pool_steps(runs, grid88, model.rpms, from_rpms=[40.0, 40.0])
    np.testing.assert_array_equal(pairs, [[40.0, 120.0]])
    np.testing.assert_array_equal(counts[0], want)
    with pytest.raises(ValidationError, match="does not record the speed it stepped from"):
        pool_steps(runs, grid88, model.rpms)
    with pytest.raises(ValidationError, match="from 70 rpm is not an identified speed"):
        pool_steps(runs[:1], grid88, model.rpms, from_rpms=[70.0])
    with pytest.raises(ValidationError, match="not a step"):
        pool_steps(runs[:1], grid88, model.rpms, from_rpms=[120.0])
    stepped = markov.with_step_runs(model, runs, from_rpms=[40.0, 40.0])
    np.testing.assert_array_equal(stepped.steps.counts, counts)
    # runs of one step of different lengths: the shorter one adds to its first revolutions
    short_cells = rng.integers(0, 88, size=(5, 20))   # 2 revolutions
    short = Trajectory.from_arrays(centres[short_cells], 2, rpm=np.full(5, 120.0))
    _, mixed = pool_steps([runs[0], short], grid88, model.rpms, from_rpms=[40.0, 40.0])
    first = step_counts(np.asarray(grid88.assign(runs[0].cross_section)), 2, 2, n_cells=88)
    second = step_counts(short_cells, 2, 2, n_cells=88)
    assert mixed.shape == (1, 3, 88, 88)
    np.testing.assert_array_equal(mixed[0, :2], first[:2] + second)
    np.testing.assert_array_equal(mixed[0, 2], first[2])


def test_start_up_revolutions_count_from_the_start_of_each_revolution_only():
    # 2 particles, 2 samples per revolution, lag 2 samples, 3 revolutions (7 samples): by hand,
    # one start per particle at samples 0, 2 and 4 (the bed changes within each revolution)
    cells = np.array([[0, 1], [1, 1], [2, 0], [2, 1], [0, 2], [1, 2], [1, 0]])
    C = markov.startup_revolution_counts(cells, 2, 2, n_cells=3)
    want = np.zeros((3, 3, 3))
    for j, t in enumerate((0, 2, 4)):
        for p in range(2):
            want[j, cells[t + 2, p], cells[t, p]] += 1
    np.testing.assert_array_equal(C, want)
    np.testing.assert_array_equal(C[0], markov.startup_counts(cells, 2, n_cells=3))


def test_start_up_runs_pool_by_speed_and_revolution(grid88):
    centres = np.asarray(grid88.centres)
    rng = np.random.default_rng(8)
    model = SpeedScheduledModel.from_matrices([40.0, 120.0], np.stack([np.eye(88)] * 2),
                                              grid=grid88)
    long_cells = rng.integers(0, 88, size=(7, 20))  # 3 revolutions at 120 rpm
    short_cells = rng.integers(0, 88, size=(5, 20))  # 2 revolutions at 120 rpm
    other_cells = rng.integers(0, 88, size=(3, 20))  # 1 revolution at 40 rpm
    runs = [Trajectory.from_arrays(centres[c], 2, rpm=np.full(len(c), w))
            for c, w in ((long_cells, 120.0), (short_cells, 120.0), (other_cells, 40.0))]
    up = markov.with_startup_runs(model, runs)
    np.testing.assert_array_equal(up.startup.rpms, [40.0, 120.0])
    by_hand = {w: markov.startup_revolution_counts(c, 2, 2, n_cells=88)
               for w, c in ((40.0, other_cells), ("long", long_cells), ("short", short_cells))}
    np.testing.assert_array_equal(up.startup.counts[0], by_hand[40.0][0])
    np.testing.assert_array_equal(up.startup.counts[1], by_hand["long"][0] + by_hand["short"][0])
    # revolutions 2 and 3: the shorter run adds to the second only; 40 rpm has none
    assert up.startup_later.shape == (2, 2, 88, 88)
    np.testing.assert_array_equal(up.startup_later[1, 0], by_hand["long"][1] + by_hand["short"][1])
    np.testing.assert_array_equal(up.startup_later[1, 1], by_hand["long"][2])
    assert up.startup_later[0].sum() == 0
    # one revolution each: no later revolutions
    assert markov.with_startup_runs(model, runs[2:]).startup_later is None


def test_chained_runs_pool_by_their_whole_path(grid88):
    centres = np.asarray(grid88.centres)
    rng = np.random.default_rng(6)
    model = SpeedScheduledModel.from_matrices([40.0, 120.0, 200.0], np.stack([np.eye(88)] * 3),
                                              grid=grid88)
    cells = [rng.integers(0, 88, size=(7, 20)) for _ in range(3)]
    runs = [Trajectory.from_arrays(centres[c], 2, rpm=np.full(7, 40.0)) for c in cells]
    # two runs of 200 -> 120 (1 revolution) -> 40 are summed; 2 revolutions at 120 is its own
    pairs, via, counts = markov.pool_chained_steps(
        runs, [(200.0, 120.0, 1), (200.0, 120.0, 2), (200.0, 120.0, 1)], grid88, model.rpms)
    np.testing.assert_array_equal(pairs, [[200.0, 40.0], [200.0, 40.0]])
    np.testing.assert_array_equal(via, [[120.0, 1.0], [120.0, 2.0]])
    np.testing.assert_array_equal(counts[0], step_counts(cells[0], 2, 2, n_cells=88)
                                  + step_counts(cells[2], 2, 2, n_cells=88))
    np.testing.assert_array_equal(counts[1], step_counts(cells[1], 2, 2, n_cells=88))
    # beside a plain step into the same speed, each stays apart in the model
    plain = Trajectory.from_arrays(centres[cells[0]], 2, rpm=np.full(7, 40.0))
    both = markov.with_step_runs(model, [plain], from_rpms=[200.0], chain_runs=runs[:2],
                                 chains=[(200.0, 120.0, 1), (200.0, 120.0, 2)])
    assert both.steps.index(200.0, 40.0) == 0 and both.steps.chained(200.0, 120.0, 2, 40.0) == 2
    with pytest.raises(ValidationError, match="one .from_rpm, via_rpm, revolutions. per run"):
        markov.pool_chained_steps(runs, [(200.0, 120.0, 1)], grid88, model.rpms)
    with pytest.raises(ValidationError, match="revolutions = 0 at the speed between"):
        markov.pool_chained_steps(runs[:1], [(200.0, 120.0, 0)], grid88, model.rpms)
    with pytest.raises(ValidationError, match="via 90 rpm is not an identified speed"):
        markov.pool_chained_steps(runs[:1], [(200.0, 90.0, 1)], grid88, model.rpms)


def test_a_dem_run_records_the_speed_its_bed_was_turning_at(tiny, tiny_bed):
    from drumctl import dem

    first, bed = dem.run(tiny, bed=tiny_bed, rpm=90.0, revolutions=1, warmup_revolutions=0,
                         samples_per_revolution=2, progress=False, return_bed=True)
    assert first.meta["start_rpm"] == 0.0  # the settled bed
    second = dem.run(tiny, bed=bed, rpm=120.0, revolutions=1, warmup_revolutions=0,
                     samples_per_revolution=2, progress=False)
    assert second.meta["start_rpm"] == 90.0


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), n_steps=st.integers(1, 6),
       speeds=st.lists(st.floats(30.0, 330.0), min_size=1, max_size=12))
def test_every_operator_of_a_schedule_is_column_stochastic(seed, n_steps, speeds):
    # recorded steps between a subset of the identified speeds, with columns never seen, and
    # schedules anywhere in (and beyond, clamped) the range: blends, stand-ins and fallbacks
    rng = np.random.default_rng(seed)
    n, rpms = 4, np.array([50.0, 100.0, 150.0, 200.0, 300.0])
    Ps = rng.random((rpms.size, n, n))
    model = SpeedScheduledModel.from_matrices(rpms, Ps / Ps.sum(axis=1, keepdims=True))
    pairs = [(a, b) for a in rpms[[0, 1, 3, 4]] for b in rpms[[0, 1, 3, 4]] if a != b]
    pick = rng.choice(len(pairs), size=min(n_steps, len(pairs)), replace=False)
    C = rng.integers(0, 3, size=(pick.size, 2, n, n)).astype(float)
    model = model.with_steps([pairs[i] for i in pick], C)
    mats, index = model.schedule_matrices(speeds, clamp=True, step_rule="path")
    assert mats.min() >= 0.0
    np.testing.assert_allclose(mats[index].sum(axis=1), 1.0, atol=1e-12)
