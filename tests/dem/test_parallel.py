"""The numba-parallel kernels (``State(threads=2)``) against the serial ones.

The parallel force evaluation sums each thread's forces in a fixed order, so it differs from the
serial run by rounding only, and a run is reproducible for a given thread count.
"""

import numpy as np
import pytest

from drumctl.dem.engine import State


def advanced(scene, bed, threads, steps):
    state = State(scene, bed, threads=threads)
    state.advance(steps, scene.time_step, 0.0, scene.run.omega, 0.0)
    return state


@pytest.fixture(scope="module")
def tiny_walls(make_tiny):
    """The tiny drum with its end walls, and its settled bed."""
    from drumctl.dem import settle

    scene = make_tiny().updated(drum={"axial": "walls"})
    return scene, settle(scene, progress=False)


@pytest.mark.parametrize("axial, threads", [("periodic", 2), ("walls", 2), ("walls", 3)])
def test_threads_match_the_serial_kernels(tiny, tiny_bed, tiny_walls, axial, threads):
    # 400 steps include list rebuilds, wall contacts and the rotating wall; rounding differences
    # between the two summation orders grow slowly over so few steps (measured: 6e-14 of a
    # diameter in position, 2e-11 of the largest force)
    scene, bed = (tiny, tiny_bed) if axial == "periodic" else tiny_walls
    serial = advanced(scene, bed, 1, 400)
    parallel = advanced(scene, bed, threads, 400)
    assert serial.rebuilds > 0 and parallel.rebuilds == serial.rebuilds
    if axial == "walls":  # the end walls are touched, so their forces are compared too
        assert np.any(serial.pos[2] < serial.radius) and np.any(
            serial.pos[2] > scene.drum.length - serial.radius)
    scale = scene.particles.diameter
    assert np.max(np.abs(parallel.pos - serial.pos)) < 1e-11 * scale
    vscale = np.max(np.abs(serial.vel))
    assert np.max(np.abs(parallel.vel - serial.vel)) < 1e-9 * vscale
    fscale = np.max(np.abs(serial.frc))
    assert np.max(np.abs(parallel.frc - serial.frc)) < 1e-8 * fscale
    assert parallel.list_size == serial.list_size


def test_two_threads_are_reproducible(tiny, tiny_bed):
    a = advanced(tiny, tiny_bed, 2, 200)
    b = advanced(tiny, tiny_bed, 2, 200)
    assert np.array_equal(a.pos, b.pos) and np.array_equal(a.omg, b.omg)


def test_parallel_list_build_gives_the_serial_list(tiny, tiny_bed):
    serial = advanced(tiny, tiny_bed, 1, 400)
    parallel = advanced(tiny, tiny_bed, 2, 400)
    # the same rebuild steps (same positions to rounding), so the same list, entry by entry
    used = serial.list_size
    np.testing.assert_array_equal(parallel.start, serial.start)
    np.testing.assert_array_equal(parallel.nbr[:used], serial.nbr[:used])


@pytest.mark.parametrize("threads", [1, 2])
def test_a_full_neighbour_list_grows_without_changing_the_run(tiny, tiny_bed, threads):
    reference = advanced(tiny, tiny_bed, threads, 400)
    state = State(tiny, tiny_bed, threads=threads)
    # the scratch the next rebuild writes into is far too small: the kernel stops before that
    # rebuild, the list grows, and the run resumes exactly there
    state.tmp_nbr, state.tmp_hist = state.tmp_nbr[:10].copy(), state.tmp_hist[:10].copy()
    state.advance(400, tiny.time_step, 0.0, tiny.run.omega, 0.0)
    assert state.tmp_nbr.shape[0] >= state.list_size
    np.testing.assert_array_equal(state.pos, reference.pos)
    np.testing.assert_array_equal(state.omg, reference.omg)
