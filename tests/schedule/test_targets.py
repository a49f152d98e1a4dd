"""Schedule targets (drumctl.schedule.targets)."""

from __future__ import annotations

import numpy as np
import pytest

from drumctl import schedule as sch
from drumctl.errors import ValidationError
from drumctl.regimes import RegimeClassifier
from drumctl.testing import synthetic_surrogate


def test_regime_target_uses_identified_stationary_bed(model, cataract):
    assert cataract.rpm == 200.0
    assert np.allclose(cataract.state, model.stationary(200.0))
    assert cataract.cdi_band[0] <= cataract.cdi_band[1]
    tgt = sch.regime_target(model, "rolling")
    assert tgt.rpm in (40.0, 80.0) and tgt.rpm_band == (40.0, 80.0)


@pytest.mark.parametrize("bad", [np.ones(5) / 5, -np.ones(88) / 88, np.full(88, 0.5),
                                 np.full((88, 2), 1 / 88), [np.nan] * 88])
def test_bad_distribution_targets_raise_validation_error(model, bad):
    with pytest.raises(ValidationError, match="target"):
        sch.distribution_target(model, bad)


def test_unknown_or_unidentified_regime_raises(model):
    with pytest.raises(ValidationError, match="one of rolling"):
        sch.regime_target(model, "avalanching")
    with pytest.raises(ValidationError, match="no identified speed"):
        sch.regime_target(synthetic_surrogate(rpms=(40.0, 80.0)), "cataracting")
    with pytest.raises(ValidationError, match="tolerance"):
        sch.regime_target(model, "rolling", tolerance=1.5)


def test_regime_target_with_a_classifier(model):
    clf = RegimeClassifier.calibrate([(r, c, lab) for r, lab, c in sch.speed_labels(model)])
    tgt = sch.regime_target(model, "cascading", classifier=clf)
    assert tgt.rpm_band == (120.0, 160.0)
    p = sch.make_problem(model, tgt, from_rpm=40.0, horizon=15, max_ramp=30.0)
    r = sch.solve_scp(p)
    assert r.reached
    assert clf.classify(r.rpm[r.held_from - 1]).label == "cascading"
