"""The posterior of an identified P and the CDI summary (drumctl.markov.posterior)."""

import numpy as np
import pytest

from drumctl import markov as mk
from drumctl.analysis import cdi
from drumctl.cells import CellGrid

from factories import random_P, simulate_chain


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
    assert s.bias == pytest.approx(s.median - s.value)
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


def test_posterior_defaults_no_prior_and_a_95_percent_level():
    from drumctl.markov.posterior import Posterior
    from drumctl.stochastic import counts_to_P

    C = np.array([[6.0, 1.0, 0.0], [2.0, 3.0, 0.0], [0.0, 0.0, 0.0]])
    post = Posterior(counts_to_P(C), C, C)
    S = post.sample(20000, rng=2)
    # Dirichlet(C) without pseudo-counts: its mean is the estimate, the empty column fixed
    np.testing.assert_allclose(S.mean(axis=0), counts_to_P(C), atol=0.01)
    f = lambda p: p[0, 0]  # noqa: E731
    assert post.credible_interval(f, rng=3) == post.credible_interval(f, level=0.95, rng=3)
    lo, hi = post.credible_interval(f, rng=3)
    assert 0.4 < lo < 0.75 < hi < 0.99   # Beta(6, 2): 95 % interval 0.47 .. 0.97
    with pytest.raises(ValueError, match="read-only"):
        post.active[0] = 2


def test_a_column_with_one_counted_exit_is_certain_in_every_sample():
    from drumctl.markov.posterior import Posterior
    from drumctl.stochastic import counts_to_P

    C = np.array([[0.0, 0.0], [3.0, 0.0]])   # 0 -> 1 three times; cell 1 never left
    S = Posterior(counts_to_P(C), C, C).sample(5, rng=0)
    np.testing.assert_array_equal(S, np.broadcast_to([[0.0, 0.0], [1.0, 1.0]], (5, 2, 2)))
