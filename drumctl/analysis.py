"""Analysis of a Markov operator P (column-stochastic, ``P[to, from]``).

* Dynamic modes (paper eqs. 9-15): eigenvalues ``lambda_i = r_i exp(j omega_i)`` of P, with
  ``r_i = |lambda_i|`` and ``omega_i = atan2(Im, Re)`` in ``[-pi, pi]`` (a normalised frequency:
  radians per step, i.e. per drum revolution at the default lag).
* Collective dynamics index (eq. 19): ``CDI = sum_i r_i |omega_i|``.
* Spatial modes (eqs. 20-26): SVD of ``P - I``; ``u_1`` is the dominant pattern of net particle
  movement per step.
* Stationary distribution (GTH elimination), second-largest eigenvalue modulus, mixing time, and
  propagation ``S_k = P^k S_0``.

This is the array layer under the models: it takes bare matrices and never imports a model
(:mod:`drumctl.markov`, :mod:`drumctl.surrogate` build on it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from drumctl.errors import ValidationError, is_integer
from drumctl.stochastic import check_distribution, check_stochastic, tv_distance


def _as_matrix(P, name: str = "P", stochastic: bool = True) -> np.ndarray:
    A = np.asarray(P)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] < 1:
        raise ValidationError(f"{name} has shape {A.shape}; a square (n, n) matrix is required")
    if A.dtype.kind not in "iuf":
        raise ValidationError(f"{name} has dtype {A.dtype}; a real matrix is required")
    A = np.asarray(A, dtype=float)
    if stochastic:
        check_stochastic(A, name, atol=1e-6)
    elif not np.all(np.isfinite(A)):
        raise ValidationError(f"{name} holds non-finite entries")
    return A


# ---------------------------------------------------------------------- eigen modes
@dataclass(frozen=True, eq=False)
class EigenModes:
    """Eigen-decomposition of P, sorted by decreasing ``r`` (ties: increasing ``|omega|``, then
    positive ``omega`` before negative).

    Attributes
    ----------
    values : ndarray of complex, shape (n,)
    r : ndarray, shape (n,)
        Magnitudes ``|lambda|`` (eq. 13).
    omega : ndarray, shape (n,)
        Normalised frequencies in ``[-pi, pi]`` (eq. 14); an exactly real negative eigenvalue
        has ``omega = pi``.
    vectors : ndarray of complex, shape (n, n)
        Right eigenvectors as columns, unit 2-norm.
    left : ndarray of complex, shape (n, n)
        Left eigenvectors as columns, unit 2-norm.
    condition : ndarray, shape (n,)
        Eigenvalue condition numbers ``1 / |y_i^H x_i|`` (>= 1; 1 for a normal matrix; huge
        near a defective matrix, where eigenvalues move like ``eps**(1/m)``).
    """

    values: np.ndarray
    r: np.ndarray
    omega: np.ndarray
    vectors: np.ndarray
    left: np.ndarray
    condition: np.ndarray


def _frequencies(values: np.ndarray) -> np.ndarray:
    om = np.arctan2(values.imag, values.real)
    # atan2(-0.0, x < 0) = -pi: report real negative eigenvalues as +pi, the paper's convention.
    om[(values.imag == 0.0) & (values.real < 0.0)] = np.pi
    return om


def _order(r: np.ndarray, omega: np.ndarray) -> np.ndarray:
    # Round r so that the two members of a conjugate pair (equal up to rounding) sort together.
    key_r = np.round(r, 12)
    return np.lexsort((-omega, np.round(np.abs(omega), 12), -key_r))


def eigen_modes(P) -> EigenModes:
    """Dynamic modes of P with eigenvectors and condition numbers (eqs. 9-15).

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic matrix.
    """
    import scipy.linalg

    A = _as_matrix(P)
    w, vl, vr = scipy.linalg.eig(A, left=True, right=True)
    if not np.all(np.isfinite(w)):
        raise ValidationError("the eigenvalues of P are not finite (LAPACK failed)")
    r = np.abs(w)
    om = _frequencies(w)
    idx = _order(r, om)
    w, r, om, vl, vr = w[idx], r[idx], om[idx], vl[:, idx], vr[:, idx]
    vr = vr / np.linalg.norm(vr, axis=0)
    vl = vl / np.linalg.norm(vl, axis=0)
    dots = np.abs(np.einsum("ij,ij->j", vl.conj(), vr))
    with np.errstate(divide="ignore"):
        cond = np.where(dots > 0, 1.0 / dots, np.inf)
    return EigenModes(w, r, om, vr, vl, cond)


def modes(P, vectors: bool = False):
    """Magnitudes and normalised frequencies of the eigenvalues of P (eqs. 12-15), sorted.

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    vectors : bool
        Also return the right eigenvectors.

    Returns
    -------
    r, omega : ndarray, shape (n,)
        Sorted by decreasing ``r`` (see :class:`EigenModes`).
    V : ndarray of complex, shape (n, n)
        Only with ``vectors=True``: the right eigenvectors as columns, in the same order.
    """
    if vectors:
        m = eigen_modes(P)
        return m.r, m.omega, m.vectors
    A = _as_matrix(P)
    w = np.linalg.eigvals(A)
    r, om = np.abs(w), _frequencies(w)
    idx = _order(r, om)
    return r[idx], om[idx]


def cdi(P, r_min: float = 0.0) -> float:
    """Collective dynamics index ``CDI = sum_i r_i |omega_i|`` (paper eq. 19).

    It is order-free (a sum over all modes), so it does not depend on how the modes are sorted
    or how the cells are numbered. Identity: 0; a two-cell flip: pi; an n-cycle:
    ``sum_k |2 pi k / n|`` over ``k = -(n-1)//2 .. n//2``.

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    r_min : float
        Sum only modes with ``r > r_min`` (0: the paper's CDI). With ``r_min`` set to the
        noise radius of an estimated P (:meth:`drumctl.markov.TransitionModel.noise_radius`)
        this is the *resolved* CDI, which leaves out modes that sampling noise makes up.
    """
    A = _as_matrix(P)
    return float(cdi_from_eigenvalues(np.linalg.eigvals(A), r_min))


def cdi_from_eigenvalues(w, r_min: float = 0.0):
    """CDI ``sum_i r_i |omega_i|`` of given eigenvalues (the last axis holds one spectrum).

    Parameters
    ----------
    w : array_like of complex, shape (..., n)
        Eigenvalues, e.g. of a stack of posterior samples of P.
    r_min : float
        Sum only modes with ``r > r_min`` (see :func:`cdi`).
    """
    w = np.asarray(w)
    r = np.abs(w)
    om = np.arctan2(w.imag, w.real)
    return np.sum(np.where(r > r_min, r * np.abs(om), 0.0), axis=-1)


def cdi_many(Ps, r_min: float = 0.0) -> np.ndarray:
    """CDI of a stack of matrices, shape (m, n, n) -> (m,) (one batched LAPACK call).

    Parameters
    ----------
    Ps : array_like, shape (m, n, n)
        Finite matrices.
    r_min : float
        Sum only modes with ``r > r_min`` (see :func:`cdi`).
    """
    A = np.asarray(Ps, dtype=float)
    if A.ndim != 3 or A.shape[1] != A.shape[2]:
        raise ValidationError(f"Ps has shape {A.shape}; (m, n, n) is required")
    if not np.all(np.isfinite(A)):
        raise ValidationError("Ps holds NaN or infinite entries; finite matrices are required")
    return cdi_from_eigenvalues(np.linalg.eigvals(A), r_min)


# ---------------------------------------------------------------------- spatial modes
def _fix_signs(U: np.ndarray) -> np.ndarray:
    """Make the largest-magnitude entry of every column positive (first one among ties)."""
    U = U.copy()
    mag = np.abs(U)
    for j in range(U.shape[1]):
        col = mag[:, j]
        top = col.max()
        if top == 0.0:
            continue
        i = int(np.flatnonzero(col >= top * (1.0 - 1e-9))[0])
        if U[i, j] < 0:
            U[:, j] = -U[:, j]
    return U


def spatial_modes(P, right: bool = False):
    """SVD of ``P - I`` (paper eqs. 20-26).

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    right : bool
        Also return the right singular vectors.

    Returns
    -------
    sigma : ndarray, shape (n,)
        Singular values, decreasing.
    U : ndarray, shape (n, n)
        Left singular vectors as columns; ``U[:, 0]`` is ``u_1``, the pattern of net movement
        for the largest change. Sign convention: the entry of largest magnitude of each column
        is positive (the first such entry when several tie).
    X : ndarray, shape (n, n)
        Only with ``right=True``: right singular vectors as columns, signs matched to ``U`` so
        that ``P - I = U diag(sigma) X.T``.

    Notes
    -----
    The columns of ``P - I`` sum to zero, so every ``u_i`` with ``sigma_i > 0`` sums to zero:
    positive entries are cells particles move into, negative ones cells they leave.
    """
    A = _as_matrix(P)
    D = A - np.eye(A.shape[0])
    U, s, Xt = np.linalg.svd(D)
    Uf = _fix_signs(U)
    if not right:
        return s, Uf
    flip = np.sign(np.sum(Uf * U, axis=0))
    return s, Uf, (Xt.T * flip)


def singular_values(P) -> np.ndarray:
    """Singular values of ``P - I``, decreasing (no vectors: cheap enough for posteriors).

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    """
    A = _as_matrix(P)
    return np.linalg.svd(A - np.eye(A.shape[0]), compute_uv=False)


def u1(P) -> np.ndarray:
    """The dominant spatial pattern ``u_1`` (first column of :func:`spatial_modes`).

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    """
    return spatial_modes(P)[1][:, 0]


# ---------------------------------------------------------------------- stationary etc.
def isolated_states(P) -> np.ndarray:
    """Bool (n,): states with a pure self-loop and no transition into them from elsewhere.

    These are the unvisited cells of an identified model; they are left out of the stationary
    distribution, SLEM and mixing time.

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    """
    A = _as_matrix(P)
    off = A - np.diag(np.diag(A))
    return (off.sum(axis=0) == 0.0) & (off.sum(axis=1) == 0.0)


def closed_classes(P) -> list[np.ndarray]:
    """The closed (recurrent) communicating classes of P, as arrays of state indices.

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    """
    from scipy.sparse.csgraph import connected_components

    A = _as_matrix(P)
    # edge from -> to where P[to, from] > 0; csgraph reads M[i, j] as an edge i -> j
    n_comp, label = connected_components(A.T > 0, directed=True, connection="strong")
    out = []
    for c in range(n_comp):
        members = np.flatnonzero(label == c)
        others = np.ones(A.shape[0], dtype=bool)
        others[members] = False
        if not np.any(A[np.ix_(others, members)] > 0):
            out.append(members)
    return out


@njit(cache=True)
def _gth_kernel(A, x):
    """GTH elimination on a row-stochastic irreducible A (overwritten); stationary row in x."""
    n = A.shape[0]
    for k in range(n - 1, 0, -1):
        scale = 0.0
        for j in range(k):
            scale += A[k, j]
        if scale <= 0.0:
            scale = 1e-300  # only reached for a numerically reducible class
        for i in range(k):
            A[i, k] /= scale
        for i in range(k):
            aik = A[i, k]
            if aik != 0.0:
                for j in range(k):
                    A[i, j] += aik * A[k, j]
    x[0] = 1.0
    for k in range(1, n):
        s = 0.0
        for i in range(k):
            s += x[i] * A[i, k]
        x[k] = s
    tot = 0.0
    for k in range(n):
        tot += x[k]
    for k in range(n):
        x[k] /= tot


def _gth(P_block: np.ndarray) -> np.ndarray:
    A = np.ascontiguousarray(P_block.T, dtype=float)  # row-stochastic for the elimination
    x = np.empty(A.shape[0])
    if A.shape[0] == 1:
        return np.ones(1)
    _gth_kernel(A, x)
    return x


def stationary_distribution(P, S0=None) -> np.ndarray:
    """Stationary distribution pi with ``P @ pi = pi``, ``sum(pi) = 1``.

    Computed by Grassmann-Taksar-Heyman elimination (subtraction-free, hence accurate even for
    nearly decoupled chains) on the closed class of P.

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    S0 : array_like, shape (n,), optional
        Needed only when P has several closed classes (besides isolated unvisited cells): the
        result is then the long-run limit from ``S0``, each class weighted by the probability of
        ending in it.

    Raises
    ------
    ValidationError
        If the chain has several closed classes and no ``S0`` is given.
    """
    A = _as_matrix(P)
    n = A.shape[0]
    classes = closed_classes(A)
    iso = isolated_states(A)
    if S0 is None:
        keep = [c for c in classes if not (c.size == 1 and iso[c[0]])]
        if not keep:  # only isolated states: P is the identity on them
            keep = classes
            if len(keep) > 1:
                raise ValidationError(
                    f"P has {len(keep)} isolated states and nothing else (the identity): every "
                    "distribution is stationary; pass S0")
        if len(keep) > 1:
            raise ValidationError(
                f"P has {len(keep)} closed classes (sizes {[int(c.size) for c in keep]}), so the "
                "stationary distribution is not unique; pass S0 to get the long-run limit from "
                "a start distribution")
        pi = np.zeros(n)
        pi[keep[0]] = _gth(A[np.ix_(keep[0], keep[0])])
        return pi
    s0 = check_distribution(S0, n, "S0", normalised=False)
    s0 = s0 / s0.sum()
    absorb = _absorption(A, classes)  # (n_classes, n): probability of ending in class c
    pi = np.zeros(n)
    for c, members in enumerate(classes):
        weight = float(absorb[c] @ s0)
        if weight > 0:
            pi[members] += weight * _gth(A[np.ix_(members, members)])
    return pi / pi.sum()


def largest_connected_set(C, weights=None) -> np.ndarray:
    """States of the largest strongly connected set of the transition graph ``C > 0``.

    Parameters
    ----------
    C : array_like, shape (n, n)
        Counts (or probabilities) ``C[to, from]``; an edge wherever an entry is positive.
    weights : array_like, shape (n,), optional
        Size of a set = the sum of its states' weights (e.g. the occupation of the cells);
        default: the number of states.

    Returns
    -------
    ndarray of int
        The states of the heaviest set (the first on a tie), sorted.
    """
    from scipy.sparse.csgraph import connected_components

    A = np.asarray(C)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValidationError(f"C has shape {A.shape}; a square (n, n) matrix is required")
    _, label = connected_components(A > 0, directed=True, connection="strong")
    w = np.ones(A.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (A.shape[0],):
        raise ValidationError(f"weights has shape {w.shape}; ({A.shape[0]},) is required")
    size = np.bincount(label, weights=w, minlength=label.max() + 1)
    return np.flatnonzero(label == int(np.argmax(size)))


def connected_stationary(P, C, weights=None) -> np.ndarray:
    """Stationary distribution of ``P`` on the largest strongly connected set of ``C``.

    An estimated P can have traps: a cell some particle entered in the last revolution of the
    data and never left keeps its self-loop, is absorbing, and the long-run limit of the whole
    chain then drains into it. As in Markov-state-model practice, P is restricted to the
    largest strongly connected set of counted transitions (:func:`largest_connected_set`), its
    columns renormalised, and the result embedded in all states (zero elsewhere).

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    C : array_like, shape (n, n)
        The counts P was estimated from, ``C[to, from]``.
    weights : array_like, shape (n,), optional
        Which set is largest (see :func:`largest_connected_set`).
    """
    A = _as_matrix(P)
    keep = largest_connected_set(C, weights)
    B = A[np.ix_(keep, keep)]
    out = np.zeros(A.shape[0])
    out[keep] = stationary_distribution(B / B.sum(axis=0, keepdims=True))
    return out


def _absorption(A: np.ndarray, classes) -> np.ndarray:
    n = A.shape[0]
    recurrent = np.zeros(n, dtype=bool)
    for c in classes:
        recurrent[c] = True
    trans = np.flatnonzero(~recurrent)
    out = np.zeros((len(classes), n))
    for c, members in enumerate(classes):
        out[c, members] = 1.0
    if trans.size:
        Q = A[np.ix_(trans, trans)]  # Q[to, from] among transient states
        M = np.eye(trans.size) - Q
        for c, members in enumerate(classes):
            # one-step probability from each transient state straight into class c
            b = A[np.ix_(members, trans)].sum(axis=0)
            # h = b + h Q  (row vector), i.e. (I - Q)^T h^T = b^T
            out[c, trans] = np.linalg.solve(M.T, b)
    return out


def slem(P) -> float:
    """Second-largest eigenvalue modulus of P, leaving out isolated (unvisited) states.

    It is 1 for a chain with several closed classes or a periodic one, and sets the asymptotic
    rate ``slem**k`` at which ``S_k`` forgets ``S_0``.

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    """
    A = _as_matrix(P)
    keep = ~isolated_states(A)
    if keep.sum() < 2:
        return 0.0
    r = np.sort(np.abs(np.linalg.eigvals(A[np.ix_(keep, keep)])))[::-1]
    return float(r[1])


def mixing_time(P, tol: float = 0.01, method: str = "spectral", k_max: int = 100_000) -> float:
    """Steps (lags; revolutions by default) for the chain to forget its start.

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    tol : float
        Target in (0, 1).
    method : {"spectral", "tv"}
        ``"spectral"``: ``ln(1/tol) / -ln(slem)``, the steps for the slowest mode to decay by
        ``tol`` (asymptotic; ``inf`` when slem = 1; never below one step). ``"tv"``: the
        smallest k with ``max_j TV(P^k e_j, pi) <= tol`` over non-isolated start cells, by
        direct powers (``inf`` if not reached by ``k_max``).
    k_max : int
        Largest power tried by the ``"tv"`` method.
    """
    if not 0.0 < tol < 1.0:
        raise ValidationError(f"tol = {tol!r}; it must lie in (0, 1)")
    if method not in ("spectral", "tv"):
        raise ValidationError(f"method = {method!r}; use 'spectral' or 'tv'")
    A = _as_matrix(P)
    if method == "spectral":
        lam = slem(A)
        if lam >= 1.0 - 1e-15:
            return math.inf
        if lam <= tol:  # decayed within one step (a rank-one P has slem at rounding level)
            return 1.0
        return math.log(1.0 / tol) / -math.log(lam)
    keep = ~isolated_states(A)
    B = A[np.ix_(keep, keep)]
    try:
        pi = stationary_distribution(B)
    except ValidationError:
        return math.inf
    M = np.eye(B.shape[0])
    for k in range(1, int(k_max) + 1):
        M = _renormalise(B @ M)
        if tv_distance(M, np.broadcast_to(pi[:, None], M.shape), axis=0).max() <= tol:
            return float(k)
    return math.inf


def _renormalise(M: np.ndarray) -> np.ndarray:
    # Rounding makes products of stochastic matrices drift off the simplex; project back.
    np.maximum(M, 0.0, out=M)
    M /= M.sum(axis=0, keepdims=True)
    return M


def matrix_power(P, k: int) -> np.ndarray:
    """``P^k`` by repeated squaring, kept column-stochastic after every product.

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    k : int
        The power (>= 0).
    """
    A = _as_matrix(P)
    if not is_integer(k) or k < 0:
        raise ValidationError(f"k = {k!r}; a whole number of steps >= 0 is required")
    result = np.eye(A.shape[0])
    base = A.copy()
    k = int(k)
    while k:
        if k & 1:
            result = _renormalise(base @ result)
        k >>= 1
        if k:
            base = _renormalise(base @ base)
    return result


def propagate(P, S0, k: int) -> np.ndarray:
    """``S_k = P^k S_0``, a distribution with the mass of ``S_0`` for any k (tested to 1e6).

    Parameters
    ----------
    P : array_like, shape (n, n)
        Column-stochastic.
    S0 : array_like, shape (n,) or (n, m)
        Non-negative particle fractions (several columns propagate together).
    k : int
        Steps (>= 0).
    """
    A = _as_matrix(P)
    s0 = check_distribution(S0, A.shape[0], "S0", normalised=False)
    mass = s0.sum(axis=0)
    S = matrix_power(A, k) @ s0
    np.maximum(S, 0.0, out=S)
    return S * (mass / S.sum(axis=0))


def propagate_schedule(mats: np.ndarray, index: np.ndarray, S0: np.ndarray,
                       C: np.ndarray | None = None) -> np.ndarray:
    """S(k+1) = mats[index[k]] @ S(k) for k < K; returns S(0..K) or C @ S(0..K).

    Parameters
    ----------
    mats : ndarray, shape (u, n, n)
        The distinct column-stochastic matrices of a schedule.
    index : ndarray of int, shape (K,)
        Which matrix each step uses.
    S0 : ndarray, shape (n,) or (n, m)
        Start distribution(s), as columns.
    C : ndarray, shape (p, n), optional
        Output matrix: return ``C @ S`` instead of the states. With many distributions
        (m > n + p) the products of the schedule's matrices are formed once and applied to all
        of S0 in one product, which is cheaper than propagating every distribution.

    Returns
    -------
    ndarray, shape (K+1, n[, m]) or (K+1, p[, m])
    """
    K = index.size
    n = mats.shape[1]
    squeeze = S0.ndim == 1
    X = S0[:, None] if squeeze else S0
    m = X.shape[1]
    if C is not None and m > n + C.shape[0]:
        # Propagator path: G(k) = C P(k-1)...P(0) costs K(n^3 + p n^2) instead of K n^2 m, then
        # one matrix product applies all G(k) to all of S0.
        p = C.shape[0]
        G = np.empty((K + 1, p, n))
        G[0] = C
        Phi = np.eye(n)
        nxt = np.empty((n, n))
        for k in range(K):
            np.matmul(mats[index[k]], Phi, out=nxt)
            Phi, nxt = nxt, Phi
            np.matmul(C, Phi, out=G[k + 1])
        Y = (G.reshape(-1, n) @ X).reshape(K + 1, p, m)
        return Y[:, :, 0] if squeeze else Y
    out = np.empty((K + 1, n, m))
    out[0] = X
    for k in range(K):
        np.matmul(mats[index[k]], out[k], out=out[k + 1])
    if C is not None:
        out = np.matmul(C[None], out)
    return out[:, :, 0] if squeeze else out


def without_dead_ends(P: np.ndarray, left: np.ndarray) -> np.ndarray:
    """P without the moves into cells no particle was seen to leave (``~left``).

    The columns of the cells that were left are renormalised (a column that only led into such
    cells keeps a self-loop); the other cells keep their self-loop and become isolated.

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Column-stochastic.
    left : ndarray of bool, shape (n,)
        Cells some particle was seen to leave.
    """
    if left.all():
        return P
    out = np.array(P, dtype=float, copy=True)
    out[np.ix_(~left, left)] = 0.0
    total = out[:, left].sum(axis=0)
    cols = np.flatnonzero(left)
    empty = total <= 0.0
    out[cols[empty], cols[empty]] = 1.0
    total[empty] = 1.0
    out[:, cols] /= total
    return out


@dataclass(frozen=True, eq=False)
class SpeedAnalysis:
    """Eigen and spatial analysis of P at several speeds (:func:`speed_analysis`,
    :func:`drumctl.surrogate.along_speed`); arrays indexed by speed first.

    Attributes
    ----------
    rpm : ndarray, shape (q,)
    cdi : ndarray, shape (q,)
        Collective dynamics index ``sum_i r_i |omega_i|``.
    r, omega : ndarray, shape (q, n)
        Mode magnitudes and normalised frequencies, sorted as :func:`drumctl.analysis.modes`.
    sigma1 : ndarray, shape (q,)
        Largest singular value of ``P - I``.
    u1 : ndarray, shape (q, n)
        Its left singular vector (sign: largest entry positive).
    method : str
    """

    rpm: np.ndarray
    cdi: np.ndarray
    r: np.ndarray
    omega: np.ndarray
    sigma1: np.ndarray
    u1: np.ndarray
    method: str


def speed_analysis(rpm, Ps, method: str = "") -> SpeedAnalysis:
    """CDI, modes, ``sigma_1`` and ``u_1`` of a stack of matrices, one per speed.

    Parameters
    ----------
    rpm : array_like, shape (q,)
        The speeds.
    Ps : array_like, shape (q, n, n)
        Column-stochastic P at each speed.
    method : str
        The interpolation rule the matrices came from (recorded).
    """
    w = np.asarray(rpm, dtype=float)
    Ps = np.asarray(Ps, dtype=float)
    if Ps.ndim != 3 or Ps.shape[0] != w.size:
        raise ValidationError(f"Ps has shape {Ps.shape}; ({w.size}, n, n) is required (one "
                              "matrix per speed)")
    r = np.empty((w.size, Ps.shape[1]))
    om = np.empty_like(r)
    u = np.empty_like(r)
    sigma1 = np.empty(w.size)
    for q, P in enumerate(Ps):
        r[q], om[q] = modes(P)
        sig, U = spatial_modes(P)
        sigma1[q], u[q] = sig[0], U[:, 0]
    return SpeedAnalysis(rpm=w, cdi=cdi_many(Ps), r=r, omega=om, sigma1=sigma1, u1=u,
                         method=method)
