"""rpm <-> rad/s, the one place where drum speeds change units."""

import math

import numpy as np
import pytest

from drumctl.scene import GRAVITY, Scene
from drumctl.units import rad_s_to_rpm, rpm_to_rad_s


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
