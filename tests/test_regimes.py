"""Regime rules: the paper's table, observed bands and the calibrated classifier."""

from __future__ import annotations

import math

import pytest

from drumctl import schedule as sch
from drumctl.errors import ValidationError
from drumctl.regimes import (
    REGIMES,
    RegimeClassifier,
    check_labels,
    froude,
    observed_bands,
    regime_bands,
)
from drumctl.scene import Scene
from drumctl.testing import synthetic_surrogate


@pytest.fixture(scope="module")
def model():
    return synthetic_surrogate()


def _sweep(model):
    return [(r, c, lab) for r, lab, c in sch.speed_labels(model)]


def test_classifier_calibrates_edges_between_sweep_points(model):
    clf = RegimeClassifier.calibrate(_sweep(model))
    assert clf.labels == ("rolling", "cascading", "cataracting", "centrifuging")
    assert clf.errors == 0
    f = froude([80.0, 120.0], clf.radius)
    assert f[0] < clf.edges[0] < f[1]
    assert clf.edge_uncertainty_rpm[0] == pytest.approx(20.0)
    call = clf.classify(100.0)
    assert call.trusted and call.label in ("rolling", "cascading")
    assert clf.classify(60.0, 3.0).label == "rolling"
    assert not clf.classify(300.0, 0.01).trusted  # outside the calibrated range
    assert not clf.trusted(20.0)


def test_classifier_uses_cdi_near_an_edge():
    sweep = [(40, 2.0, "rolling"), (80, 4.0, "rolling"), (120, 6.0, "cascading"),
             (160, 7.0, "cascading"), (200, 10.0, "cataracting"),
             (240, 0.02, "centrifuging")]
    clf = RegimeClassifier.calibrate(sweep)
    # 215 rpm lies on the cataracting side of the edge, but a collapsed CDI says centrifuging.
    assert clf.classify(215.0).label == "cataracting"
    assert clf.classify(215.0, 0.02).label == "centrifuging"
    assert clf.classify(215.0, 10.0).label == "cataracting"
    odd = clf.classify(100.0, 50.0)
    assert not odd.trusted


def test_classifier_tolerates_a_mislabelled_point():
    sweep = [(40, 2.0, "rolling"), (60, 2.5, "cascading"), (80, 4.0, "rolling"),
             (100, 4.5, "rolling"), (120, 6.0, "cascading"), (160, 7.0, "cascading")]
    clf = RegimeClassifier.calibrate(sweep)
    assert clf.errors == 1
    f = froude([100.0, 120.0], clf.radius)
    assert f[0] < clf.edges[0] < f[1]


@pytest.mark.parametrize("sweep", [[(40, 1.0, "rolling")], [(40, 1.0, "flowing"),
                                   (80, 2.0, "rolling")], [(40, -1.0, "rolling"),
                                                          (80, 2.0, "rolling")], [(1, 2)]])
def test_classifier_rejects_bad_sweeps(sweep):
    with pytest.raises(ValidationError):
        RegimeClassifier.calibrate(sweep)


def test_calibration_refuses_regimes_out_of_speed_order():
    sweep = [(40, 5.0, "rolling"), (80, 6.0, "cataracting"), (120, 7.0, "cascading"),
             (160, 8.0, "rolling")]
    with pytest.raises(ValidationError, match="does not order the regimes"):
        RegimeClassifier.calibrate(sweep)


def test_regime_bands_and_guess():
    bands = regime_bands()
    assert [b[1:] for b in bands] == [(0, 120), (120, 180), (180, 230), (230, math.inf)]
    big = Scene.paper().updated(drum={"diameter": 0.4}, particles={"count": 2000})
    assert regime_bands(big)[1][1] == pytest.approx(60.0)  # 120 rpm / sqrt(4)


def test_observed_bands_split_midway_between_speeds():
    bands = observed_bands([150.0, 40.0, 210.0, 100.0],
                                 ["cascading", "rolling", "centrifuging", "rolling"])
    # rolling runs 40-100 and extends to midway (125) to cascading, which meets
    # centrifuging at 180; the ends extend by half a gap
    assert bands == [("rolling", 10.0, 125.0), ("cascading", 125.0, 180.0),
                     ("centrifuging", 180.0, 240.0)]
    assert observed_bands([40.0, 100.0], ["unknown", "rolling"]) == [
        ("rolling", 70.0, 130.0)]


def test_check_labels():
    assert check_labels(None, 3) == ("unknown",) * 3
    assert check_labels([REGIMES[0], "unknown"], 2) == (REGIMES[0], "unknown")
    with pytest.raises(ValidationError, match="has 1 labels; one per speed \\(2\\)"):
        check_labels([REGIMES[0]], 2)
    with pytest.raises(ValidationError, match="'spinning' is not allowed"):
        check_labels(["spinning", "unknown"], 2)
