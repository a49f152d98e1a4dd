"""Factories of drumctl.testing."""

from __future__ import annotations

import numpy as np
import pytest

from drumctl import schedule as sch
from drumctl.testing import synthetic_surrogate


@pytest.fixture(scope="module")
def model():
    return synthetic_surrogate()


def test_synthetic_model_is_stochastic_and_labelled_in_order(model):
    assert model.n_cells == 88
    assert np.allclose(model.P_stack.sum(axis=1), 1.0)
    labels = [lab for _, lab, _ in sch.speed_labels(model)]
    assert labels == ["rolling", "rolling", "cascading", "cascading", "cataracting",
                      "centrifuging"]
