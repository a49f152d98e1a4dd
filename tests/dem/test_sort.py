"""Re-sorting the particles into cell order: nothing physical changes, and restarts stay exact."""

import dataclasses

import numpy as np

from drumctl.dem.engine import State
from drumctl.dem.neighbours import all_pairs, list_pairs


def test_sort_keeps_the_state_and_puts_the_slots_in_cell_order(tiny, tiny_bed):
    state = State(tiny, tiny_bed, sort_interval=0)
    state.advance(600, tiny.time_step, 0.0, tiny.run.omega, 0.0)
    before = (state.positions(), state.velocities(), state.spins(), state.radii())
    pairs, springs = state.contact_pairs()
    ref, old_ids = state.x_ref.copy(), state.ids.copy()
    state.sort()
    assert not np.array_equal(state.ids, old_ids)  # the particles moved in memory
    for a, b in zip(before, (state.positions(), state.velocities(), state.spins(),
                             state.radii())):
        np.testing.assert_array_equal(a, b)
    pairs_after, springs_after = state.contact_pairs()
    np.testing.assert_array_equal(pairs_after, pairs)
    np.testing.assert_array_equal(springs_after, springs)
    # the list is the list of the last build's positions, in the new numbering
    old_slot = np.empty(state.n, dtype=np.int64)
    old_slot[old_ids] = np.arange(state.n)
    np.testing.assert_array_equal(state.x_ref, ref[:, old_slot[state.ids]])
    assert list_pairs(state.start, state.nbr) == all_pairs(
        state.x_ref, state.radius, state.skin, True, tiny.drum.length)
    # slots follow the cells (of the build's positions): neighbours in memory are neighbours
    # in space
    g, x = state.grid, state.x_ref
    cell = (np.floor(x[2] * g[3]) * g[5] + np.floor((x[1] - g[0]) * g[2])) * g[4] \
        + np.floor((x[0] - g[0]) * g[1])
    assert np.all(np.diff(cell) >= 0)


def test_a_run_restarted_across_a_sort_continues_exactly(tiny, tiny_bed):
    dt, w = tiny.time_step, tiny.run.omega
    whole = State(tiny, tiny_bed, sort_interval=500)
    whole.advance(700, dt, 0.0, w, 0.0)
    bed = whole.to_bed()
    whole.advance(700, dt, 0.0, w, 0.0)   # sorts first: 700 steps since the last sort
    assert not np.array_equal(whole.ids, bed.storage_order)
    again = State(tiny, bed, sort_interval=500)
    again.advance(700, dt, 0.0, w, 0.0)   # the bed carries the order and the step count
    np.testing.assert_array_equal(again.positions(), whole.positions())
    np.testing.assert_array_equal(again.spins(), whole.spins())
    np.testing.assert_array_equal(again.ids, whole.ids)


def test_sorting_changes_the_summation_order_only(tiny, tiny_bed):
    # a bed held in a scrambled order, run as it is and re-sorted first: the runs differ by
    # rounding only, over a few hundred steps
    dt, w = tiny.time_step, tiny.run.omega
    rng = np.random.default_rng(0)
    scrambled = dataclasses.replace(tiny_bed,
                                    storage_order=rng.permutation(tiny_bed.n_particles))
    plain = State(tiny, scrambled, sort_interval=0)
    plain.advance(300, dt, 0.0, w, 0.0)
    sorted_ = State(tiny, scrambled, sort_interval=0)
    sorted_.sort()
    assert not np.array_equal(sorted_.ids, plain.ids)
    sorted_.advance(300, dt, 0.0, w, 0.0)
    d = np.abs(sorted_.positions() - plain.positions()).max()
    assert 0.0 < d < 1e-9 * tiny.particles.diameter
