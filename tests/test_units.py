"""rpm <-> rad/s, the one place where drum speeds change units, and speed schedules."""

import math

import numpy as np
import pytest

from drumctl.errors import ValidationError
from drumctl.scene import GRAVITY, Scene
from drumctl.units import check_schedule, parse_schedule, rad_s_to_rpm, rpm_to_rad_s


def test_one_revolution_per_second_is_two_pi():
    assert rpm_to_rad_s(60.0) == pytest.approx(2.0 * math.pi, rel=1e-15)
    assert rad_s_to_rpm(math.pi) == pytest.approx(30.0, rel=1e-15)
    w = np.array([0.0, 10.0, 230.0])
    np.testing.assert_allclose(rad_s_to_rpm(rpm_to_rad_s(w)), w, rtol=1e-15)


def test_scene_speeds_use_the_conversion():
    scene = Scene.paper().updated(run={"rpm": 90.0})
    assert scene.run.omega == pytest.approx(3.0 * math.pi, rel=1e-15)
    # w_c^2 R = g
    assert scene.critical_rpm == pytest.approx(
        60.0 / (2.0 * math.pi) * math.sqrt(GRAVITY / scene.drum.radius), rel=1e-14)


def test_parse_schedule():
    np.testing.assert_array_equal(parse_schedule("40x2, 150x3,210"),
                                  [40, 40, 150, 150, 150, 210])
    for bad in ("", "40x0", "fastx3", "40x2.5", "nanx2"):
        with pytest.raises(ValidationError, match="schedule"):
            parse_schedule(bad)


def test_check_schedule_names_the_callers_parameter():
    np.testing.assert_array_equal(check_schedule(40), [40.0])
    np.testing.assert_array_equal(check_schedule([40, 150]), [40.0, 150.0])
    with pytest.raises(ValidationError, match="^rpms has shape"):
        check_schedule([40.0, np.inf], "rpms")
    with pytest.raises(ValidationError, match="^rpm_schedule = 'fast'"):
        check_schedule("fast")
    with pytest.raises(ValidationError, match="shape \\(2, 1\\)"):
        check_schedule([[40.0], [50.0]])
