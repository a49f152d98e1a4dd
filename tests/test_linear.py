"""The surrogate in python-control (drumctl.linear)."""

from __future__ import annotations

import control
import numpy as np
import pytest

from drumctl import linear, regions
from drumctl.errors import ValidationError
from drumctl.reduce import frequency_response, hinf_on_grid
from drumctl.surrogate import SpeedScheduledModel

from factories import speed_model

THETAS = np.linspace(1e-3, np.pi, 1500)


def test_statespace_at_a_centrifuging_speed_uses_the_observed_bed():
    n = 3
    counts = np.zeros((2, n, n))
    counts[0] = [[4, 1, 1], [1, 4, 1], [1, 1, 4]]
    counts[1] = np.diag([10.0, 20.0, 30.0])
    P = counts / counts.sum(axis=1, keepdims=True)
    model = SpeedScheduledModel.from_matrices([100.0, 300.0], P, counts)
    sys_ = linear.statespace(model, 300.0)
    np.testing.assert_allclose(sys_.A, np.eye(n))


def test_statespace_poles_and_shapes():
    m = speed_model(n=15, pad=2)
    sys = linear.statespace(m, 120.0)
    assert sys.dt == 1 and sys.nstates == 17 and sys.ninputs == 1 and sys.noutputs == 17
    np.testing.assert_allclose(np.sort_complex(control.poles(sys)),
                               np.sort_complex(np.linalg.eigvals(m.P(120.0))), atol=1e-10)
    groups = np.zeros((2, 17))
    groups[0, :7] = groups[1, 7:] = 1
    assert linear.statespace(m, 120.0, outputs=groups).noutputs == 2
    with pytest.raises(ValidationError, match="outputs"):
        linear.statespace(m, 120.0, outputs=np.ones((2, 5)))


def test_forced_response_predicts_small_speed_change():
    # The linearisation about S̄(w0) must predict the surrogate's response to a small speed step.
    m = speed_model(n=25, seed=7)
    w0, du, K = 120.0, 2.0, 40
    sbar = m.stationary(w0)
    S = m.simulate(sbar, [w0 + du] * K)
    sys = linear.statespace(m, w0)
    resp = control.forced_response(sys, T=np.arange(K + 1), U=np.full(K + 1, du), X0=0)
    dS_lin = np.asarray(resp.outputs).T  # (K+1, n)
    dS_true = S - sbar
    assert np.abs(dS_true).max() > 5e-4  # the step does move the bed
    np.testing.assert_allclose(dS_lin, dS_true, atol=0.02 * np.abs(dS_true).max())
    # and the deviation-coordinate system gives the same outputs
    dsys = linear.statespace(m, w0, deviation=True)
    resp_d = control.forced_response(dsys, T=np.arange(K + 1), U=np.full(K + 1, du), X0=0)
    np.testing.assert_allclose(np.asarray(resp_d.outputs).T, dS_lin, atol=1e-10)


def test_dlqr_on_deviation_system():
    m = speed_model(n=20, seed=8, pad=3)
    dsys = linear.statespace(m, 100.0, deviation=True)
    assert np.abs(control.poles(dsys)).max() < 1
    Q = np.eye(dsys.nstates)
    Kg, _, E = control.dlqr(dsys, Q, np.eye(1))
    assert Kg.shape == (1, dsys.nstates)
    np.testing.assert_allclose(np.sort_complex(E),
                               np.sort_complex(np.linalg.eigvals(dsys.A - dsys.B @ Kg)),
                               atol=1e-8)
    assert np.abs(E).max() < 1


def test_reduced_model_from_surrogate_within_bound():
    m = speed_model(n=30, seed=9, pad=2)
    C = regions.groups(m, [list(range(10)), list(range(10, 20)), list(range(20, 32))])
    assert C.shape == (3, 32) and C.sum() == 32
    red = linear.reduced(m, 110.0, 4, outputs=C)
    full = linear.statespace(m, 110.0, outputs=C)
    G = frequency_response(full.A, full.B, full.C, thetas=THETAS[::5])
    Gr = frequency_response(red.A, red.B, red.C, thetas=THETAS[::5])
    assert red.order == 4
    assert hinf_on_grid(G - Gr) <= red.error_bound * (1 + 1e-6) + 1e-12
    sys_r = red.statespace()
    assert sys_r.dt == 1 and sys_r.nstates == 4
    assert np.abs(control.poles(sys_r)).max() < 1
