"""Drum-speed schedules that steer the bed to a target, designed on the surrogate.

Modules: :mod:`~drumctl.schedule.targets` (what to steer to), :mod:`~drumctl.schedule.problem`
(:class:`ScheduleProblem`, :class:`ScheduleResult`), :mod:`~drumctl.schedule.scp` (sequential
convex programming), :mod:`~drumctl.schedule.levels` (the exact level search),
:mod:`~drumctl.schedule.design` (:func:`design_schedule`, :func:`solve_problem`,
:func:`diagnose`). Everything public is importable from ``drumctl.schedule``.

The bed's cell distribution evolves by ``S(k+1) = P(w_k) S(k)`` (one step per revolution) under
a :class:`~drumctl.surrogate.SpeedScheduledModel`. A :class:`ScheduleProblem` asks for speeds
``w_0 .. w_{K-1}`` (rpm, one per revolution) that::

    minimise   sum_k a_k (||e_k||^2 + mu b_k)    +  lam sum_k (r_k - r_{k-1})^2     (norm="sq")
    or         sum_k a_k (||e_k||_1 + mu b_k)    +  lam sum_k |r_k - r_{k-1}|        (norm="l1")

for speeds ``r_0 .. r_{K-1}`` subject to ``lo <= r_k <= hi``, ``|r_k - r_{k-1}| <= max_ramp``
(``r_{-1}`` = the current speed) and, optionally, a minimum dwell. ``e_k = X_k c - s*`` is the
error of the state after ``k + 1`` revolutions: ``S - S*`` for a distribution or a regime,
``S_tag - S_bed`` for mixing (see the targets below); ``a_k`` are per-revolution weights (1 by
default). For a regime target ``b_k`` is the distance (rpm) of ``r_k`` from the regime's
identified speed band (linear, not squared, in both norms: an exact penalty that drives the
speed into the band instead of leaving it a fraction of an rpm short), and the last speed must
lie in the band. Penalising every revolution,
not only the last, makes early arrival cheaper than late arrival.

Targets
-------
:func:`regime_target`
    The bed observed at a representative identified speed of the regime, and the
    regime's CDI band as identified; reached when the state is within ``tolerance`` (total
    variation) of it *and* the speed of the last revolution is labelled that regime.
:func:`distribution_target`
    A given distribution ``S*``.
:func:`mixing_target`
    A tagged subset is mixed when the tagged fraction is the same in every occupied cell, i.e.
    when ``S_tag = S_bed`` (the whole bed's distribution, which also moves when the speed
    changes). The distance is ``0.5 * sum_i |S_tag,i - S_bed,i|``: the bed-weighted distance of
    the tagged concentration from uniform over the occupied cells. The difference obeys the same
    linear dynamics, so it is steered like a distribution with target 0.

Methods
-------
:func:`solve_scp`
    Sequential convex programming: linearise ``X(k+1) = P(w_k) X(k)`` about the current
    schedule (``dP/dw`` from the surrogate, ``dX(k+1)/dX(k) = P``), solve the convex
    subproblem with cvxpy inside a box trust region on the speed step, accept or reject the step
    by the true cost (:meth:`SpeedScheduledModel.simulate`), stop when the predicted decrease is
    below ``tol`` times the cost. Local: a global optimum is not guaranteed.
:func:`solve_milp`
    The exact optimum over piecewise-constant schedules whose speeds are identified speeds
    ("levels", where P is data, not interpolation), for either norm. Two engines:

    ``engine="bnb"`` (default)
        Breadth-first branch and bound over the level tree with exact pruning by cost and by
        dominance (see ``drumctl.schedule.levels._level_bnb``). Chosen as the default because
        it is exact for the squared norm too and takes well under a second where the MILP
        below takes minutes.
    ``engine="cvxpy"``
        The mixed-integer program: one-hot binaries ``z[k, l]``; the bilinear ``P_l X_k``
        products disaggregated as ``V[k, l] >= 0`` with column sums at most ``z[k, l]`` and
        ``sum_l V[k, l] = X_k``, so ``V[k, l] = z[k, l] X_k`` exactly for binary ``z`` (big-M
        with the valid bound ``sum X = 1`` of a distribution), and
        ``X_{k+1} = sum_l P_l V[k, l]``. With ``norm="l1"`` a MILP for HiGHS (installed with
        cvxpy); ``norm="sq"`` makes it an MIQP, which none of cvxpy's installed solvers
        (CLARABEL, OSQP, SCS, SCIPY, HIGHS) solves. Its LP relaxation lets a fractional speed
        choice split the bed over several speeds, which is weak; it is the independent check of
        the tree search on short horizons.

The solvers return a :class:`ScheduleResult` whether or not it reaches the target
(``result.reached``). :func:`design_schedule` alone (or :func:`solve_problem`, its second half,
for a problem already made) turns an unreached target into an error: it raises
:class:`~drumctl.errors.ScheduleInfeasibleError` with the closest schedule found (``closest``)
and the constraint that binds (``binding``: ``"ramp"``, ``"bounds"``, ``"dwell"`` or
``"horizon"``; a comma-separated list when relaxing any one of them alone reaches the target, a
``+``-joined one when only relaxing them together does, and ``"target"`` when no relaxation
within the identified range reaches it; see :func:`diagnose`).
"""

from drumctl.schedule.design import METHODS, design_schedule, diagnose, solve_problem
from drumctl.schedule.levels import MIQP_SOLVERS, solve_milp
from drumctl.schedule.problem import (
    DEFAULT_BAND_WEIGHT,
    DEFAULT_LAM,
    KIND,
    NORMS,
    ScheduleProblem,
    ScheduleResult,
    evaluate,
    make_problem,
)
from drumctl.schedule.scp import initial_schedule, solve_scp
from drumctl.schedule.targets import (
    TARGET_KINDS,
    Target,
    bed_regime,
    distribution_target,
    mixing_target,
    regime_label,
    regime_target,
    speed_labels,
    speeds_avoiding,
    steady_bed,
)

__all__ = [
    "DEFAULT_BAND_WEIGHT", "DEFAULT_LAM", "KIND", "METHODS", "MIQP_SOLVERS", "NORMS",
    "TARGET_KINDS", "ScheduleProblem", "ScheduleResult", "Target", "bed_regime",
    "design_schedule", "diagnose", "distribution_target", "evaluate", "initial_schedule",
    "make_problem", "mixing_target", "regime_label", "regime_target", "solve_milp",
    "solve_problem", "solve_scp", "speed_labels", "speeds_avoiding", "steady_bed",
]
