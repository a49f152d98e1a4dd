"""The schedule problem (drumctl.schedule.problem)."""

from __future__ import annotations

import numpy as np
import pytest

from drumctl import schedule as sch
from drumctl.errors import ScheduleInfeasibleError, ValidationError


@pytest.mark.parametrize("kw, match", [
    ({"horizon": 0}, "horizon"),
    ({"horizon": 2.5}, "horizon"),
    ({"max_ramp": -1.0}, "max_ramp"),
    ({"bounds": (10.0, 200.0)}, "identified on"),
    ({"bounds": (200.0, 100.0)}, "bounds"),
    ({"dwell": 50}, "dwell"),
    ({"norm": "linf"}, "norm"),
    ({"lam": -1.0}, "lam"),
    ({"weights": np.ones(3)}, "weights"),
    ({"interpolation": "nearest"}, "nearest"),
    ({"from_rpm": "fast"}, "from_rpm"),
    ({"from_rpm": 300.0, "max_ramp": None}, "outside the identified range"),
])
def test_make_problem_validates(model, cataract, kw, match):
    args = {"from_rpm": 40.0, "horizon": 10, "max_ramp": 20.0}
    args.update(kw)
    with pytest.raises(ValidationError, match=match):
        sch.make_problem(model, cataract, **args)


def test_no_feasible_first_speed_is_infeasible(model, cataract):
    with pytest.raises(ScheduleInfeasibleError) as info:
        sch.make_problem(model, cataract, from_rpm=40.0, horizon=10, max_ramp=20.0,
                         bounds=(120.0, 240.0))
    assert info.value.binding == "ramp+bounds"


def test_mixing_needs_the_tagged_distribution(model):
    with pytest.raises(ValidationError, match="S0 is required"):
        sch.make_problem(model, sch.mixing_target(model), from_rpm=40.0, horizon=5)
