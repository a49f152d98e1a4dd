"""The exact optimum over piecewise-constant schedules whose speeds are identified speeds
("levels", where P is data, not interpolation), for either norm: branch and bound over the level
tree (the default engine), or a mixed-integer program through cvxpy (see
:mod:`drumctl.schedule`)."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
from scipy.spatial.distance import cdist

from drumctl.errors import ScheduleInfeasibleError, ValidationError, check_finite, check_integer
from drumctl.schedule.problem import ScheduleProblem, ScheduleResult, check_problem, evaluate

MIQP_SOLVERS = ("SCIP", "GUROBI", "MOSEK", "CPLEX", "XPRESS", "COPT")
"""cvxpy solvers of mixed-integer QPs (``norm="sq"`` with ``engine="cvxpy"``)."""

_DOMINANCE_BLOCK = 256  # candidates tested at once against every cheaper node of their group

# HiGHS's tolerances: data below this are zeroed or rounded (see _solve_milp_cvxpy).
_MILP_GRID = 1e-6


def solve_milp(problem: ScheduleProblem, *, levels=None, engine: str = "bnb",
               solver: str | None = None, time_limit: float = 120.0,
               node_limit: int | None = None) -> ScheduleResult:
    """Globally optimal piecewise-constant schedule over identified speed levels.

    Parameters
    ----------
    problem : ScheduleProblem
        The problem.
    levels : array_like, optional
        Speeds to choose from; each must be an identified speed of the model (P there is data,
        which is what makes the program exact). Default: the identified speeds inside the
        bounds.
    engine : {"bnb", "cvxpy"}
        ``"bnb"`` (default): exact branch and bound over the level tree (:func:`_level_bnb`),
        any norm. ``"cvxpy"``: the mixed-integer program of the module docstring through
        cvxpy (HIGHS for ``norm="l1"``; ``norm="sq"`` needs one of :data:`MIQP_SOLVERS`). Both
        are exact; the MILP's LP relaxation is weak (a fractional speed choice may split the bed
        over several speeds), so HiGHS needs minutes where the tree search needs seconds, and it
        serves as the independent check of the tree search on short horizons.
    solver : str, optional
        cvxpy solver for ``engine="cvxpy"``; default HIGHS (``norm="l1"``).
    time_limit : float
        Seconds the search may take; past it the best schedule found is returned with
        ``converged=False`` and a lower bound (``bound``).
    node_limit : int, optional
        Nodes the tree search (``engine="bnb"``) may create before it stops the same way. A
        node budget, unlike a time limit, returns the same schedule on a busy machine as on a
        quiet one.

    Returns
    -------
    ScheduleResult
        Reached or not (``result.reached``): the solver never diagnoses an unreached target;
        :func:`drumctl.schedule.design_schedule` does.

    Raises
    ------
    ValidationError
        Bad levels or engine, or ``norm="sq"`` with ``engine="cvxpy"`` and no MIQP solver.
    ScheduleInfeasibleError
        No level schedule satisfies the constraints at all (``binding="ramp"`` etc.): there is
        no schedule to return.
    """
    if engine not in ("bnb", "cvxpy"):
        raise ValidationError(f"engine = {engine!r} is not allowed: 'bnb' or 'cvxpy'")
    tl = check_finite("time_limit", time_limit)
    if not tl > 0:
        raise ValidationError(f"time_limit = {time_limit!r} is not allowed: seconds > 0")
    if node_limit is not None:
        node_limit = check_integer("node_limit", node_limit, 1, what="a number of nodes")
    if engine == "bnb":
        p = check_problem(problem)
        lv = _levels(p, levels)
        t0 = time.perf_counter()
        rpm, bound, done, nodes = _level_bnb(p, lv, tl, node_limit)
        return evaluate(p, rpm, method="milp", iterations=nodes,
                        seconds=time.perf_counter() - t0, converged=done, bound=bound)
    return _solve_milp_cvxpy(problem, levels, solver, tl)


def _solve_milp_cvxpy(problem, levels, solver, time_limit):
    import cvxpy as cp

    p = check_problem(problem)
    lv = _levels(p, levels)
    have = cp.installed_solvers()
    if solver is None:
        if p.norm == "sq":
            cand = [s for s in MIQP_SOLVERS if s in have]
            if not cand:
                raise ValidationError("norm = 'sq' makes the level program a mixed-integer QP, "
                                      f"and none of cvxpy's installed solvers {have} solves one; "
                                      "use norm='l1' (an exact MILP with HIGHS) or install one "
                                      f"of {MIQP_SOLVERS}")
            solver = cand[0]
        else:
            solver = "HIGHS" if "HIGHS" in have else "SCIPY"
    if solver not in have:
        raise ValidationError(f"solver = {solver!r} is not installed; cvxpy has {have}")
    t0 = time.perf_counter()
    K, L = p.horizon, lv.size
    n, m = p.X0.shape
    Pl = np.stack([p.model.P(float(r), method=p.interpolation) for r in lv])
    # HiGHS mistreats tiny data: with entries of S0 below its 1e-7 feasibility tolerance it
    # declared even the LP relaxation of a plainly feasible program infeasible (seen with
    # scipy.optimize.linprog and cvxpy, HiGHS 1.16), and it drops matrix entries below 1e-9.
    # So entries of P below 1e-6 are zeroed (columns renormalised) and S0 is rounded to
    # multiples of 1e-6 (the rounding moved onto its largest entry): each a change below
    # n * 1e-6 / 2 (4.4e-5 for 88 cells) in total variation. The returned schedule is costed
    # on the exact model.
    Pl = np.where(Pl < _MILP_GRID, 0.0, Pl)
    Pl /= Pl.sum(axis=1, keepdims=True)
    X0 = np.round(p.X0 / _MILP_GRID) * _MILP_GRID
    top = np.argmax(X0, axis=0)
    X0[top, np.arange(m)] += 1.0 - X0.sum(axis=0)
    lo, hi = p.bounds
    # The first speed must be within ramp of the current one.
    if not np.any(np.abs(lv - p.from_rpm) <= p.max_ramp + 1e-9):
        raise ScheduleInfeasibleError(
            f"no level {list(lv)} rpm lies within max_ramp = {p.max_ramp:g} of from_rpm = "
            f"{p.from_rpm:g}", closest=None, binding="ramp")
    z = cp.Variable((K, L), boolean=True)
    V = [[cp.Variable((n, m), nonneg=True) for _ in range(L)] for _ in range(K)]
    cons = [cp.sum(z, axis=1) == 1]
    X = [X0]
    for k in range(K):
        for l in range(L):
            # Column sums at most z[k, l]: V = 0 unless level l is on, and then the sum below
            # makes it a copy of X_k. An inequality (with a 1e-6 slack), not an equality: with
            # sum_l z = 1 an equality repeats sum(X_k) = 1, which rounding leaves off by
            # ~1e-16, and HiGHS then called plainly feasible programs infeasible.
            cons.append(cp.sum(V[k][l], axis=0) <= (1.0 + 1e-6) * z[k, l] * np.ones(m))
        cons.append(sum(V[k]) == X[k])
        X.append(sum(Pl[l] @ V[k][l] for l in range(L)))
    w = z @ lv
    dw = cp.hstack([w[0] - p.from_rpm, w[1:] - w[:-1]]) if K > 1 else w - p.from_rpm
    if math.isfinite(p.max_ramp):
        cons.append(cp.abs(dw) <= p.max_ramp)
    if p.dwell > 1:
        prev = np.isclose(lv, p.from_rpm, atol=1e-9).astype(float)
        s = cp.Variable((K, L), nonneg=True)  # switch-on of level l at revolution k
        for k in range(K):
            before = prev if k == 0 else z[k - 1]
            cons.append(s[k] >= z[k] - before)
            end = min(k + p.dwell, K)
            cons.append(cp.sum(z[k:end], axis=0) >= (end - k) * s[k])
    terms = []
    for k in range(K):
        e = X[k + 1] @ p.combine - p.target.state
        terms.append(p.weights[k] * (cp.sum_squares(e) if p.norm == "sq" else cp.norm1(e)))
    pen = p.lam * (cp.sum_squares(dw) if p.norm == "sq" else cp.norm1(dw))
    if p.final_band is not None and p.end_in_band:
        cons += [w[K - 1] >= p.final_band[0] - 1e-9, w[K - 1] <= p.final_band[1] + 1e-9]
    if p.band_weight > 0:
        # Per level, a constant: the term is linear in z.
        out_l = p.band_distance(lv)
        step_band = p.band_weight * out_l
        pen = pen + p.weights @ (z @ step_band)
    prob = cp.Problem(cp.Minimize(sum(terms) + pen), cons)
    opts = {}
    if solver == "HIGHS":
        opts = {"time_limit": float(time_limit), "mip_rel_gap": 1e-6}
    elif solver == "SCIPY":
        opts = {"scipy_options": {"time_limit": float(time_limit), "mip_rel_gap": 1e-6}}
    try:
        prob.solve(solver=solver, **opts)
    except cp.error.SolverError as exc:
        raise ScheduleInfeasibleError(f"the level program failed in {solver}: {exc}",
                                      binding="solver") from None
    if (prob.status in ("infeasible", "infeasible_inaccurate") and p.final_band is not None
            and p.end_in_band):
        # No level schedule ends in the regime's band: as the tree search, design without it
        # and report the target unreached.
        return _solve_milp_cvxpy(replace(p, end_in_band=False), levels, solver, time_limit)
    if prob.status in ("infeasible", "infeasible_inaccurate"):
        raise ScheduleInfeasibleError(
            f"no schedule over the levels {list(lv)} rpm satisfies ramp {p.max_ramp:g}, bounds "
            f"{p.bounds} and dwell {p.dwell} over {K} revolutions", closest=None,
            binding="ramp" if p.dwell == 1 else "ramp+dwell")
    if z.value is None:
        raise ScheduleInfeasibleError(f"the level program ended {prob.status} in {solver} "
                                      "without a schedule", binding="solver")
    rpm = lv[np.argmax(z.value, axis=1)]
    bound = None
    stats = getattr(prob, "solver_stats", None)
    extra = getattr(stats, "extra_stats", None)
    if extra is not None:
        for attr in ("mip_dual_bound",):
            v = getattr(extra, attr, None)
            if v is None and isinstance(extra, dict):
                v = extra.get(attr)
            if v is not None:
                bound = float(v)
    converged = prob.status == "optimal"
    return evaluate(p, rpm, method="milp-cvxpy", iterations=1,
                    seconds=time.perf_counter() - t0, converged=converged, bound=bound)


def _level_bnb(p: ScheduleProblem, lv: np.ndarray, time_limit: float,
               node_limit: int | None = None):
    """Exact branch and bound over level schedules; returns (rpm, lower bound, proved, nodes).

    The tree is searched breadth-first, one revolution per layer, with every open node's
    state propagated by one batched product per level. Two exact prunings:

    * by cost: costs are non-negative, so a node whose cost so far reaches the incumbent's
      cannot lead to a better schedule (incumbents come from holding the best node of each
      level to the horizon, every layer);
    * by dominance: the future cost depends on a node only through ``y = X c``, its level and
      its dwell count, and ``||P v||_1 <= ||v||_1`` for column-stochastic P and any v. Hence
      for the same level and dwell count and any continuation, the future costs of two nodes
      differ by at most ``C_k ||y_a - y_b||_1`` with ``C_k = sum_{j>k} w_j`` (``"l1"``) or
      ``2 sqrt(2) sum_{j>k} w_j`` (``"sq"``: ``|a^2 - b^2| <= |a - b| |a + b|`` and
      ``||e||_2 <= sqrt(2)`` for a difference of two distributions). Node b is dropped when
      ``cost_a + C_k ||y_a - y_b||_1 <= cost_b``.

    Past ``time_limit`` or ``node_limit`` nodes the incumbent is returned, with the smallest
    cost of an open node as the lower bound.
    """
    t0 = time.perf_counter()
    K, L = p.horizon, lv.size
    Pl = np.stack([p.model.P(float(r), method=p.interpolation) for r in lv])
    y0 = p.X0 @ p.combine
    s_star = p.target.state
    sq = p.norm == "sq"
    tail = np.concatenate([np.cumsum(p.weights[::-1])[::-1][1:], [0.0]])  # sum_{j>k} w_j
    C = tail * (2.0 * math.sqrt(2.0) if sq else 1.0)
    d = p.dwell
    allowed = np.abs(lv[:, None] - lv[None, :]) <= p.max_ramp + 1e-9  # [from, to]
    first_ok = np.abs(lv - p.from_rpm) <= p.max_ramp + 1e-9
    start_level = np.flatnonzero(np.isclose(lv, p.from_rpm, rtol=0, atol=1e-9))
    if not first_ok.any():
        raise ScheduleInfeasibleError(
            f"no level {list(lv)} rpm lies within max_ramp = {p.max_ramp:g} of from_rpm = "
            f"{p.from_rpm:g}", closest=None, binding="ramp")

    def err(Y):  # per-node error norm, Y (N, n)
        E = Y - s_star
        return (E * E).sum(axis=1) if sq else np.abs(E).sum(axis=1)

    def pen(dw):
        return p.lam * (dw * dw if sq else np.abs(dw))

    out_l = p.band_distance(lv)
    step_band = p.band_weight * out_l  # per level, per revolution

    def hold_cost(y, lev, k):  # cost of holding level lev from layer k (k revolutions done)
        total, yy = 0.0, y
        for j in range(k, K):
            yy = Pl[lev] @ yy
            total += p.weights[j] * (float(err(yy[None])[0]) + step_band[lev])
        return total

    band_ok = np.ones(L, bool)
    if p.final_band is not None and p.end_in_band:
        band_ok = (lv >= p.final_band[0] - 1e-9) & (lv <= p.final_band[1] + 1e-9)
        reach = first_ok.copy()  # levels some path of ramps can be at (dwell only removes)
        for _ in range(K - 1):
            reach |= allowed[reach].any(axis=0)
        if not (reach & band_ok).any():
            return _level_bnb(replace(p, end_in_band=False), lv, time_limit, node_limit)
    # layer 0: the children of the root
    best_cost, best_path = math.inf, None
    lev = np.flatnonzero(first_ok)
    Y = np.stack([Pl[l] @ y0 for l in lev])
    run = np.where(np.isin(lev, start_level), d, 1)
    cost = p.weights[0] * (err(Y) + step_band[lev]) + pen(lv[lev] - p.from_rpm)
    parents = [np.full(lev.size, -1)]
    levels_of = [lev]
    nodes = lev.size
    k = 1
    lower = 0.0
    proved = True
    while True:
        # incumbents: hold the cheapest node of each level to the horizon
        for l in np.unique(lev):
            if not band_ok[l]:
                continue  # a schedule must end in the regime's band
            idx = np.flatnonzero(lev == l)
            i = idx[np.argmin(cost[idx])]
            c = cost[i] + hold_cost(Y[i], l, k)
            if c < best_cost:
                best_cost = c
                best_path = (k - 1, i)
        keep = cost < best_cost
        if k < K:
            keep &= _undominated(Y, cost, lev, run, C[k - 1], keep)
        idx = np.flatnonzero(keep)
        if k == K or idx.size == 0:
            break
        if time.perf_counter() - t0 > time_limit or (node_limit is not None
                                                     and nodes >= node_limit):
            lower = float(cost[idx].min()) if idx.size else best_cost
            proved = False
            break
        Y, cost, lev, run = Y[idx], cost[idx], lev[idx], run[idx]
        kept_index = idx
        newY, newc, newl, newr, newp = [], [], [], [], []
        for l2 in range(L):
            ok = allowed[lev, l2] & ((lev == l2) | (run >= d))
            sel = np.flatnonzero(ok)
            if sel.size == 0:
                continue
            Yc = Y[sel] @ Pl[l2].T
            c = (cost[sel] + p.weights[k] * (err(Yc) + step_band[l2])
                 + pen(lv[l2] - lv[lev[sel]]))
            newY.append(Yc)
            newc.append(c)
            newl.append(np.full(sel.size, l2))
            newr.append(np.where(lev[sel] == l2, np.minimum(run[sel] + 1, d), 1))
            newp.append(kept_index[sel])
        Y = np.concatenate(newY)
        cost = np.concatenate(newc)
        lev = np.concatenate(newl)
        run = np.concatenate(newr)
        parents.append(np.concatenate(newp))
        levels_of.append(lev)
        nodes += lev.size
        k += 1
    if best_path is None:
        if p.final_band is None or not p.end_in_band:  # pragma: no cover - never empty
            raise ScheduleInfeasibleError("no level schedule found", binding="ramp")
        # No schedule ends in the regime's band: search without it, report unreached.
        return _level_bnb(replace(p, end_in_band=False), lv, time_limit, node_limit)
    # rebuild: path to the incumbent's node, then hold its level
    layer, i = best_path
    seq = []
    while layer >= 0:
        seq.append(levels_of[layer][i])
        i = parents[layer][i]
        layer -= 1
    seq = seq[::-1]
    seq += [seq[-1]] * (K - len(seq))
    if proved:
        lower = best_cost
    return lv[np.asarray(seq)], min(lower, best_cost), proved, nodes


def _undominated(Y, cost, lev, run, Ck, mask) -> np.ndarray:
    """Nodes not dominated by a cheaper node of the same level and dwell count.

    Within a group (in order of cost, ties in index order) node b is dominated when an earlier
    node a has ``cost_a + Ck ||y_a - y_b||_1 <= cost_b``. Dominance is transitive (the
    triangle inequality), so testing b against every earlier node, dropped or not, drops the
    same nodes as testing it against the kept ones one by one, and the test runs on blocks.
    """
    out = mask.copy()
    keys = lev * 100003 + run
    for key in np.unique(keys[mask]):
        idx = np.flatnonzero((keys == key) & mask)
        if idx.size < 2:
            continue
        idx = idx[np.argsort(cost[idx], kind="stable")]
        Yg, cg = Y[idx], cost[idx]
        for start in range(1, idx.size, _DOMINANCE_BLOCK):
            stop = min(start + _DOMINANCE_BLOCK, idx.size)
            bound = cg[:stop, None] + Ck * cdist(Yg[:stop], Yg[start:stop], "cityblock")
            earlier = np.arange(stop)[:, None] < np.arange(start, stop)[None, :]
            dominated = (earlier & (bound <= cg[None, start:stop])).any(axis=0)
            out[idx[start:stop][dominated]] = False
    return out


def _levels(p: ScheduleProblem, levels) -> np.ndarray:
    ident = np.asarray(p.model.rpms, dtype=float)
    lo, hi = p.bounds
    if levels is None:
        lv = ident[(ident >= lo - 1e-9) & (ident <= hi + 1e-9)]
    else:
        lv = np.unique(np.asarray(levels, dtype=float).ravel())
        for r in lv:
            if not np.any(np.isclose(ident, r, rtol=0, atol=1e-9)):
                raise ValidationError(f"levels: {r:g} rpm is not an identified speed "
                                      f"({list(ident)}); the level program is exact only on "
                                      "identified speeds")
            if not lo - 1e-9 <= r <= hi + 1e-9:
                raise ValidationError(f"levels: {r:g} rpm lies outside bounds {p.bounds}")
    if lv.size == 0:
        raise ValidationError(f"no identified speed lies inside bounds {p.bounds}")
    return lv
