"""The oracle of studies/surrogate_across_regimes.py: per-revolution counts of a DEM run."""

import importlib.util
from pathlib import Path

import numpy as np

from drumctl.analysis import propagate_schedule
from drumctl.markov import cell_distributions
from drumctl.stochastic import counts_to_P

STUDY = Path(__file__).parents[1] / "studies" / "surrogate_across_regimes.py"


def _study():
    spec = importlib.util.spec_from_file_location("surrogate_across_regimes", STUDY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_revolution_counts_take_one_start_per_particle_at_each_revolution():
    # 3 particles, 2 samples per revolution, 2 revolutions; -1 is in no cell
    cells = np.array([[0, 1, 2], [1, 1, 0], [1, 2, 0], [2, 0, 0], [2, -1, 1]])
    C = _study()._revolution_counts(cells, 3, 2)
    expected = np.zeros((2, 3, 3), dtype=int)  # C[k, to, from], worked out by hand
    expected[0, 1, 0] = expected[0, 2, 1] = expected[0, 0, 2] = 1  # samples 0 -> 2
    expected[1, 2, 1] = expected[1, 1, 0] = 1  # samples 2 -> 4; particle 1 leaves the cells
    np.testing.assert_array_equal(C, expected)


def test_a_runs_own_counts_carry_its_whole_bed_revolution_by_revolution():
    rng = np.random.default_rng(3)
    n_cells, spr, n_rev = 6, 4, 5
    cells = rng.integers(0, n_cells, size=(n_rev * spr + 1, 40))
    C = _study()._revolution_counts(cells, n_cells, spr)
    S = cell_distributions(cells, n_cells, every=spr)
    X = propagate_schedule(counts_to_P(C), np.arange(n_rev), S[0])
    np.testing.assert_allclose(X, S, atol=1e-12)
