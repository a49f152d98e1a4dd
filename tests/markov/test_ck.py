"""The Chapman-Kolmogorov test (drumctl.markov.ck)."""

import numpy as np

from drumctl import markov as mk

from factories import random_P, simulate_chain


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


def test_ck_table_lists_each_k_with_the_error_over_the_noise():
    table = _ck([0.3, 0.05, 0.2], [0.1, 0.1, 0.0]).table().splitlines()
    assert table[0] == "Chapman-Kolmogorov test, lag 1 samples"
    rows = [line.split() for line in table[2:]]
    assert [r[0] for r in rows] == ["1", "2", "3"]
    assert [r[-1] for r in rows] == ["3.00", "0.50", "inf"]  # no noise: an infinite ratio
