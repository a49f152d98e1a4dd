"""Surrogates and a target the schedule tests share."""

import numpy as np
import pytest

from drumctl import schedule as sch
from drumctl.surrogate import SpeedScheduledModel
from drumctl.testing import synthetic_surrogate


@pytest.fixture(scope="module")
def model():
    return synthetic_surrogate()


@pytest.fixture(scope="module")
def small_model():
    """A 12-cell drifting rotation-like model at 3 speeds (for the slow MILP engine)."""
    n = 12
    rng = np.random.default_rng(3)
    rpms = np.array([40.0, 120.0, 200.0])
    Ps = []
    for i, _ in enumerate(rpms):
        shift = np.roll(np.eye(n), i + 1, axis=0)  # cells move i+1 places per revolution
        noise = rng.random((n, n))
        P = 0.7 * shift + 0.3 * noise / noise.sum(axis=0)
        Ps.append(P / P.sum(axis=0))
    return SpeedScheduledModel.from_matrices(rpms, np.stack(Ps),
                                             regimes=["rolling", "cascading", "cataracting"])


@pytest.fixture(scope="module")
def cataract(model):
    return sch.regime_target(model, "cataracting")
