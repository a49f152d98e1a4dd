"""The headline CDI: unit counts and the resampled estimate (drumctl.markov.resampling)."""

import numpy as np
import pytest

from drumctl import markov as mk
from drumctl.errors import ValidationError

from factories import simulate_chain


def test_unit_counts_put_each_transition_in_its_particles_group_and_its_revolutions_block():
    # 2 particles, 2 samples per revolution, lag 2, 7 samples: starts 0..4 lie in revolutions
    # 0, 0, 1, 1, 2. Particle 0 sits in cell 0, particle 1 in cell 2; particle 1 is nowhere at
    # sample 3, so its transitions from start 1 and start 3 are not counted.
    traj = np.array([[0, 2]] * 7)
    traj[3, 1] = -1
    U = mk.unit_counts(traj, 2, samples_per_revolution=2, n_cells=3, groups=2, blocks=10)
    assert U.shape == (2, 3, 3, 3)
    g0 = next(g for g in range(2) if U[g, :, 0, 0].sum())
    g1 = 1 - g0
    assert U[g0, :, 0, 0].tolist() == [2, 2, 1]
    assert U[g1, :, 2, 2].tolist() == [1, 1, 1]
    assert U.sum() == 8
    # three revolutions in two blocks: revolutions 0 and 1 share block 0 (r * 2 // 3)
    V = mk.unit_counts(traj, 2, samples_per_revolution=2, n_cells=3, groups=2, blocks=2)
    assert V.shape == (2, 2, 3, 3)
    assert V[g0, :, 0, 0].tolist() == [4, 1]
    assert V[g1, :, 2, 2].tolist() == [2, 1]


def test_unit_counts_sum_to_the_transition_counts_with_masks_and_gaps():
    rng = np.random.default_rng(4)
    traj = rng.integers(-1, 6, size=(61, 37))
    mask = rng.random(61) < 0.7
    for mode in ("sliding", "strided"):
        U = mk.unit_counts(traj, 5, samples_per_revolution=5, n_cells=6, mode=mode,
                           start_mask=mask, groups=8, blocks=4)
        C = mk.count_transitions(traj, 5, mode, mask, 6)
        assert U.shape[:2] == (8, 4)
        assert np.array_equal(U.sum(axis=(0, 1)), C)


def test_a_model_keeps_its_unit_counts_through_its_file(tmp_path):
    rng = np.random.default_rng(1)
    P = np.roll(np.eye(5), 1, axis=0) * 0.6 + 0.4 / 5
    traj = simulate_chain(P, 60, 41, rng)
    m = mk.estimate(traj, 2, samples_per_revolution=2)
    assert np.array_equal(m.unit_counts.sum(axis=(0, 1)), m.counts)
    back = mk.TransitionModel.read(m.write(tmp_path / "m.h5"))
    assert np.array_equal(back.unit_counts, m.unit_counts)
    assert back.cdi_estimate() == m.cdi_estimate()
    bare = mk.estimate_from_counts(m.counts, lag=2, samples_per_revolution=2)
    with pytest.raises(ValidationError, match="no unit counts"):
        bare.cdi_estimate()
    with pytest.raises(ValidationError, match="do not sum to counts"):
        mk.estimate_from_counts(m.counts + 1, lag=2, samples_per_revolution=2,
                                unit_counts=m.unit_counts)


def _mixing_cycle(a: float, n: int = 8):
    """P = a * (shift by one cell) + (1 - a) * (uniform): eigenvalues 1 and a e^(2 pi i k / n),
    so CDI = a * sum_k |2 pi k / n| over k = 1 .. n - 1 with angles in (-pi, pi]."""
    P = a * np.roll(np.eye(n), 1, axis=0) + (1.0 - a) / n
    k = np.arange(1, n)
    true = a * np.abs(np.angle(np.exp(2j * np.pi * k / n))).sum()
    return P, float(true)


def test_the_estimate_removes_the_finite_data_bias_of_a_chain_that_forgets_at_once():
    # a = 0: every column is uniform, the true CDI is 0 and all of the estimated P's CDI is
    # sampling noise: eigenvalues of size ~ counts^-1/2, so its bias falls as data^-1/2 and
    # the extrapolation with that exponent removes it; the default exponent (1, the order of
    # the bias of smooth functions of counts) removes part of it
    P, true = _mixing_cycle(0.0)
    assert true == 0.0
    rng = np.random.default_rng(3)
    raw, est, est_default, cover = [], [], [], []
    for rep in range(12):
        U = mk.unit_counts(simulate_chain(P, 40, 21, rng), 1, samples_per_revolution=1,
                           n_cells=8)
        e = mk.cdi_estimate(U, n=40, rng=rep, exponent=0.5)
        raw.append(e.raw)
        est.append(e.value)
        est_default.append(mk.cdi_estimate(U, n=2, rng=rep).value)
        cover.append(e.low <= true <= e.high)
        assert e.low <= e.value <= e.high
    assert np.mean(raw) > 0.4
    assert np.mean(est) < 0.3 * np.mean(raw)
    assert np.mean(est_default) < 0.75 * np.mean(raw)
    assert np.mean(cover) >= 0.8


def test_the_interval_covers_the_closed_form_cdi_of_a_rotating_chain():
    P, true = _mixing_cycle(0.4)
    assert true == pytest.approx(0.4 * 4 * np.pi)  # angles pi/4, pi/2, 3pi/4, pi and back
    rng = np.random.default_rng(5)
    hits = 0
    for rep in range(10):
        U = mk.unit_counts(simulate_chain(P, 40, 21, rng), 1, samples_per_revolution=1,
                           n_cells=8)
        e = mk.cdi_estimate(U, n=60, rng=rep)
        hits += e.low <= true <= e.high
    assert hits >= 8


def test_revolutions_that_differ_widen_the_interval():
    # the same particles in every group; the revolutions alternate between a bed that turns
    # (a cycle) and one that stays: only resampling revolutions sees that spread
    n = 6
    cycle = np.roll(np.eye(n, dtype=np.int64), 1, axis=0) * 50
    stay = np.eye(n, dtype=np.int64) * 50
    alike = np.stack([np.stack([cycle + stay] * 6)] * 10)  # (10 groups, 6 blocks, n, n)
    differ = np.stack([np.stack([cycle * 2, stay * 2] * 3)] * 10)
    assert np.array_equal(alike.sum(axis=(0, 1)), differ.sum(axis=(0, 1)))
    e_alike = mk.cdi_estimate(alike, n=60, rng=0)
    e_differ = mk.cdi_estimate(differ, n=60, rng=0)
    assert e_alike.raw == pytest.approx(e_differ.raw)
    assert e_alike.halfwidth < 1e-9
    assert e_differ.halfwidth > 0.1


@pytest.mark.parametrize("kwargs, match", [
    ({"level": 1.0}, "level = 1.0"),
    ({"n": 1}, "n = 1"),
    ({"exponent": 0.0}, "exponent = 0.0"),
])
def test_bad_arguments_name_themselves(kwargs, match):
    U = np.ones((2, 2, 3, 3), dtype=np.int64)
    with pytest.raises(ValidationError, match=match):
        mk.cdi_estimate(U, **kwargs)
    with pytest.raises(ValidationError, match="shape"):
        mk.cdi_estimate(np.ones((2, 3, 3)))
    with pytest.raises(ValidationError, match="integers >= 0"):
        mk.cdi_estimate(-U)


def test_the_estimate_extrapolates_in_revolutions_as_in_particles():
    # one particle group, two revolution blocks in which the bed turns at different rates
    # (P = (1 - s) I + s shift, exact counts): the halves of the revolutions are the two
    # blocks, the whole is their mean, and with a = 1 the estimate is 2 CDI(whole) - the mean
    # CDI of the halves. CDIs from the circulant's eigenvalues 1 - s + s e^(2 pi i k / n).
    n = 6

    def P(s):
        return (1 - s) * np.eye(n) + s * np.roll(np.eye(n), 1, axis=0)

    def closed(s):
        lam = 1 - s + s * np.exp(2j * np.pi * np.arange(n) / n)
        return float(np.sum(np.abs(lam) * np.abs(np.angle(lam))))

    U = np.stack([np.rint(1000 * P(0.2)), np.rint(1000 * P(0.4))]).astype(np.int64)[None]
    e = mk.cdi_estimate(U, n=4, rng=0)
    assert e.raw == pytest.approx(closed(0.3), rel=1e-9)
    assert e.value == pytest.approx(2 * closed(0.3) - (closed(0.2) + closed(0.4)) / 2,
                                    rel=1e-9)
    assert mk.cdi_estimate(U, n=4, rng=0, extrapolate=("particles",)).value == \
        pytest.approx(closed(0.3), rel=1e-9)
    # a = 1/2: the correction is (half - whole) / (sqrt(2) - 1)
    half = (closed(0.2) + closed(0.4)) / 2
    assert mk.cdi_estimate(U, n=4, rng=0, exponent=0.5).value == pytest.approx(
        closed(0.3) - (half - closed(0.3)) / (np.sqrt(2) - 1), rel=1e-9)
    with pytest.raises(ValidationError, match="extrapolate"):
        mk.cdi_estimate(U, extrapolate=("time",))


def test_blocks_count_from_the_first_revolution_a_transition_starts_in():
    traj = np.zeros((7, 2), dtype=np.int64)  # starts 0..4 in revolutions 0, 0, 1, 1, 2
    later = np.arange(7) >= 2  # starts 2..4: revolutions 1 and 2 only
    U = mk.unit_counts(traj, 2, samples_per_revolution=2, n_cells=1, groups=1, start_mask=later)
    assert U.shape == (1, 2, 1, 1) and U[0, :, 0, 0].tolist() == [4, 2]


def test_the_interval_scales_with_students_t_of_its_level():
    from scipy.stats import t

    rng = np.random.default_rng(2)
    P = 0.5 * np.roll(np.eye(6), 1, axis=0) + 0.5 / 6
    U = mk.unit_counts(simulate_chain(P, 40, 21, rng), 1, samples_per_revolution=1, n_cells=6)
    wide, narrow = mk.cdi_estimate(U, level=0.95, rng=3), mk.cdi_estimate(U, level=0.5, rng=3)
    assert wide.value == narrow.value and narrow.low > 0
    assert wide.dof == narrow.dof and 1 < wide.dof < np.inf
    assert (wide.high - wide.value) / (narrow.high - narrow.value) == pytest.approx(
        t.ppf(0.975, wide.dof) / t.ppf(0.75, wide.dof), rel=1e-5)


def test_the_quantile_is_students_t_from_the_table():
    from drumctl.markov.resampling import _quantile

    # two-sided 95 % points of t with 4 and 9 degrees of freedom, and the normal one
    assert _quantile(0.95, 4.0) == pytest.approx(2.776445, abs=1e-6)
    assert _quantile(0.95, 9.0) == pytest.approx(2.262157, abs=1e-6)
    assert _quantile(0.95, np.inf) == pytest.approx(1.959964, abs=1e-6)


def test_variance_components_are_unbiased_and_their_degrees_of_freedom_pooled():
    from drumctl.markov.resampling import _interval_sd

    # G = 20 groups, B = 10 blocks; bootstrap variances 1 (groups), 0.5 (cells), 2 over the
    # 10 blocks and 3 over 5 merged blocks: each times m / (m - 1), the larger block level,
    # and Welch-Satterthwaite degrees of freedom, worked by hand
    vg, vc, vb = 1.0 * 20 / 19, 0.5 * 200 / 199, 3.0 * 5 / 4
    total = vg + vb - vc
    dof = total ** 2 / (vg ** 2 / 19 + vb ** 2 / 4 + vc ** 2 / 199)
    sd, got = _interval_sd(20, 10, 1.0, 0.5, [(10, 2.0), (5, 3.0)])
    assert sd == pytest.approx(np.sqrt(total), rel=1e-12)
    assert got == pytest.approx(dof, rel=1e-12)
    # blocks alone when the cells' noise would take the sum below them; none at all
    assert _interval_sd(20, 10, 0.1, 5.0, [(10, 2.0)]) == pytest.approx(
        (np.sqrt(2.0 * 10 / 9), 9.0))
    assert _interval_sd(1, 1, 0.0, 0.0, [(1, 0.0)]) == (0.0, np.inf)


def test_revolutions_correlated_in_pairs_widen_the_interval_through_the_coarser_level():
    from drumctl.markov.resampling import blocking_levels

    assert blocking_levels(10) == [10, 5] and blocking_levels(9) == [9]
    assert blocking_levels(20) == [20, 10, 5] and blocking_levels(1) == [1]
    # the same ten blocks, five of a bed that turns and five of one that stays: in pairs
    # (the bed keeps its state for two blocks) the merged blocks differ, alternating they are
    # all alike; resampling single blocks cannot tell the two orders apart
    n = 6
    cycle = np.roll(np.eye(n, dtype=np.int64), 1, axis=0) * 100
    stay = np.eye(n, dtype=np.int64) * 100
    pairs = np.stack([np.stack([cycle, cycle, stay, stay] * 2 + [cycle, stay])] * 10)
    alternating = np.stack([np.stack([cycle, stay] * 5)] * 10)
    kw = dict(n=200, rng=0, extrapolate=())
    assert mk.cdi_estimate(pairs, **kw).halfwidth > 1.2 * mk.cdi_estimate(alternating,
                                                                         **kw).halfwidth


def test_spread_between_particles_and_between_revolutions_adds_up():
    from drumctl.markov.resampling import _quantile

    # counts = base + a group's share + a block's share, the two independent: both sources
    # widen the interval, which is wider than with either alone and (the CDI being nonlinear
    # in the counts) at most as wide as their variances added
    rng = np.random.default_rng(8)
    n, G, B = 6, 10, 10
    base = np.rint(400 * (0.4 * np.eye(n) + 0.6 * np.roll(np.eye(n), 1, axis=0))).astype(int)

    def shares(k):
        return rng.integers(0, 60, size=(k, n, n)) * np.eye(n, dtype=int)[None]

    dg, db = shares(G)[:, None], shares(B)[None, :]
    only_g = base + dg + 0 * db
    only_b = base + 0 * dg + db
    both = base + dg + db
    # standard deviations: the three intervals have their own degrees of freedom
    sd = {}
    for k, U in (("g", only_g), ("b", only_b), ("both", both)):
        e = mk.cdi_estimate(U, n=200, rng=1, extrapolate=())
        sd[k] = e.halfwidth / _quantile(e.level, e.dof)
    assert 1.05 * max(sd["g"], sd["b"]) < sd["both"] <= np.hypot(sd["g"], sd["b"])


def test_the_estimate_reads_as_value_and_halfwidth_and_targets_are_checked_by_hand():
    from drumctl.markov.resampling import (
        CDIEstimate,
        cdi_target_met,
        describe_cdi_target,
        parse_cdi_target,
    )

    e = CDIEstimate(2.0, 1.5, 2.7, 0.95, 2.4, 40, 20, 10, 9.0)
    assert e.halfwidth == pytest.approx(0.6)
    assert e.relative_halfwidth == pytest.approx(0.3)
    assert str(e).startswith("CDI = 2.000 +- 0.600 (95 % interval 1.500 .. 2.700; eq. 19")
    assert CDIEstimate(0.0, 0.0, 0.1, 0.95, 0.0, 40, 20, 10).relative_halfwidth == np.inf
    assert cdi_target_met(0.5, 10.0, "5%") and not cdi_target_met(0.51, 10.0, "5%")
    assert cdi_target_met(0.5, -10.0, "5%")
    assert cdi_target_met(0.3, 1.0, "0.3") and not cdi_target_met(0.31, 1.0, "0.3")
    assert parse_cdi_target(" 5% ") == "5%" and parse_cdi_target(0.25) == "0.25"
    assert describe_cdi_target("5%") == "5% of the CDI"
    assert describe_cdi_target("0.3") == "+- 0.3"
    for bad in ("0", "-1%", "wide", "nan", "inf"):
        with pytest.raises(ValidationError, match=f"cdi target = '{bad}' is not allowed"):
            parse_cdi_target(bad)


def test_a_trajectory_without_a_whole_transition_has_empty_unit_counts():
    cells = np.zeros((3, 5), dtype=np.int64)   # 3 samples, lag 4: no transition
    U = mk.unit_counts(cells, 4, samples_per_revolution=2, n_cells=3, groups=2, blocks=4)
    assert U.shape == (2, 1, 3, 3) and not U.any()
