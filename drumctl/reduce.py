"""Deviation coordinates and discrete-time balanced truncation for linearised drum models.

A column-stochastic ``A = P(w)`` has the eigenvalue 1 (mass is conserved), so the raw model is
only marginally stable: gramians do not exist, ``dlqr`` finds it unstabilisable and
python-control's ``balred`` (continuous time only) does not apply. Two steps fix this:

1. :func:`deviation_system` removes what cannot move. Cells that are isolated self-loops
   (``A[:, i] = e_i``, no inflow, no input: cells the bed never visited at that speed) are
   dropped; on the remaining cells the deviation ``S - S̄`` sums to zero, and the sum-zero
   subspace ``1^⊥`` is invariant under a column-stochastic matrix, so the model is written in an
   orthonormal basis ``V`` of ``1^⊥`` (``A_d = V^T A V``). That removes one eigenvalue 1; for an
   ergodic bed the result is asymptotically stable. The transfer function is unchanged.
2. :func:`balanced_truncation` reduces the asymptotically stable part by the square-root
   balanced truncation method with discrete Lyapunov gramians
   (``scipy.linalg.solve_discrete_lyapunov``) and returns the standard bound
   ``||G - G_r||_inf <= 2 * sum(discarded Hankel singular values)``. Modes on (or within
   ``tol`` of) the unit circle that remain (a chain with several closed classes) are split off
   with an ordered Schur form and a Sylvester equation and kept exactly; they add no error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drumctl.errors import ValidationError, is_integer


@dataclass(frozen=True)
class DeviationSystem:
    """A linear model in deviation coordinates on the sum-zero subspace of its live cells.

    Attributes
    ----------
    A, B, C : ndarray
        ``(r, r)``, ``(r, m)``, ``(p, r)`` with ``r = n_live - 1``.
    basis : ndarray, shape (n_live, r)
        Orthonormal basis of ``1^⊥`` on the live cells: a deviation ``dS`` (sum zero, zero on
        dropped cells) is ``dS[live] = basis @ z``.
    live : ndarray of bool, shape (n,)
        Cells kept (not isolated self-loops).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    basis: np.ndarray
    live: np.ndarray

    def to_cells(self, z) -> np.ndarray:
        """Map deviation coordinates z (r,) or (r, k) back to cell deviations (n,) or (n, k).

        Parameters
        ----------
        z : array_like, shape (r,) or (r, k)
            Deviation coordinates.
        """
        z = np.asarray(z, dtype=float)
        out = np.zeros((self.live.size,) + z.shape[1:])
        out[self.live] = self.basis @ z
        return out

    def from_cells(self, dS) -> np.ndarray:
        """Deviation coordinates of a cell deviation (sum zero).

        Parameters
        ----------
        dS : array_like, shape (n,)
            A cell deviation (sum zero, zero on dropped cells).
        """
        dS = np.asarray(dS, dtype=float)
        return self.basis.T @ dS[self.live]


def _as_matrices(A, B, C):
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValidationError(f"A has shape {A.shape}; a square (n, n) matrix is required")
    n = A.shape[0]
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B[:, None]
    if B.ndim != 2 or B.shape[0] != n:
        raise ValidationError(f"B has shape {B.shape}; ({n}, m) is required")
    C = np.eye(n) if C is None else np.asarray(C, dtype=float)
    if C.ndim == 1:
        C = C[None, :]
    if C.ndim != 2 or C.shape[1] != n:
        raise ValidationError(f"C has shape {C.shape}; (p, {n}) is required")
    for name, M in (("A", A), ("B", B), ("C", C)):
        if not np.all(np.isfinite(M)):
            raise ValidationError(f"{name} has non-finite entries")
    return A, B, C


def sum_zero_basis(n: int) -> np.ndarray:
    """Orthonormal basis (n, n-1) of the vectors in R^n whose entries sum to zero.

    Parameters
    ----------
    n : int
        Dimension (>= 2).
    """
    if n < 2:
        raise ValidationError(f"n = {n}: a sum-zero basis needs at least 2 cells")
    # Householder reflection mapping e_1 to 1/sqrt(n): its other columns span 1^⊥.
    v = np.full(n, 1.0 / np.sqrt(n))
    v[0] -= 1.0
    H = np.eye(n) - 2.0 * np.outer(v, v) / (v @ v)
    return H[:, 1:]


def deviation_system(A, B, C=None, *, tol: float = 1e-10) -> DeviationSystem:
    """Write ``x+ = A x + B u, y = C x`` on the sum-zero subspace of its live cells.

    Parameters
    ----------
    A : array_like, shape (n, n)
        Column-stochastic ``P[to, from]``.
    B : array_like, shape (n,) or (n, m)
        Input matrix whose columns sum to zero (e.g. ``dP/dw @ S̄``).
    C : array_like, shape (p, n), optional
        Output matrix (default: every cell).
    tol : float
        Tolerance for the column sums of A and B.

    Returns
    -------
    DeviationSystem

    Raises
    ------
    ValidationError
        If A is not column-stochastic or B has columns that do not sum to zero (the input
        would create or destroy particles).
    """
    A, B, C = _as_matrices(A, B, C)
    if np.abs(A.sum(axis=0) - 1.0).max() > 1e-8 or A.min() < -1e-12:
        raise ValidationError("A is not column-stochastic (columns of P[to, from] must be >= 0 "
                              "and sum to 1)")
    if B.size and np.abs(B.sum(axis=0)).max() > max(tol, 1e-9 * np.abs(B).max()):
        raise ValidationError(f"B columns sum to {B.sum(axis=0)}; they must sum to 0 so that the "
                              "input conserves particles")
    n = A.shape[0]
    off = A - np.diag(np.diag(A))
    isolated = (np.diag(A) == 1.0) & ~off.any(axis=0) & ~off.any(axis=1) & ~B.any(axis=1)
    live = ~isolated
    idx = np.flatnonzero(live)
    if idx.size < 2:
        raise ValidationError(f"only {idx.size} of {n} cells take part in the dynamics; a "
                              "deviation model needs at least 2")
    V = sum_zero_basis(idx.size)
    AL = A[np.ix_(idx, idx)]
    return DeviationSystem(A=V.T @ AL @ V, B=V.T @ B[idx], C=C[:, idx] @ V, basis=V, live=live)


@dataclass(frozen=True)
class ReducedSystem:
    """Result of :func:`balanced_truncation`.

    Attributes
    ----------
    A, B, C, D : ndarray
        The reduced model; its first ``order - n_marginal`` states are the balanced truncation
        of the stable part, the last ``n_marginal`` the exactly kept marginal modes.
    hsv : ndarray
        Hankel singular values of the stable part, descending.
    error_bound : float
        ``2 * sum(hsv[r:])``: bound on the H-infinity norm of the error.
    n_marginal : int
        Modes with ``|lambda| >= 1 - tol`` kept exactly.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    hsv: np.ndarray
    error_bound: float
    n_marginal: int

    @property
    def order(self) -> int:
        return self.A.shape[0]

    def statespace(self):
        """The reduced model as ``control.StateSpace(..., dt=1)``."""
        import control

        return control.StateSpace(self.A, self.B, self.C, self.D, dt=1)


def _psd_factor(W: np.ndarray) -> np.ndarray:
    """L with W ≈ L L^T for a symmetric positive semidefinite W (eigenvalues clipped at 0)."""
    W = 0.5 * (W + W.T)
    lam, U = np.linalg.eigh(W)
    return U * np.sqrt(np.clip(lam, 0.0, None))[None, :]


def split_marginal(A, B, C, *, tol: float = 1e-9):
    """Separate modes with ``|lambda| >= 1 - tol`` from the stable ones.

    Returns ``(As, Bs, Cs), (Am, Bm, Cm)`` whose transfer functions add up to the original.

    Parameters
    ----------
    A, B, C : ndarray
        A discrete-time model.
    tol : float
        Modes with ``|lambda| >= 1 - tol`` count as marginal.
    """
    from scipy.linalg import schur, solve_sylvester

    lam = np.linalg.eigvals(A)
    n_m = int(np.sum(np.abs(lam) >= 1.0 - tol))
    if n_m == 0:
        return (A, B, C), (np.zeros((0, 0)), np.zeros((0, B.shape[1])),
                           np.zeros((C.shape[0], 0)))
    T, Z, sdim = schur(A, output="real", sort=lambda re, im: np.hypot(re, im) < 1.0 - tol)
    k = sdim  # leading block: stable
    T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
    # Decouple: [[I, X], [0, I]] removes T12 when T11 X - X T22 = -T12.
    X = solve_sylvester(T11, -T22, -T12)
    Bz = Z.T @ B
    Cz = C @ Z
    Bs = Bz[:k] - X @ Bz[k:]
    Cs = Cz[:, :k]
    Bm = Bz[k:]
    Cm = Cz[:, :k] @ X + Cz[:, k:]
    return (T11, Bs, Cs), (T22, Bm, Cm)


def balanced_truncation(A, B, C=None, D=None, r: int = 10, *, tol: float = 1e-9
                        ) -> ReducedSystem:
    """Discrete-time balanced truncation to ``r`` stable states, with its error bound.

    Parameters
    ----------
    A, B, C, D : array_like
        A discrete-time model (e.g. from :func:`deviation_system`). D defaults to zero.
    r : int
        States kept from the stable part (0 <= r <= its order).
    tol : float
        Modes with ``|lambda| >= 1 - tol`` are kept exactly, not reduced.

    Returns
    -------
    ReducedSystem
        ``error_bound = 2 * sum(hsv[r:])`` bounds ``max_theta ||G(e^{i theta}) -
        G_r(e^{i theta})||_2`` (Enns 1984; Al-Saggaf & Franklin 1987 for discrete time).
    """
    from scipy.linalg import solve_discrete_lyapunov

    A, B, C = _as_matrices(A, B, C)
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else np.atleast_2d(
        np.asarray(D, dtype=float))
    if D.shape != (C.shape[0], B.shape[1]):
        raise ValidationError(f"D has shape {D.shape}; {(C.shape[0], B.shape[1])} is required")
    (As, Bs, Cs), (Am, Bm, Cm) = split_marginal(A, B, C, tol=tol)
    ns = As.shape[0]
    if not is_integer(r) or not 0 <= r <= ns:
        raise ValidationError(f"r = {r!r} is not allowed: an integer in [0, {ns}] (the order of "
                              f"the stable part; {Am.shape[0]} marginal modes are kept as well)")
    if ns == 0:
        return ReducedSystem(Am, Bm, Cm, D, np.zeros(0), 0.0, Am.shape[0])
    # solve_discrete_lyapunov(a, q) solves a X a^H - X + q = 0.
    Wc = solve_discrete_lyapunov(As, Bs @ Bs.T)
    Wo = solve_discrete_lyapunov(As.T, Cs.T @ Cs)
    Lc = _psd_factor(Wc)
    Lo = _psd_factor(Wo)
    U, hsv, Vt = np.linalg.svd(Lo.T @ Lc)
    if r > 0 and hsv[r - 1] <= hsv[0] * 1e-14:
        n_min = int(np.sum(hsv > hsv[0] * 1e-14))
        raise ValidationError(f"r = {r} exceeds the numerically minimal order {n_min} of the "
                              "stable part (its Hankel singular values vanish beyond it)")
    s = 1.0 / np.sqrt(hsv[:r])
    T = Lc @ Vt[:r].T * s[None, :]          # n x r
    Ti = (s[:, None] * U[:, :r].T) @ Lo.T  # r x n
    Ar = Ti @ As @ T
    Br = Ti @ Bs
    Cr = Cs @ T
    nm = Am.shape[0]
    A_out = np.zeros((r + nm, r + nm))
    A_out[:r, :r] = Ar
    A_out[r:, r:] = Am
    return ReducedSystem(A=A_out, B=np.vstack([Br, Bm]), C=np.hstack([Cr, Cm]), D=D,
                         hsv=hsv, error_bound=float(2.0 * hsv[r:].sum()), n_marginal=nm)


def frequency_response(A, B, C, D=None, thetas=None) -> np.ndarray:
    """``G(e^{i theta}) = C (e^{i theta} I - A)^{-1} B + D`` on a grid: (len(thetas), p, m).

    Parameters
    ----------
    A, B, C : array_like
        The model.
    D : array_like, optional
        Feed-through (default zero).
    thetas : array_like, optional
        Frequencies, rad per step (default 512 points on [0, pi]).
    """
    A, B, C = _as_matrices(A, B, C)
    thetas = np.linspace(0.0, np.pi, 512) if thetas is None else np.asarray(thetas, float)
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else np.atleast_2d(D)
    n = A.shape[0]
    out = np.empty((thetas.size, C.shape[0], B.shape[1]), dtype=complex)
    eye = np.eye(n)
    for q, th in enumerate(thetas):
        out[q] = C @ np.linalg.solve(np.exp(1j * th) * eye - A, B) + D
    return out


def hinf_on_grid(G: np.ndarray) -> float:
    """Largest singular value of a frequency response (from :func:`frequency_response`).

    Parameters
    ----------
    G : ndarray, shape (q, p, m)
        A frequency response.
    """
    return float(np.linalg.svd(G, compute_uv=False).max())
