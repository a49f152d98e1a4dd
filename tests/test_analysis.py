"""Eigen modes, CDI, SVD of P - I, stationary distribution, propagation: closed forms, invariants
and numerical stress (near-defective and near-permutation matrices)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import linear_sum_assignment

from drumctl import analysis as an
from drumctl.errors import ValidationError
from drumctl.markov import estimate_from_counts


def cycle(n):
    """Cyclic permutation: cell i -> i + 1 (mod n), column-stochastic."""
    return np.roll(np.eye(n), 1, axis=0)


def cycle_cdi(n):
    return sum(abs(2 * math.pi * k / n) for k in range(-((n - 1) // 2), n // 2 + 1))


@st.composite
def stochastic(draw, n_min=2, n_max=12):
    n = draw(st.integers(n_min, n_max))
    A = draw(arrays(np.float64, (n, n), elements=st.floats(0.0, 1.0)))
    sparsity = draw(arrays(np.bool_, (n, n)))
    A = A * sparsity + np.eye(n) * 1e-3  # keep every column non-empty
    return A / A.sum(axis=0)


# ---------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("n", [2, 3, 5, 8, 13, 88])
def test_cyclic_permutation_modes_and_cdi(n):
    r, om = an.modes(cycle(n))
    assert np.allclose(r, 1.0)
    expect = np.sort(np.abs(np.angle(np.exp(2j * np.pi * np.arange(n) / n))))
    assert np.allclose(np.sort(np.abs(om)), expect, atol=1e-9)
    assert an.cdi(cycle(n)) == pytest.approx(cycle_cdi(n), rel=1e-10)


def test_identity_and_two_cell_flip():
    assert an.cdi(np.eye(6)) == 0.0
    flip = np.array([[0.0, 1.0], [1.0, 0.0]])
    assert an.cdi(flip) == pytest.approx(math.pi, rel=1e-14)
    r, om = an.modes(flip)
    assert r.tolist() == [1.0, 1.0] and om.tolist() == [0.0, math.pi]
    s, U = an.spatial_modes(flip)
    assert s == pytest.approx([2.0, 0.0], abs=1e-14)
    # u1 = (1, -1)/sqrt(2) with the first of the tied largest entries positive
    assert U[:, 0] == pytest.approx([1 / math.sqrt(2), -1 / math.sqrt(2)])


def test_modes_are_sorted_and_vectors_are_eigenvectors():
    rng = np.random.default_rng(0)
    A = rng.random((9, 9))
    P = A / A.sum(axis=0)
    r, om, V = an.modes(P, vectors=True)
    assert np.all(np.diff(np.round(r, 12)) <= 0)
    lam = r * np.exp(1j * om)
    assert np.allclose(P @ V, V * lam[None, :], atol=1e-10)
    assert r[0] == pytest.approx(1.0) and om[0] == 0.0
    m = an.eigen_modes(P)
    assert np.allclose(m.r, r) and np.all(m.condition >= 1 - 1e-12)
    # conjugate pairs: positive frequency first
    for k in np.flatnonzero(np.abs(om[:-1] + om[1:]) < 1e-12):
        if om[k] != 0:
            assert om[k] > 0


# ---------------------------------------------------------------------- invariants
@settings(max_examples=40, deadline=None)
@given(stochastic(), st.randoms(use_true_random=False))
def test_relabelling_cells_changes_neither_cdi_nor_singular_values(P, rnd):
    n = P.shape[0]
    perm = list(range(n))
    rnd.shuffle(perm)
    Q = np.eye(n)[perm]
    PQ = Q @ P @ Q.T
    # PQ has the eigenvalues of P, up to roundoff that a near-defective cluster (columns nearly
    # alike) magnifies to its size-th root; r |omega| is (1 + pi)-Lipschitz in an eigenvalue
    lam, mu = np.linalg.eigvals(P), np.linalg.eigvals(PQ)
    rows, cols = linear_sum_assignment(np.abs(lam[:, None] - mu[None, :]))
    moved = np.abs(lam[rows] - mu[cols]).sum()
    assert abs(an.cdi(PQ) - an.cdi(P)) <= 1e-12 + (1 + math.pi) * moved
    assert np.allclose(an.spatial_modes(PQ)[0], an.spatial_modes(P)[0], atol=1e-10)
    # u1 moves with the cells (up to its sign where sigma1 is simple)
    s, U = an.spatial_modes(P)
    if n > 1 and s[0] - s[1] > 1e-6:
        u_perm = an.spatial_modes(PQ)[1][:, 0]
        assert np.allclose(np.abs(u_perm), np.abs(Q @ U[:, 0]), atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(stochastic(), st.integers(0, 10**6))
def test_powers_and_propagation_stay_stochastic(P, k):
    Pk = an.matrix_power(P, k)
    assert np.all(Pk >= 0) and np.allclose(Pk.sum(axis=0), 1.0, atol=1e-12)
    S0 = np.full(P.shape[0], 1.0 / P.shape[0])
    S = an.propagate(P, S0, k)
    assert np.all(S >= 0) and abs(S.sum() - 1.0) < 1e-12


@settings(max_examples=40, deadline=None)
@given(arrays(np.int64, st.tuples(st.integers(1, 10), st.integers(1, 10)).map(
    lambda t: (t[0], t[0])), elements=st.integers(0, 1000)))
def test_estimation_from_any_counts_is_stochastic(C):
    m = estimate_from_counts(C, lag=1, samples_per_revolution=1)
    assert np.all(m.P >= 0) and np.allclose(m.P.sum(axis=0), 1.0)
    empty = C.sum(axis=0) == 0
    assert np.all(np.diag(m.P)[empty] == 1.0)


# ---------------------------------------------------------------------- numerical stress
def near_defective(a=0.7, eps=0.0):
    """0 -> 1 -> 2 with equal holding a: eigenvalue a is double with one eigenvector (a Jordan
    block); eps splits it."""
    return np.array([[a, 0.0, 0.0],
                     [1 - a, a + eps, 0.0],
                     [0.0, 1 - a - eps, 1.0]])


def test_near_defective_matrix_gives_finite_sorted_modes_and_continuous_cdi():
    P = near_defective()
    m = an.eigen_modes(P)
    assert np.all(np.isfinite(m.values)) and np.all(np.diff(m.r) <= 1e-12)
    # the defective pair is ill conditioned; the report says so
    assert m.condition.max() > 1e6
    base = an.cdi(P)
    rng = np.random.default_rng(1)
    for _ in range(20):
        E = rng.normal(size=P.shape)
        E -= E.mean(axis=0)  # keep columns summing to 1
        Pp = P + 1e-9 * E * (P > 0)
        Pp /= Pp.sum(axis=0)
        r, om = an.modes(Pp)
        assert np.all(np.isfinite(r)) and np.all(np.isfinite(om))
        # eigenvalues of a 2x2 Jordan block move like sqrt(eps) ~ 3e-5; the CDI follows
        assert abs(an.cdi(Pp) - base) < 1e-3


def test_near_permutation_matrix_cdi_is_continuous_and_well_conditioned():
    n = 30
    P = cycle(n)
    rng = np.random.default_rng(2)
    for eps in (1e-9, 1e-12):
        M = rng.random((n, n))
        Pp = (1 - eps) * P + eps * M / M.sum(axis=0)
        m = an.eigen_modes(Pp)
        assert np.all(np.isfinite(m.values))
        assert m.condition.max() < 10  # a permutation is normal: condition 1
        assert abs(an.cdi(Pp) - cycle_cdi(n)) < 1e-6
    # centrifuging bed: nearly the identity, CDI near 0
    E = 1e-9 * rng.random((n, n))
    Pi = np.eye(n) + E
    Pi /= Pi.sum(axis=0)
    assert an.cdi(Pi) < 1e-6


def test_cdi_many_matches_cdi():
    rng = np.random.default_rng(3)
    A = rng.random((5, 7, 7))
    Ps = A / A.sum(axis=1, keepdims=True)
    assert np.allclose(an.cdi_many(Ps), [an.cdi(p) for p in Ps])


# ---------------------------------------------------------------------- spatial modes
def test_spatial_modes_reconstruct_and_follow_the_sign_convention():
    rng = np.random.default_rng(4)
    A = rng.random((8, 8)) ** 3
    P = A / A.sum(axis=0)
    s, U, X = an.spatial_modes(P, right=True)
    assert np.allclose(U @ np.diag(s) @ X.T, P - np.eye(8))
    assert np.all(np.diff(s) <= 0)
    for j in range(8):
        i = np.argmax(np.abs(U[:, j]))
        assert U[i, j] > 0
    # columns of P - I sum to 0, so u_i (sigma_i > 0) sums to 0: moves in = moves out
    assert np.allclose(U[:, s > 1e-12].sum(axis=0), 0.0, atol=1e-10)
    assert np.array_equal(an.u1(P), U[:, 0])


# ---------------------------------------------------------------------- stationary distribution
def birth_death(n, up, down):
    """Reflecting birth-death chain with detailed-balance solution pi_i ~ (up/down)^i."""
    P = np.zeros((n, n))
    for i in range(n):
        if i + 1 < n:
            P[i + 1, i] = up
        if i > 0:
            P[i - 1, i] = down
        P[i, i] = 1 - P[:, i].sum()
    w = (up / down) ** np.arange(n)
    return P, w / w.sum()


def test_stationary_distribution_random_and_nearly_decoupled():
    rng = np.random.default_rng(5)
    A = rng.random((10, 10))
    P = A / A.sum(axis=0)
    pi = an.stationary_distribution(P)
    assert np.allclose(P @ pi, pi, atol=1e-14) and pi.sum() == pytest.approx(1.0)
    # couplings of 1e-15: GTH keeps full relative accuracy (eigen-solvers do not)
    P, expect = birth_death(6, 1e-15, 3e-15)
    pi = an.stationary_distribution(P)
    assert np.allclose(pi, expect, rtol=1e-10, atol=0)
    # two blocks joined by 1e-13 (a drum whose halves barely exchange)
    B = np.full((4, 4), 0.25)
    P = np.block([[B, np.zeros((4, 4))], [np.zeros((4, 4)), B]])
    P[4, 0] = P[0, 4] = 1e-13
    P[0, 0] -= 1e-13
    P[4, 4] -= 1e-13
    pi = an.stationary_distribution(P)
    assert np.allclose(pi, 1 / 8, rtol=1e-9)


def test_stationary_distribution_with_several_closed_classes():
    # unvisited (isolated) cells are ignored
    P = np.eye(5)
    P[:2, :2] = [[0.5, 0.3], [0.5, 0.7]]
    pi = an.stationary_distribution(P)
    assert np.allclose(pi, [0.375, 0.625, 0, 0, 0])
    assert an.isolated_states(P).tolist() == [False, False, True, True, True]
    # state 0 transient, splitting into two closed classes {1} and {2, 3}
    P = np.array([[0.2, 0.0, 0.0, 0.0],
                  [0.2, 1.0, 0.0, 0.0],
                  [0.6, 0.0, 0.5, 0.5],
                  [0.0, 0.0, 0.5, 0.5]])
    with pytest.raises(ValidationError, match="2 closed classes"):
        an.stationary_distribution(P)
    S0 = np.array([1.0, 0.0, 0.0, 0.0])
    pi = an.stationary_distribution(P, S0=S0)
    assert np.allclose(pi, [0.0, 0.25, 0.375, 0.375])
    assert np.allclose(an.propagate(P, S0, 10**6), pi, atol=1e-12)


# ---------------------------------------------------------------------- propagation, mixing
def test_propagate_a_million_steps():
    rng = np.random.default_rng(6)
    A = rng.random((88, 88)) ** 6
    P = A / A.sum(axis=0)
    S0 = np.zeros(88)
    S0[3] = 1.0
    S = an.propagate(P, S0, 10**6)
    assert np.all(S >= 0) and S.sum() == pytest.approx(1.0, abs=1e-14)
    assert np.allclose(S, an.stationary_distribution(P), atol=1e-12)
    # a cycle stays a permutation: exact position after 10**6 steps
    S = an.propagate(cycle(7), np.eye(7)[0], 10**6)
    assert np.array_equal(S, np.eye(7)[10**6 % 7])
    # several columns at once, and mass is kept
    S = an.propagate(P, 2.0 * np.eye(88)[:, :3], 5)
    assert np.allclose(S.sum(axis=0), 2.0)
    with pytest.raises(ValidationError, match="S0"):
        an.propagate(P, -S0, 1)


def test_slem_and_mixing_time_two_state_closed_form():
    p, q = 0.3, 0.1
    P = np.array([[1 - p, q], [p, 1 - q]])
    lam = abs(1 - p - q)
    assert an.slem(P) == pytest.approx(lam)
    assert an.mixing_time(P, 0.01) == pytest.approx(math.log(100) / -math.log(lam))
    # TV distance from start e_j after k steps: max(p, q)/(p + q) * lam^k (here p > q: start 1)
    tv = [max(p, q) / (p + q) * lam**k for k in range(60)]
    assert an.mixing_time(P, 0.01, method="tv") == next(k for k, d in enumerate(tv) if d <= 0.01)
    assert an.mixing_time(cycle(4)) == math.inf
    # isolated (unvisited) cells do not make the chain look unmixable
    big = np.eye(5)
    big[:2, :2] = P
    assert an.slem(big) == pytest.approx(lam)


def test_bad_matrices_are_refused():
    with pytest.raises(ValidationError, match="column-stochastic"):
        an.cdi(np.array([[0.5, 0.5], [0.6, 0.5]]).T)
    with pytest.raises(ValidationError, match="square"):
        an.modes(np.ones((2, 3)) / 2)
    with pytest.raises(ValidationError, match="non-finite"):
        an.spatial_modes(np.array([[np.nan, 0], [1, 1]]))


# ---------------------------------------------------------------------- connected sets
def test_connected_stationary_leaves_out_a_trap_and_picks_the_heaviest_set():
    # 0 -> 1 -> 2 -> 0 is the bed; particles seen entering cell 3 never left it (a trap), and
    # cells 4 and 5 swap with each other, a second closed set.
    C = np.zeros((6, 6))
    C[1, 0], C[3, 0] = 4, 1
    C[2, 1] = 5
    C[0, 2] = 5
    C[5, 4] = C[4, 5] = 3
    P = estimate_from_counts(C, lag=1, samples_per_revolution=1).P
    assert P[3, 3] == 1.0  # the self-loop that would swallow the bed
    np.testing.assert_allclose(an.connected_stationary(P, C), [1 / 3] * 3 + [0.0] * 3)
    heavy_pair = [0.1, 0.1, 0.1, 0.0, 0.4, 0.3]
    np.testing.assert_allclose(an.connected_stationary(P, C, heavy_pair),
                               [0.0] * 4 + [0.5, 0.5])
    np.testing.assert_array_equal(an.largest_connected_set(C), [0, 1, 2])


# ---------------------------------------------------------------------- closed forms, |lambda| < 1
@pytest.mark.parametrize("n, p", [(3, 0.4), (6, 0.25), (11, 0.7)])
def test_cdi_of_a_damped_cycle(n, p):
    """P = (1 - p) C + p J/n (C the n-cycle, J all ones) is circulant: its eigenvalues are 1
    and (1 - p) exp(2 pi i k / n), k = 1 .. n-1, so CDI = (1 - p) * CDI(cycle)."""
    P = (1 - p) * cycle(n) + p / n
    r, om = an.modes(P)
    assert r[0] == pytest.approx(1.0) and np.allclose(r[1:], 1 - p)
    assert an.cdi(P) == pytest.approx((1 - p) * cycle_cdi(n), rel=1e-10)
    # r_min keeps the modes with r > r_min only: all of them below 1 - p, none above
    assert an.cdi(P, r_min=0.5 * (1 - p)) == pytest.approx((1 - p) * cycle_cdi(n), rel=1e-10)
    assert an.cdi(P, r_min=0.5 * (2 - p)) == pytest.approx(0.0, abs=1e-12)
    assert an.cdi_many(np.stack([P, cycle(n)])) == pytest.approx(
        [(1 - p) * cycle_cdi(n), cycle_cdi(n)], rel=1e-10)


def test_cdi_of_a_three_cell_circulant_by_hand():
    """P = a I + b C + c C^2 on 3 cells: lambda_1 = a + b w + c w^2, w = exp(2 pi i / 3), i.e.
    Re = a - (b + c)/2, Im = (b - c) sqrt(3)/2; lambda_2 is its conjugate."""
    a, b, c = 0.2, 0.5, 0.3
    P = a * np.eye(3) + b * cycle(3) + c * cycle(3) @ cycle(3)
    re, im = a - (b + c) / 2, (b - c) * math.sqrt(3) / 2
    r1, om1 = math.hypot(re, im), math.atan2(im, re)
    r, om = an.modes(P)
    assert r == pytest.approx([1.0, r1, r1]) and om == pytest.approx([0.0, om1, -om1])
    assert an.cdi(P) == pytest.approx(2 * r1 * abs(om1), rel=1e-12)


# ---------------------------------------------------------------------- absorption, mixing
def test_long_run_limit_with_several_transient_states_by_hand():
    """Transient 0 and 1, absorbing 2 and 3. With h_i the probability of ending in 2 from i:
    h0 = 0.4 + 0.1 h0 + 0.5 h1 and h1 = 0.3 h0 + 0.2 h1, so h1 = 3/8 h0, h0 = 32/57,
    h1 = 12/57."""
    P = np.array([[0.1, 0.3, 0.0, 0.0],
                  [0.5, 0.2, 0.0, 0.0],
                  [0.4, 0.0, 1.0, 0.0],
                  [0.0, 0.5, 0.0, 1.0]])
    assert an.stationary_distribution(P, S0=[1, 0, 0, 0]) == pytest.approx(
        [0, 0, 32 / 57, 25 / 57], abs=1e-14)
    assert an.stationary_distribution(P, S0=[0, 1, 0, 0]) == pytest.approx(
        [0, 0, 12 / 57, 45 / 57], abs=1e-14)
    mix = an.stationary_distribution(P, S0=[0.5, 0.5, 0, 0])
    assert mix == pytest.approx([0, 0, 22 / 57, 35 / 57], abs=1e-14)


def test_long_run_limit_agrees_with_simulated_walkers():
    """Three transient states feeding a closed pair {3, 4} and an absorbing 5: the long-run
    distribution from S0 against 40000 simulated walkers. A share q estimated from N walkers
    has standard error sqrt(q (1 - q) / N) <= 0.0025; 5 standard errors leave a false alarm
    of about 1e-6."""
    P = np.array([[0.2, 0.1, 0.4, 0.0, 0.0, 0.0],
                  [0.5, 0.1, 0.0, 0.0, 0.0, 0.0],
                  [0.0, 0.6, 0.1, 0.0, 0.0, 0.0],
                  [0.3, 0.0, 0.2, 0.5, 0.7, 0.0],
                  [0.0, 0.0, 0.0, 0.5, 0.3, 0.0],
                  [0.0, 0.2, 0.3, 0.0, 0.0, 1.0]])
    S0 = np.array([0.2, 0.5, 0.3, 0.0, 0.0, 0.0])
    pi = an.stationary_distribution(P, S0=S0)
    rng = np.random.default_rng(21)
    N = 40_000
    x = rng.choice(6, size=N, p=S0)
    cum = np.cumsum(P, axis=0)
    moving = np.flatnonzero(x < 3)
    while moving.size:  # walk until every walker has left the transient states
        u = rng.random(moving.size)
        x[moving] = np.minimum((u[None, :] > cum[:, x[moving]]).sum(axis=0), 5)
        moving = moving[x[moving] < 3]
    into_pair = np.mean(x < 5)
    se = math.sqrt(into_pair * (1 - into_pair) / N)
    assert pi[3] + pi[4] == pytest.approx(into_pair, abs=5 * se)
    # inside the pair {3, 4} the chain settles to its own stationary split 7/12, 5/12
    assert pi[3:5] == pytest.approx(into_pair * np.array([7 / 12, 5 / 12]), abs=5 * se)
    assert pi[:3] == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("q", [[1 / 3, 1 / 3, 1 / 3], [0.5, 0.3, 0.2]])
def test_a_chain_that_forgets_its_start_in_one_step(q):
    """P = q 1^T sends every cell to q in one step: slem = 0 and P^1 e_j = q exactly, while
    P^0 e_j = e_j is not q, so both mixing times are exactly one step."""
    P = np.tile(np.array(q)[:, None], (1, 3))
    assert an.slem(P) == pytest.approx(0.0, abs=1e-12)
    assert an.mixing_time(P, 0.01) == 1.0
    assert an.mixing_time(P, 0.01, method="tv") == 1.0


def test_mixing_time_is_infinite_without_a_unique_limit_or_within_k_max():
    two = np.kron(np.eye(2), np.full((2, 2), 0.5))  # two closed classes of two cells
    assert an.mixing_time(two) == math.inf
    assert an.mixing_time(two, method="tv") == math.inf
    # TV from the worse start of a two-state chain p = q = 0.01: 0.5 * 0.98^k > 1e-3 for k = 5
    slow = np.array([[0.99, 0.01], [0.01, 0.99]])
    assert an.mixing_time(slow, 1e-3, method="tv", k_max=5) == math.inf
    assert an.mixing_time(slow, 0.4, method="tv") == 12  # 0.5 * 0.98^k <= 0.4 from k = 12


def test_identity_has_no_unique_stationary_distribution():
    assert an.stationary_distribution(np.eye(1)) == pytest.approx([1.0])
    with pytest.raises(ValidationError, match="3 isolated states"):
        an.stationary_distribution(np.eye(3))
    assert an.slem(np.eye(3)) == 0.0  # no visited cell: nothing to forget


def test_a_zero_eigenvalue_has_frequency_zero():
    # every cell empties into cell 0: eigenvalues exactly 1 and 0; only a negative real
    # eigenvalue is reported at omega = pi
    r, om = an.modes(np.array([[1.0, 1.0], [0.0, 0.0]]))
    assert r.tolist() == [1.0, 0.0] and om.tolist() == [0.0, 0.0]


def test_singular_values_of_the_flip():
    flip = np.array([[0.0, 1.0], [1.0, 0.0]])
    assert an.singular_values(flip) == pytest.approx([2.0, 0.0], abs=1e-14)


@pytest.mark.parametrize("call, match", [
    (lambda: an.cdi(np.array([[1.0 + 0j]])), "real matrix"),
    (lambda: an.cdi(np.full(3, 1 / 3)), "square"),
    (lambda: an.cdi_many(np.eye(2)), r"\(m, n, n\)"),
    (lambda: an.cdi_many(np.full((1, 2, 2), np.nan)), "NaN"),
    (lambda: an.mixing_time(np.eye(2), 1.5), "tol = 1.5"),
    (lambda: an.mixing_time(np.eye(2), method="fast"), "method = 'fast'"),
    (lambda: an.check_distribution([0.0, 0.0], 2), "sums to 0"),
    (lambda: an.check_distribution([0.5, 0.6], 2), "sums to 1.1"),
    # several columns: the message quotes the column furthest from 1
    (lambda: an.check_distribution([[0.5, 0.2], [0.5, 0.3]], 2), "sums to 0.5;"),
    (lambda: an.matrix_power(np.eye(2), -1), "k = -1"),
    (lambda: an.matrix_power(np.eye(2), True), "k = True"),
])
def test_bad_arguments_are_named(call, match):
    with pytest.raises(ValidationError, match=match):
        call()


def test_right_singular_vectors_follow_the_sign_fix_of_the_left_ones():
    # LAPACK returns each singular pair with an arbitrary sign; the sign fix of U flips some
    # columns, and X must be flipped with them: P - I = U diag(sigma) X^T for every matrix
    rng = np.random.default_rng(7)
    for _ in range(10):
        A = rng.random((6, 6)) ** 2
        P = A / A.sum(axis=0)
        s, U, X = an.spatial_modes(P, right=True)
        assert np.allclose(U @ np.diag(s) @ X.T, P - np.eye(6), atol=1e-12)


def test_stationary_of_a_deterministic_cycle_and_starts_inside_closed_classes():
    # a 3-cycle moves every particle deterministically: the uniform distribution is stationary
    assert an.stationary_distribution(cycle(3)) == pytest.approx([1 / 3] * 3, abs=1e-15)
    # the chain of test_long_run_limit_with_several_transient_states_by_hand: half the start
    # already in the absorbing cell 2 stays there; S0 need not be normalised (counts)
    P = np.array([[0.1, 0.3, 0.0, 0.0],
                  [0.5, 0.2, 0.0, 0.0],
                  [0.4, 0.0, 1.0, 0.0],
                  [0.0, 0.5, 0.0, 1.0]])
    expect = [0.0, 0.0, (32 / 57 + 1) / 2, 25 / 114]
    assert an.stationary_distribution(P, S0=[1, 0, 1, 0]) == pytest.approx(expect, abs=1e-14)
    assert an.stationary_distribution(P, S0=[2, 0, 0, 0]) == pytest.approx(
        [0, 0, 32 / 57, 25 / 57], abs=1e-14)


def test_tv_mixing_time_at_its_exact_threshold_and_at_k_max():
    # p = q = 1/4: lambda = 1/2 and TV from either start is 0.5 * 0.5^k, exact in binary
    P = np.array([[0.75, 0.25], [0.25, 0.75]])
    assert an.mixing_time(P, 0.5**4, method="tv") == 3  # TV(3) = 2^-4 = tol: reached
    assert an.mixing_time(P, 0.5**4, method="tv", k_max=3) == 3  # reached at k_max itself
    assert an.mixing_time(P, 0.5**4, method="tv", k_max=2) == math.inf


def test_sign_fix_of_unit_columns():
    # singular vectors of isolated cells are unit vectors; the largest entry is made positive
    U = np.array([[-1.0, 0.0], [0.0, -0.6]])
    assert an._fix_signs(U).tolist() == [[1.0, 0.0], [0.0, 0.6]]


def test_non_square_inputs_are_refused_by_name():
    for call in (lambda A: an.cdi(A), lambda A: an.largest_connected_set(A),
                 lambda A: an.singular_values(A)):
        for bad in (np.ones((2, 3)) / 2, np.ones(3)):
            with pytest.raises(ValidationError, match="shape"):
                call(bad)


def test_the_identity_on_two_cells_has_no_unique_stationary_distribution():
    with pytest.raises(ValidationError, match="2 isolated states and nothing else"):
        an.stationary_distribution(np.eye(2))
    np.testing.assert_array_equal(an.stationary_distribution(np.eye(1)), [1.0])


def test_mixing_time_default_tolerance_is_one_percent_and_zero_is_refused():
    # slem 0.5: ln(100) / ln(2) steps for the default 1 %
    P = np.array([[0.75, 0.25], [0.25, 0.75]])
    assert an.mixing_time(P) == pytest.approx(math.log(100.0) / math.log(2.0), rel=1e-12)
    for bad in (0.0, 1.0, -0.1):
        with pytest.raises(ValidationError, match=f"tol = {bad!r}"):
            an.mixing_time(P, tol=bad)


@pytest.mark.parametrize("m", [1, 3, 12])
def test_propagating_many_distributions_through_an_output_matrix_by_hand(m):
    # with more distributions than states + outputs (m = 12 > 4 + 2) the products of the
    # schedule's matrices are formed once; every path must give C P(k-1)...P(0) S0
    rng = np.random.default_rng(m)
    mats = np.stack([rng.dirichlet(np.ones(4), size=4).T for _ in range(2)])
    index = np.array([0, 1, 1, 0, 1])
    S0 = rng.dirichlet(np.ones(4), size=m).T
    C = rng.normal(size=(2, 4))
    want = [C @ S0]
    S = S0.copy()
    for k in index:
        S = mats[k] @ S
        want.append(C @ S)
    got = an.propagate_schedule(mats, index, S0, C)
    np.testing.assert_allclose(got, np.stack(want), rtol=1e-12, atol=1e-14)
    one = an.propagate_schedule(mats, index, S0[:, 0], C)
    np.testing.assert_allclose(one, np.stack(want)[:, :, 0], rtol=1e-12, atol=1e-14)


def test_speed_analysis_is_the_analysis_of_each_matrix():
    rng = np.random.default_rng(21)
    Ps = np.stack([rng.dirichlet(np.ones(5), size=5).T for _ in range(3)])
    a = an.speed_analysis([10.0, 20.0, 30.0], Ps, method="linear")
    for q, P in enumerate(Ps):
        sig, U = an.spatial_modes(P)
        assert a.sigma1[q] == pytest.approx(np.linalg.svd(P - np.eye(5), compute_uv=False)[0])
        np.testing.assert_allclose(a.u1[q], U[:, 0])
        assert a.cdi[q] == pytest.approx(an.cdi(P))
        np.testing.assert_allclose(a.r[q], np.sort(np.abs(np.linalg.eigvals(P)))[::-1],
                                   atol=1e-12)
    assert a.method == "linear" and a.rpm.tolist() == [10.0, 20.0, 30.0]
    for bad in (Ps[:2], Ps[0]):
        with pytest.raises(ValidationError, match=r"\(3, n, n\) is required"):
            an.speed_analysis([10.0, 20.0, 30.0], bad)
