"""The Verlet list against an all-pairs search, at builds and between them; history carry-over."""

import numpy as np
import pytest

from drumctl.dem import fill
from drumctl.dem.engine import State
from drumctl.dem.neighbours import all_pairs, list_pairs
from drumctl.scene import Scene


def _random_positions(scene, n, rng):
    """Uniform positions in the drum's box (overlaps allowed: the list must not care)."""
    R, L = scene.drum.radius, scene.drum.length
    r = R * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(0, L, n) % L])


@pytest.mark.parametrize("axial, length", [("periodic", 0.012), ("walls", 0.012),
                                           ("periodic", 0.006), ("periodic", 0.0085)])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_build_equals_all_pairs(axial, length, seed):
    # short periodic axes give 1 or 2 cells along z, where the stencil must not double count
    scene = Scene().updated(drum={"diameter": 0.03, "length": length, "axial": axial},
                            particles={"count": 60})
    rng = np.random.default_rng(seed)
    bed = fill(scene)
    state = State(scene, bed)
    pos = _random_positions(scene, state.n, rng)
    state.pos[:] = pos
    cnt = state.rebuild()
    got = list_pairs(state.start, state.nbr)
    want = all_pairs(pos, state.radius, state.skin, axial == "periodic", length)
    assert len(want) > 0
    assert got == want
    assert len(got) == cnt  # no duplicates


def test_list_holds_every_contact_between_rebuilds_and_equals_all_pairs_at_builds(make_tiny):
    scene = make_tiny()
    bed = fill(scene)  # a loose fill falling under gravity: many rebuilds
    state = State(scene, bed)
    dt = scene.time_step
    builds_checked = 0
    last = state.rebuilds
    for _ in range(300):
        state.advance(5, dt, 0.0, scene.run.omega, 0.0)
        listed = list_pairs(state.start, state.nbr)
        touching = all_pairs(state.pos, state.radius, 0.0, True, scene.drum.length)
        assert touching <= listed
        if state.rebuilds != last:
            # the list is exactly the all-pairs result at the positions of the last build
            assert listed == all_pairs(state.x_ref, state.radius, state.skin, True,
                                       scene.drum.length)
            builds_checked += 1
            last = state.rebuilds
    assert builds_checked >= 5
    assert len(touching) > 50


def test_history_survives_a_rebuild(tiny, tiny_bed):
    state = State(tiny, tiny_bed)
    state.advance(200, tiny.time_step, 0.0, tiny.run.omega, 0.0)
    pairs, springs = state.contact_pairs()
    assert len(pairs) > 100
    # particles moved since the last build, so the cell order of some pairs flips: their
    # springs must move to the other particle's row with the sign changed
    # particles moved since the last build, so some pairs now sit in the other particle's row:
    # their springs must move there with the sign changed
    def owners():
        rows = state.ids[np.repeat(np.arange(state.n), np.diff(state.start))]
        partners = state.ids[state.nbr[:state.list_size]]
        return {(min(i, j), max(i, j)): i for i, j in zip(rows, partners)}

    before = owners()
    assert state.rebuild() > 0
    after = owners()
    assert sum(before[tuple(p)] != after[tuple(p)] for p in pairs) > 0
    pairs_after, springs_after = state.contact_pairs()
    np.testing.assert_array_equal(pairs_after, pairs)
    np.testing.assert_array_equal(springs_after, springs)


def test_checkpoint_restores_history(tiny, tiny_bed):
    state = State(tiny, tiny_bed)
    state.advance(100, tiny.time_step, 0.0, tiny.run.omega, 0.0)
    bed = state.to_bed()
    again = State(tiny, bed)
    p1, h1 = state.contact_pairs()
    p2, h2 = again.contact_pairs()
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(h1, h2)
