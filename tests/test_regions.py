"""Tagged regions of the bed (drumctl.regions)."""

from __future__ import annotations

import numpy as np
import pytest

from drumctl import regions
from drumctl.errors import ValidationError
from drumctl.stochastic import tv_distance
from drumctl.surrogate import SpeedScheduledModel

from factories import N, random_surrogate


@pytest.fixture
def model():
    return random_surrogate()


def test_tag_explicit_cells_and_weights(model):
    t = regions.tag(model, [0, 1, 2])
    np.testing.assert_allclose(t[:3], 1 / 3)
    assert t[3:].sum() == 0
    s = model.stationary(100.0)
    t = regions.tag(model, [0, 1, 2], rpm=100.0)
    np.testing.assert_allclose(t[:3], s[:3] / s[:3].sum())
    mask = np.zeros(N, bool)
    mask[[4, 7]] = True
    np.testing.assert_allclose(regions.tag(model, mask), regions.tag(model, [4, 7]))
    with pytest.raises(ValidationError, match="indices"):
        regions.tag(model, [0, N])
    with pytest.raises(ValidationError, match="grid"):
        regions.tag(model, "left-half", rpm=100.0)
    with pytest.raises(ValidationError, match="one of"):
        regions.tag(model, "middle", rpm=100.0)


def test_named_regions_split_the_bed():
    cells = pytest.importorskip("drumctl.cells")
    grid = cells.CellGrid.paper(0.1)
    n = grid.n_cells
    rng = np.random.default_rng(2)
    xy = np.asarray(grid.centres)[:, :2]
    # a bed in the lower half of the drum that stirs among its own cells
    bed = xy[:, 1] < 0
    P = np.eye(n)
    P[np.ix_(bed, bed)] = rng.dirichlet(np.ones(bed.sum()), size=bed.sum()).T
    m = SpeedScheduledModel.from_matrices([50.0, 60.0], np.stack([P, P]), grid=grid)
    s = m.stationary(55.0)
    halves = [regions.region(m, r, rpm=55.0) for r in ("left-half", "right-half")]
    assert not (halves[0] & halves[1]).any() and (halves[0] | halves[1]).all()
    cx = s @ xy[:, 0]
    assert np.all(xy[halves[0], 0] < cx)
    t = regions.tag(m, "left-half", rpm=55.0)
    assert t[~halves[0]].sum() == 0 and abs(t.sum() - 1) < 1e-12
    top, bottom = regions.region(m, "top", rpm=55.0), regions.region(m, "bottom", rpm=55.0)
    assert not (top & bottom).any() and (s[top].sum() > 0) and (s[bottom].sum() > 0)


def test_tagged_subset_spreads_to_stationary(model):
    t0 = regions.tag(model, [0, 1], rpm=150.0)
    S = model.simulate(t0, [150.0] * 60)
    d = tv_distance(S, np.broadcast_to(model.stationary(150.0), S.shape))
    assert d[0] > 0.3 and d[-1] < 1e-6


def test_tag_with_several_closed_classes_needs_a_start():
    # two separate beds: the steady bed is only defined from a start distribution
    P = np.zeros((4, 4))
    P[:2, :2] = [[0.5, 0.5], [0.5, 0.5]]
    P[2:, 2:] = [[0.2, 0.6], [0.8, 0.4]]
    m = SpeedScheduledModel.from_matrices([10.0, 20.0], np.stack([P, P]))
    with pytest.raises(ValidationError, match="closed classes"):
        regions.tag(m, [0, 2], rpm=15.0)
    t = regions.tag(m, [0, 2], rpm=15.0, S0=[1.0, 0, 0, 0])
    np.testing.assert_allclose(t, [1.0, 0, 0, 0])
