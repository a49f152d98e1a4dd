"""Schedule targets (drumctl.schedule.targets)."""

from __future__ import annotations

import numpy as np
import pytest

from drumctl import schedule as sch
from drumctl.errors import ValidationError
from drumctl.regimes import RegimeClassifier
from drumctl.testing import synthetic_surrogate


def test_regime_target_and_start_are_the_beds_observed_not_the_long_run_limit():
    from drumctl.surrogate import SpeedScheduledModel

    # a centrifuging-like speed: cell 0 (the ring) keeps its particles but for a few that slip
    # into cells 1 and 2, which hold theirs; the long-run limit empties the ring
    ring = np.array([[90.0, 0.0, 0.0], [5.0, 50.0, 0.0], [5.0, 0.0, 50.0]])
    flow = np.array([[10.0, 10.0, 10.0], [10.0, 10.0, 10.0], [10.0, 10.0, 10.0]])
    model = SpeedScheduledModel.from_counts([100.0, 200.0], np.stack([flow, ring]),
                                            regimes=["cataracting", "centrifuging"])
    observed = np.array([100.0, 50.0, 50.0]) / 200.0  # particles counted out of each cell
    np.testing.assert_allclose(model.stationary(200.0), [0.0, 0.5, 0.5], atol=1e-9)
    target = sch.regime_target(model, "centrifuging")
    np.testing.assert_allclose(target.state, observed)
    assert "the bed observed at 200 rpm" in target.description
    problem = sch.make_problem(model, sch.regime_target(model, "cataracting"), from_rpm=200.0,
                               horizon=3)
    np.testing.assert_allclose(problem.X0[:, 0], observed)
    # a model without counts has only its stationary distribution to go by
    mix = np.array([[0.5, 0.25, 0.25], [0.25, 0.5, 0.25], [0.25, 0.25, 0.5]])
    plain = SpeedScheduledModel.from_matrices([100.0, 200.0], np.stack([mix, mix]))
    np.testing.assert_allclose(sch.steady_bed(plain, 200.0), [1 / 3, 1 / 3, 1 / 3])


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


def _labelled(rpms, labels):
    from drumctl.surrogate import SpeedScheduledModel

    n = 4
    P = np.full((len(rpms), n, n), 1.0 / n)
    return SpeedScheduledModel.from_matrices(rpms, P, regimes=labels)


def test_speeds_avoiding_a_regime_stop_where_its_label_starts():
    from drumctl.errors import ScheduleInfeasibleError

    model = _labelled([40.0, 100.0, 150.0, 210.0, 260.0],
                      ["rolling", "cataracting", "cataracting", "centrifuging", "centrifuging"])
    # a speed has the label of its nearest identified speed, the lower one on a tie
    assert sch.speeds_avoiding(model, ["centrifuging"], 40.0) == (40.0, 180.0)
    assert sch.speeds_avoiding(model, ["centrifuging"], 150.0) == (40.0, 180.0)  # down to 40
    assert sch.regime_label(model, 180.0) == "cataracting"
    assert sch.regime_label(model, 180.0 + 1e-9) == "centrifuging"
    lo, hi = sch.speeds_avoiding(model, ["rolling"], 150.0)
    assert hi == 260.0 and 70.0 < lo < 70.0 + 1e-9
    assert sch.regime_label(model, 70.0) == "rolling" and sch.regime_label(model, lo) != "rolling"
    with pytest.raises(ValidationError, match="from_rpm = 230 is labelled centrifuging"):
        sch.speeds_avoiding(model, ["centrifuging"], 230.0)
    with pytest.raises(ValidationError, match="avoid = 'spinning' is not allowed"):
        sch.speeds_avoiding(model, ["spinning"], 40.0)
    # in a problem the bounds shrink; a target beyond the avoided regime cannot be reached
    target = sch.regime_target(model, "cataracting")
    problem = sch.make_problem(model, target, from_rpm=40.0, horizon=4, avoid=["centrifuging"])
    assert problem.bounds == (40.0, 180.0)
    with pytest.raises(ScheduleInfeasibleError, match="outside the bounds"):
        sch.make_problem(model, sch.regime_target(model, "centrifuging"), from_rpm=40.0,
                         horizon=4, avoid=["cataracting"])


def test_each_target_kind_says_what_it_is(model, cataract):
    assert cataract.description.startswith("regime cataracting (the bed observed at 200 rpm")
    assert sch.mixing_target(model).description == (
        "mixed tagged subset (tagged fraction uniform over the occupied cells)")
    assert sch.distribution_target(model, model.stationary(80.0)).description == \
        "given distribution"


def _ring_and_flow():
    from drumctl.surrogate import SpeedScheduledModel

    # at 100 rpm the bed mixes evenly over 3 cells; at 200 rpm cell 0 (the ring) holds 0.9 of
    # its particles and cells 1 and 2 theirs: the bed observed there is 1/2, 1/4, 1/4
    ring = np.array([[90.0, 0.0, 0.0], [5.0, 50.0, 0.0], [5.0, 0.0, 50.0]])
    flow = np.full((3, 3), 10.0)
    return SpeedScheduledModel.from_counts([100.0, 200.0], np.stack([flow, ring]),
                                           regimes=["cataracting", "centrifuging"])


def test_a_bed_is_labelled_by_the_steady_bed_it_is_nearest():
    model = _ring_and_flow()
    assert sch.bed_regime(model, [0.5, 0.25, 0.25]) == "centrifuging"
    assert sch.bed_regime(model, np.full(3, 1 / 3)) == "cataracting"
    # 0.05 from the ring's bed, 0.117 from the even one (by hand)
    assert sch.bed_regime(model, [0.45, 0.275, 0.275]) == "centrifuging"
    assert sch.bed_regime(model, [0.4, 0.3, 0.3]) == "cataracting"  # 0.1 and 0.067
    with pytest.raises(ValidationError, match="S"):
        sch.bed_regime(model, [0.5, 0.5])


def test_the_schedule_table_says_what_the_predicted_bed_looks_like(tmp_path):
    model = _ring_and_flow()
    problem = sch.make_problem(model, sch.regime_target(model, "centrifuging"), from_rpm=100.0,
                               horizon=2)
    # at 200 rpm from the even bed the ring does not fill (by hand: 0.3, 0.367, 0.367 after one
    # revolution, 0.27, 0.383, 0.383 after two): the speed is centrifuging, the bed is not
    result = sch.evaluate(problem, [200.0, 200.0])
    assert result.bed_regimes() == ["cataracting", "cataracting"]
    result.write_csv(tmp_path / "s.csv")
    rows = [line.split(",") for line in (tmp_path / "s.csv").read_text().splitlines()]
    assert rows[0] == ["revolution", "rpm", "tv_distance_after", "regime", "bed_regime"]
    assert [(r[3], r[4]) for r in rows[1:]] == [("centrifuging", "cataracting")] * 2
    # a tagged subset held in the ring cell is not the bed: the label is the whole bed's
    tagged = sch.make_problem(model, sch.distribution_target(model, [1.0, 0.0, 0.0]),
                              from_rpm=100.0, horizon=2, S0=[1.0, 0.0, 0.0])
    assert sch.evaluate(tagged, [200.0, 200.0]).bed_regimes() == ["cataracting", "cataracting"]
