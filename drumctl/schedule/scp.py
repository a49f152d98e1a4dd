"""Sequential convex programming: a local optimum over continuous speeds.

Linearise ``X(k+1) = P(w_k) X(k)`` about the current schedule (``dP/dw`` from the surrogate,
``dX(k+1)/dX(k) = P``), solve the convex subproblem with cvxpy inside a box trust region on the
speed step, accept or reject the step by the true cost, stop when the predicted decrease is
below ``tol`` times the cost. cvxpy is imported when a subproblem is built.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from drumctl.errors import ScheduleInfeasibleError, ValidationError, check_finite, check_integer
from drumctl.schedule.levels import solve_milp
from drumctl.schedule.problem import ScheduleProblem, ScheduleResult, check_problem, evaluate
from drumctl.stochastic import tv_distance

# The exact level search that seeds the SCP stops after a node budget, so that a design does not
# depend on how busy the machine is; the time limit only guards against a search whose layers
# grow far faster than the budget foresees.
_SEED_NODES = 5000
_SEED_SECONDS = 5.0


def _blocks(K: int, dwell: int) -> np.ndarray:
    """(K, nb) 0/1 matrix mapping block speeds to revolutions (blocks of ``dwell``)."""
    nb = -(-K // dwell)
    B = np.zeros((K, nb))
    B[np.arange(K), np.arange(K) // dwell] = 1.0
    return B


def initial_schedule(problem: ScheduleProblem) -> np.ndarray:
    """A feasible start: ramp at ``max_ramp`` toward a goal speed, then hold it.

    The goal is the target regime's representative speed, else the identified speed whose
    stationary bed is closest to the target (distribution) or the highest allowed speed
    (mixing, which faster drums do faster in the usual regimes).

    Parameters
    ----------
    problem : ScheduleProblem
        The problem.
    """
    p = problem
    lo, hi = p.bounds
    t = p.target
    if t.kind == "regime":
        goal = t.rpm
    elif t.kind == "distribution":
        cands = [r for r in p.model.rpms if lo <= r <= hi] or [0.5 * (lo + hi)]
        d = [float(tv_distance(p.model.stationary(float(r), method=p.interpolation), t.state))
             for r in cands]
        goal = float(cands[int(np.argmin(d))])
    else:
        goal = hi
    goal = min(max(goal, lo), hi)
    nb = -(-p.horizon // p.dwell)
    theta = np.empty(nb)
    w = p.from_rpm
    for b in range(nb):
        step = np.clip(goal - w, -p.max_ramp, p.max_ramp)
        w = min(max(w + step, lo), hi)  # make_problem checked that the first step exists
        theta[b] = w
    return _blocks(p.horizon, p.dwell) @ theta


def _sensitivity(p: ScheduleProblem, rpm: np.ndarray, X: np.ndarray, B: np.ndarray):
    """d e_k / d theta, stacked (K*n, nb), for e_1..e_K (block speeds theta, rpm = B theta).

    Forward recursion of the linearisation: G(k+1) = P_k G(k) + (dP_k y_k) B[k]^T with
    y_k = X_k c, G(0) = 0. Distinct speeds are evaluated once.
    """
    K, nb = B.shape
    n = X.shape[1]
    y = X @ p.combine  # (K+1, n)
    speeds, inv = np.unique(rpm, return_inverse=True)
    Pm = np.stack([p.model.P(float(w), method=p.interpolation) for w in speeds])
    dPm = np.stack([p.model.dP(float(w), method=p.interpolation) for w in speeds])
    G = np.zeros((n, nb))
    out = np.empty((K, n, nb))
    for k in range(K):
        q = inv[k]
        G = Pm[q] @ G
        G += np.outer(dPm[q] @ y[k], B[k])
        out[k] = G
    return out


class _SCPSubproblem:
    """The convex subproblem, built once with cvxpy Parameters and re-solved each iteration."""

    def __init__(self, p: ScheduleProblem, B: np.ndarray, solver, scale: float, band):
        import cvxpy as cp

        K, nb = B.shape
        self.p, self.B, self.solver = p, B, solver
        self.d = cp.Variable(nb)
        self.theta = cp.Parameter(nb)
        self.delta = cp.Parameter(nonneg=True)
        # A fixed scale (1 / the starting cost) keeps the objective near 1 for the solver's
        # tolerances; a Parameter there would make the problem non-DPP (re-canonicalised).
        self.scale = scale
        w = B @ (self.theta + self.d)
        D = np.eye(K) - np.eye(K, k=-1)
        e0 = np.zeros(K)
        e0[0] = p.from_rpm
        dw = D @ w - e0
        lo, hi = p.bounds
        cons = [cp.abs(self.d) <= self.delta, w >= lo, w <= hi]
        bandpen = 0.0
        if band is not None:
            cons += [w[K - 1] >= band[0], w[K - 1] <= band[1]]
        if p.final_band is not None and p.band_weight > 0:
            blo, bhi = p.final_band
            outside = cp.pos(blo - w) + cp.pos(w - bhi)
            bandpen = p.band_weight * (p.weights @ outside)
        if math.isfinite(p.max_ramp):
            cons.append(cp.abs(dw) <= p.max_ramp)
        if p.norm == "sq":
            # Least squares compressed to nb rows (see solve()).
            self.R = cp.Parameter((nb, nb))
            self.r = cp.Parameter(nb)
            state = cp.sum_squares(self.R @ self.d + self.r)
            pen = p.lam * cp.sum_squares(dw) + bandpen
            self.prob = cp.Problem(cp.Minimize(self.scale * (state + pen)), cons)
        else:
            # The l1 residual cannot be compressed; a (K n x nb) Parameter would make every
            # re-solve map a large parameter tensor, slower than building the LP afresh.
            self.prob = None
            self.pen = p.lam * cp.norm1(dw) + bandpen
            self.cons = cons
        self.const = 0.0

    def solve(self, theta, Gs, e, delta):
        import cvxpy as cp

        p = self.p
        sw = np.sqrt(p.weights) if p.norm == "sq" else p.weights
        A = (Gs * sw[:, None, None]).reshape(-1, Gs.shape[2])
        b = (e * sw[:, None]).reshape(-1)
        self.theta.value = theta
        self.delta.value = delta
        if p.norm == "sq":
            # ||A d + b||^2 = ||R d + r||^2 + const from the normal equations H = A^T A =
            # U diag(s) U^T: R = diag(sqrt s) U^T, r = diag(1/sqrt s) U^T A^T b (directions with
            # s ~ 0 carry no cost). A thin QR of A would do the same, but LAPACK's QR of this
            # tall matrix was ~30x slower than the product on the shared machines.
            H = A.T @ A
            g = A.T @ b
            sv, U = np.linalg.eigh(H)
            good = sv > 1e-12 * max(sv.max(), 1e-300)
            root = np.sqrt(np.where(good, sv, 0.0))
            R = root[:, None] * U.T
            r = np.where(good, (U.T @ g) / np.where(good, root, 1.0), 0.0)
            self.R.value, self.r.value = R, r
            self.const = float(b @ b - r @ r)
        else:
            self.prob = cp.Problem(cp.Minimize(self.scale * (cp.norm1(A @ self.d + b)
                                                             + self.pen)), self.cons)
            self.const = 0.0
        try:
            with warnings.catch_warnings():
                # cvxpy's interval arithmetic multiplies 0 by inf on unbounded expressions;
                # the NaN it warns about is not used by the solve.
                warnings.filterwarnings("ignore", category=RuntimeWarning,
                                        module="cvxpy.utilities.bounds")
                self.prob.solve(solver=self.solver)
        except cp.error.SolverError as exc:
            raise ScheduleInfeasibleError(f"the SCP subproblem failed in {self.solver}: {exc}",
                                          binding="solver") from None
        if self.d.value is None or self.prob.status not in ("optimal", "optimal_inaccurate"):
            raise ScheduleInfeasibleError(f"the SCP subproblem is {self.prob.status} in "
                                          f"{self.solver}", binding="solver")
        model_cost = float(self.prob.value) / self.scale + self.const
        return np.asarray(self.d.value, dtype=float), model_cost


def _default_solver(norm: str) -> str:
    import cvxpy as cp

    have = cp.installed_solvers()
    # CLARABEL for both norms: for the l1 LPs it is as quick as HIGHS here, and HiGHS prints a
    # banner on every solve.
    prefs = ("CLARABEL", "OSQP", "ECOS", "SCS") if norm == "sq" else ("CLARABEL", "HIGHS",
                                                                        "ECOS", "SCS")
    for s in prefs:
        if s in have:
            return s
    raise ValidationError(f"no convex solver found among cvxpy's installed solvers {have}")


def solve_scp(problem: ScheduleProblem, *, start=None, solver: str | None = None,
              tol: float = 1e-6, max_iter: int = 100, trust: float | None = None
              ) -> ScheduleResult:
    """Design a schedule by sequential convex programming (see the module docstring).

    Parameters
    ----------
    problem : ScheduleProblem
    start : array_like or {"auto", "ramp", "levels"}, optional
        Feasible starting schedule (with ``dwell > 1`` averaged onto blocks of ``dwell``
        revolutions), or how to make one: ``"ramp"``, :func:`initial_schedule`; ``"levels"``,
        the exact level optimum (:func:`solve_milp`, only without a dwell); ``"auto"``
        (default, also for None), the cheaper of the two by the true cost. Accepted steps
        never raise the true cost, so SCP then ends no worse than the level optimum.
    solver : str, optional
        cvxpy solver for the subproblems; default CLARABEL.
    tol : float
        Stop when the subproblem predicts a decrease below ``tol * cost`` (relative), or the
        trust region shrinks below 1e-4 rpm.
    max_iter : int
        Subproblem solves at most.
    trust : float, optional
        Initial trust-region half-width, rpm; default a quarter of the allowed speed span.

    Returns
    -------
    ScheduleResult
        Reached or not (``result.reached``): the solver never diagnoses an unreached target;
        :func:`drumctl.schedule.design_schedule` does.

    Notes
    -----
    With ``dwell > 1`` the speed may change only at multiples of ``dwell`` revolutions (blocks),
    a restriction of the minimum-dwell set that keeps the subproblem convex; the MILP imposes the
    exact minimum dwell.
    """
    p = check_problem(problem)
    tol = check_finite("tol", tol)
    if not tol > 0:
        raise ValidationError(f"tol = {tol!r} is not allowed: a relative tolerance > 0")
    check_integer("max_iter", max_iter, 1)
    solver = solver or _default_solver(p.norm)
    t0 = time.perf_counter()
    lo, hi = p.bounds
    span = hi - lo
    B = _blocks(p.horizon, p.dwell)
    counts = B.sum(axis=0)
    if start is None or isinstance(start, str):
        mode = "auto" if start is None else start
        if mode not in ("auto", "ramp", "levels"):
            raise ValidationError(f"start = {start!r} is not allowed: 'auto', 'ramp', "
                                  "'levels' or a schedule")
        if mode == "levels" and p.dwell > 1:
            raise ValidationError("start = 'levels' needs dwell = 1: the level optimum's "
                                  "switching times need not fit the SCP's dwell blocks")
        cands = [] if mode == "levels" else [initial_schedule(p)]
        if mode != "ramp" and p.dwell == 1:
            inside = [r for r in p.model.rpms if lo - 1e-9 <= r <= hi + 1e-9]
            if inside:
                try:
                    cands.append(solve_milp(p, time_limit=_SEED_SECONDS,
                                            node_limit=_SEED_NODES).rpm)
                except ScheduleInfeasibleError:
                    if mode == "levels":
                        raise
            elif mode == "levels":
                raise ValidationError(f"start = 'levels': no identified speed lies inside "
                                      f"bounds {p.bounds}")
        s0 = min(cands, key=p.cost)
        theta = (B.T @ s0) / counts
    else:
        s = np.asarray(start, dtype=float)
        if s.shape != (p.horizon,):
            raise ValidationError(f"start has shape {s.shape}; ({p.horizon},) is required")
        theta = (B.T @ s) / counts
        bad = p.violations(B @ theta)
        if bad:
            raise ValidationError(f"start is not a feasible schedule: {'; '.join(bad)}")
    delta = 0.25 * span if trust is None else check_finite("trust", trust)
    if span == 0:
        return evaluate(p, B @ theta, method="scp", seconds=time.perf_counter() - t0)
    rpm = B @ theta
    X = p.simulate(rpm)
    J = p.cost(rpm, X)
    band = p.final_band if p.end_in_band else None
    if band is not None and not band[0] - 1e-9 <= rpm[-1] <= band[1] + 1e-9:
        band = None  # the start cannot get there: design without it, report unreached
    sub = _SCPSubproblem(p, B, solver, 1.0 / max(J, 1e-300), band)
    history = [J]
    converged = False
    it = 0
    while it < max_iter:
        it += 1
        Gs = _sensitivity(p, rpm, X, B)
        e = p.errors(X)[1:]
        d, Jmodel = sub.solve(theta, Gs, e, delta)
        pred = J - Jmodel
        if pred <= tol * J:
            converged = True
            break
        theta_new = np.clip(theta + d, lo, hi)
        rpm_new = B @ theta_new
        X_new = p.simulate(rpm_new)
        J_new = p.cost(rpm_new, X_new)
        rho = (J - J_new) / pred
        step = float(np.abs(d).max())
        if rho > 1e-2 and J_new < J:
            theta, rpm, X, J = theta_new, rpm_new, X_new, J_new
            history.append(J)
            if rho > 0.75 and step > 0.9 * delta:
                delta = min(2.0 * delta, span)
            elif rho < 0.25:
                delta = 0.5 * delta
        else:
            delta = 0.25 * min(delta, step)
        if delta < 1e-4:
            converged = True
            break
    return evaluate(p, rpm, method="scp", iterations=it, seconds=time.perf_counter() - t0,
                    converged=converged, history=history)
