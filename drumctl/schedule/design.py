"""Design a schedule in one call, and say which constraint binds when the target is out of
reach: the only place where an unreached target becomes an error."""

from __future__ import annotations

import math

import numpy as np

from drumctl.errors import ScheduleInfeasibleError, ValidationError
from drumctl.schedule.levels import solve_milp
from drumctl.schedule.problem import ScheduleProblem, ScheduleResult, make_problem
from drumctl.schedule.scp import solve_scp
from drumctl.schedule.targets import Target
from drumctl.surrogate import SpeedScheduledModel

METHODS = ("scp", "milp")
"""Solvers of :func:`design_schedule`: :func:`solve_scp` and :func:`solve_milp`."""

_PROBLEM_KEYS = ("S0", "bounds", "dwell", "lam", "weights", "norm", "interpolation",
                 "band_weight", "avoid")


def design_schedule(model: SpeedScheduledModel, target: Target, *, from_rpm, horizon: int,
                    max_ramp=None, method: str = "scp", **kwargs) -> ScheduleResult:
    """Build the problem, solve it, and raise with a diagnosis when the target is not reached.

    Parameters
    ----------
    model : SpeedScheduledModel
        The surrogate.
    target : Target
        From :func:`regime_target`, :func:`distribution_target` or :func:`mixing_target`.
    from_rpm : float
        The drum's current speed, rpm.
    horizon : int
        Revolutions to plan.
    max_ramp : float, optional
        Largest speed change per revolution, rpm; None: no limit.
    method : {"scp", "milp"}
        :func:`solve_scp` (continuous speeds, local) or :func:`solve_milp` (exact over the
        identified speeds).
    **kwargs
        To :func:`make_problem` (``S0``, ``bounds``, ``dwell``, ``lam``, ``weights``, ``norm``,
        ``interpolation``, ``band_weight``, ``avoid``) or to the solver (everything else).

    Returns
    -------
    ScheduleResult
        A schedule that reaches the target within the horizon.

    Raises
    ------
    ScheduleInfeasibleError
        When it is not reached: ``closest`` holds the closest schedule found, ``binding`` the
        constraint that binds (see :func:`diagnose`).
    ValidationError
        On bad arguments.
    """
    pk = {k: kwargs.pop(k) for k in _PROBLEM_KEYS if k in kwargs}
    p = make_problem(model, target, from_rpm=from_rpm, horizon=horizon, max_ramp=max_ramp,
                     **pk)
    return solve_problem(p, method, **kwargs)


def solve_problem(problem: ScheduleProblem, method: str = "scp", **kwargs) -> ScheduleResult:
    """Solve a prepared problem, and raise with a diagnosis when the target is not reached.

    :func:`design_schedule` for a problem built by :func:`make_problem` (the command line
    builds it first, so that its errors name the flags).

    Parameters
    ----------
    problem : ScheduleProblem
        From :func:`make_problem`.
    method : {"scp", "milp"}
        As in :func:`design_schedule`.
    **kwargs
        To the solver.

    Returns
    -------
    ScheduleResult
        A schedule that reaches the target within the horizon.

    Raises
    ------
    ScheduleInfeasibleError
        As in :func:`design_schedule`.
    ValidationError
        On bad arguments.
    """
    if method not in METHODS:
        raise ValidationError(f"method = {method!r} is not allowed: one of {METHODS}")
    p = problem
    res = solve_scp(p, **kwargs) if method == "scp" else solve_milp(p, **kwargs)
    if res.reached:
        return res
    binding, note = diagnose(p, method)
    k = int(np.argmin(res.distance))
    raise ScheduleInfeasibleError(
        f"{p.target.description} is not reached within {p.horizon} revolutions "
        f"(method {res.method}): the closest predicted state is {res.distance[k]:.3g} from it "
        f"(TV) after revolution {k}, tolerance {p.target.tolerance:g}; binding constraint: "
        f"{binding} ({note})", closest=res, binding=binding)


def diagnose(problem: ScheduleProblem, method: str = "scp", levels=None) -> tuple[str, str]:
    """Which constraint keeps the target out of reach, by relaxing each one in turn.

    Re-solves with ``method`` (SCP, or the exact level search for ``"milp"``) with, one at a
    time: no ramp limit, the full identified speed range, no minimum dwell, and three times
    the horizon. ``binding`` lists, comma-separated, each constraint whose relaxation alone
    reaches the target. If none does alone, all are relaxed together: ``binding`` is then their
    names joined by ``+`` if that reaches it, else ``"target"`` (no schedule within the
    identified range reaches it: e.g. a distribution that no identified speed holds).

    Parameters
    ----------
    problem : ScheduleProblem
        The problem whose target was not reached.
    method : {"scp", "milp"}
        The solver to relax with.
    levels : array_like, optional
        The levels of the exact search (as in :func:`solve_milp`).

    Returns
    -------
    (binding, note) : (str, str)
    """
    p = problem
    rlo, rhi = (float(x) for x in p.model.rpm_range)
    relax = {}
    if math.isfinite(p.max_ramp):
        relax["ramp"] = {"max_ramp": math.inf}
    if p.bounds != (rlo, rhi):
        relax["bounds"] = {"bounds": (rlo, rhi)}
    if p.dwell > 1:
        relax["dwell"] = {"dwell": 1}
    relax["horizon"] = {"horizon": min(3 * p.horizon, 10000)}

    def attempt(q):
        try:
            if method == "milp":
                lv = None if levels is None or "bounds" in relax else levels
                return solve_milp(q, levels=lv, time_limit=30.0)
            return solve_scp(q, max_iter=30)
        except ScheduleInfeasibleError:
            return None

    found, names = [], []
    for name, ch in relax.items():
        r = attempt(p.relaxed(**ch))
        if r is not None and r.reached:
            names.append(name)
            found.append(f"relaxing {name} alone reaches it at revolution {r.reached_at}")
    if found:
        return ",".join(names), "; ".join(found)
    allch = {}
    for ch in relax.values():
        allch.update(ch)
    r = attempt(p.relaxed(**allch))
    if r is not None and r.reached:
        return ("+".join(relax), f"only relaxing {', '.join(relax)} together reaches it, at "
                f"revolution {r.reached_at}")
    closest = "none found" if r is None else f"{r.distance.min():.3g}"
    return "target", (f"even with {', '.join(relax)} relaxed the closest state is {closest} "
                      "away: no schedule in the identified range holds it")
