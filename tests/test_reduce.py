"""Deviation coordinates, balanced truncation and the python-control view of the surrogate."""

from __future__ import annotations

import numpy as np
import pytest

from drumctl.analysis import stationary_distribution
from drumctl.errors import ValidationError
from drumctl.reduce import (
    balanced_truncation,
    deviation_system,
    frequency_response,
    hinf_on_grid,
    split_marginal,
    sum_zero_basis,
)

from factories import speed_model, transport_P

THETAS = np.linspace(1e-3, np.pi, 1500)


def test_sum_zero_basis():
    V = sum_zero_basis(7)
    np.testing.assert_allclose(V.T @ V, np.eye(6), atol=1e-14)
    np.testing.assert_allclose(V.sum(axis=0), 0.0, atol=1e-14)
    with pytest.raises(ValidationError):
        sum_zero_basis(1)


def test_deviation_system_drops_eigenvalue_one_and_isolated_cells():
    m = speed_model(n=20, pad=4)
    A = m.P(120.0)
    B = m.dP(120.0) @ stationary_distribution(A)
    dev = deviation_system(A, B)
    assert dev.live.sum() == 20 and not dev.live[20:].any()
    assert dev.A.shape == (19, 19)
    lam_full = np.sort_complex(np.linalg.eigvals(A[:20, :20]))
    lam_dev = np.linalg.eigvals(dev.A)
    assert np.abs(lam_dev).max() < 1 - 1e-6
    # the spectrum of the live block minus one eigenvalue 1
    i1 = np.argmin(np.abs(lam_full - 1))
    np.testing.assert_allclose(np.sort_complex(np.delete(lam_full, i1)), np.sort_complex(lam_dev),
                               atol=1e-9)
    # same transfer function as the raw model (away from z = 1)
    G_full = frequency_response(A, B[:, None], np.eye(24), thetas=THETAS[::10])
    G_dev = frequency_response(dev.A, dev.B, dev.C, thetas=THETAS[::10])
    np.testing.assert_allclose(G_dev, G_full, atol=1e-9)
    # coordinates map back and forth
    dS = np.zeros(24)
    dS[:20] = np.random.default_rng(0).normal(size=20)
    dS[:20] -= dS[:20].mean()
    np.testing.assert_allclose(dev.to_cells(dev.from_cells(dS)), dS, atol=1e-14)


def test_deviation_system_rejects_non_conserving_input():
    A = transport_P(10, np.random.default_rng(1))
    with pytest.raises(ValidationError, match="sum to 0"):
        deviation_system(A, np.ones(10))
    with pytest.raises(ValidationError, match="column-stochastic"):
        deviation_system(2 * A, np.zeros(10))


@pytest.mark.parametrize("r", [1, 3, 6, 12])
def test_balanced_truncation_error_within_bound(r):
    m = speed_model(n=40, seed=3)
    A = m.P(100.0)
    C = np.zeros((3, 40))
    C[0, :13] = C[1, 13:26] = C[2, 26:] = 1.0
    dev = deviation_system(A, m.dP(100.0) @ stationary_distribution(A), C)
    red = balanced_truncation(dev.A, dev.B, dev.C, r=r)
    assert red.order == r and red.n_marginal == 0
    assert np.all(np.diff(red.hsv) <= 1e-15)
    err = hinf_on_grid(frequency_response(dev.A, dev.B, dev.C, thetas=THETAS)
                       - frequency_response(red.A, red.B, red.C, thetas=THETAS))
    assert err <= red.error_bound * (1 + 1e-6) + 1e-12
    # the bound is not vacuous: H-inf error is at least the first discarded HSV, and the grid
    # catches most of it for this smooth, well-damped model
    assert err >= 0.5 * red.hsv[r]
    assert np.abs(np.linalg.eigvals(red.A)).max() < 1


def test_balanced_truncation_full_order_is_exact_and_r_checked():
    m = speed_model(n=12, seed=4)
    A = m.P(130.0)
    dev = deviation_system(A, m.dP(130.0) @ stationary_distribution(A))
    hsv = balanced_truncation(dev.A, dev.B, dev.C, r=0).hsv
    n_min = int(np.sum(hsv > 1e-14 * hsv[0]))  # the numerically minimal order
    red = balanced_truncation(dev.A, dev.B, dev.C, r=n_min)
    assert red.error_bound < 1e-12 * hsv[0] * dev.A.shape[0]
    G = frequency_response(dev.A, dev.B, dev.C, thetas=THETAS[::20])
    Gr = frequency_response(red.A, red.B, red.C, thetas=THETAS[::20])
    np.testing.assert_allclose(Gr, G, atol=1e-8)
    with pytest.raises(ValidationError, match="r = 99"):
        balanced_truncation(dev.A, dev.B, dev.C, r=99)
    if n_min < dev.A.shape[0]:
        with pytest.raises(ValidationError, match="minimal order"):
            balanced_truncation(dev.A, dev.B, dev.C, r=dev.A.shape[0])


def test_marginal_modes_kept_exactly():
    # Two closed classes (two separate beds): one eigenvalue 1 survives the sum-zero reduction.
    rng = np.random.default_rng(5)
    A = np.zeros((20, 20))
    A[:10, :10] = transport_P(10, rng)
    A[10:, 10:] = transport_P(10, rng)
    B = rng.normal(size=(20, 1))
    B[:10] -= B[:10].mean()
    B[10:] -= B[10:].mean() - 0.3  # feeds mass from one class to the other in net
    B -= B.mean()
    dev = deviation_system(A, B)
    assert np.sum(np.abs(np.linalg.eigvals(dev.A) - 1) < 1e-9) == 1
    (As, Bs, Cs), (Am, Bm, Cm) = split_marginal(dev.A, dev.B, dev.C)
    assert Am.shape == (1, 1) and np.abs(np.linalg.eigvals(As)).max() < 1
    G = frequency_response(dev.A, dev.B, dev.C, thetas=THETAS[::20])
    np.testing.assert_allclose(frequency_response(As, Bs, Cs, thetas=THETAS[::20])
                               + frequency_response(Am, Bm, Cm, thetas=THETAS[::20]), G,
                               atol=1e-8)
    red = balanced_truncation(dev.A, dev.B, dev.C, r=4)
    assert red.n_marginal == 1 and red.order == 5
    err = hinf_on_grid(G - frequency_response(red.A, red.B, red.C, thetas=THETAS[::20]))
    assert err <= red.error_bound * (1 + 1e-6) + 1e-12


# -- python-control on the surrogate ------------------------------------------------------------
