"""The input checks every module shares: integers, numbers, and the exception type asked for."""

import numpy as np
import pytest

from drumctl.errors import (
    SceneError,
    SceneTypeError,
    ValidationError,
    check_finite,
    check_integer,
    check_positive,
    check_range,
    is_integer,
    is_number,
)
from drumctl.scene import Scene


@pytest.mark.parametrize("value, integer, number", [
    (3, True, True), (np.int64(3), True, True), (np.uint8(3), True, True),
    (True, False, False), (np.bool_(True), False, False), (3.0, False, True),
    (np.float32(3.0), False, True), ("3", False, False), (None, False, False),
])
def test_is_integer_and_is_number_refuse_bools(value, integer, number):
    assert is_integer(value) is integer
    assert is_number(value) is number


def test_check_integer_names_the_parameter_value_and_range():
    assert check_integer("k", np.int32(4), 1) == 4
    with pytest.raises(ValidationError, match=r"k = 0 is not allowed: it must be an integer >= 1"):
        check_integer("k", 0, 1)
    with pytest.raises(ValidationError, match=r"in \[1, 3\]"):
        check_integer("k", 5, 1, 3)
    with pytest.raises(ValidationError, match="True"):
        check_integer("k", True, 0)
    with pytest.raises(SceneError, match="a whole number of cells"):
        check_integer("k", 2.5, what="a whole number of cells", exc=SceneError)


def test_check_finite():
    assert check_finite("x", np.float64(2.5)) == 2.5
    with pytest.raises(ValidationError, match="a number is required"):
        check_finite("x", "2.5")
    with pytest.raises(ValidationError, match="a finite number is required"):
        check_finite("x", float("inf"))


def test_a_wrong_type_raises_the_error_the_caller_asked_for():
    # scene parameters keep their own type error; any other caller gets the class it named
    with pytest.raises(SceneTypeError, match="rpm"):
        check_positive("rpm", "x")
    with pytest.raises(ValidationError, match="rpm") as info:
        check_positive("rpm", "x", exc=ValidationError)
    assert not isinstance(info.value, SceneError)
    with pytest.raises(ValidationError, match="angle") as info:
        check_range("angle", "x", 0.0, 90.0, exc=ValidationError)
    assert not isinstance(info.value, SceneError)


def test_dem_run_with_a_bad_rpm_reports_a_validation_error():
    from drumctl import dem

    with pytest.raises(ValidationError, match="rpm") as info:
        dem.run(Scene.paper(), rpm="x", progress=False)
    assert not isinstance(info.value, SceneError)
