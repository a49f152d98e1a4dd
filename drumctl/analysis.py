"""Analysis of a Markov operator P (column-stochastic, ``P[to, from]``).

* Dynamic modes (paper eqs. 9-15): eigenvalues ``lambda_i = r_i exp(j omega_i)`` of P, with
  ``r_i = |lambda_i|`` and ``omega_i = atan2(Im, Re)`` in ``[-pi, pi]`` (a normalised frequency:
  radians per step, i.e. per drum revolution at the default lag).
* Collective dynamics index (eq. 19): ``CDI = sum_i r_i |omega_i|``.
* Spatial modes (eqs. 20-26): SVD of ``P - I``; ``u_1`` is the dominant pattern of net particle
  movement per step.
* Stationary distribution (GTH elimination), second-largest eigenvalue modulus, mixing time, and
  propagation ``S_k = P^k S_0``.
* The paper's regime table as speed bands (:func:`regime_bands`), a reference for plots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from drumctl.errors import ValidationError

REGIMES = ("rolling", "cascading", "cataracting", "centrifuging")

# The paper's regime table for its drum (D = 100 mm, 2000 particles of 3 mm, 35 % fill), rpm.
PAPER_REGIME_RPM = (("rolling", 0.0, 120.0), ("cascading", 120.0, 180.0),
                    ("cataracting", 180.0, 230.0), ("centrifuging", 230.0, math.inf))


def _as_matrix(P, name: str = "P", stochastic: bool = True) -> np.ndarray:
    A = np.asarray(P)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] < 1:
        raise ValidationError(f"{name} has shape {A.shape}; a square (n, n) matrix is required")
    if A.dtype.kind not in "iuf":
        raise ValidationError(f"{name} has dtype {A.dtype}; a real matrix is required")
    A = np.asarray(A, dtype=float)
    if stochastic:
        from drumctl.markov import check_stochastic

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
    return float(_cdi_from_eigs(np.linalg.eigvals(A), r_min))


def _cdi_from_eigs(w, r_min=0.0):
    r = np.abs(w)
    om = np.arctan2(w.imag, w.real)
    return np.sum(np.where(r > r_min, r * np.abs(om), 0.0), axis=-1)


def cdi_many(Ps, r_min: float = 0.0) -> np.ndarray:
    """CDI of a stack of matrices, shape (m, n, n) -> (m,) (one batched LAPACK call)."""
    A = np.asarray(Ps, dtype=float)
    if A.ndim != 3 or A.shape[1] != A.shape[2]:
        raise ValidationError(f"Ps has shape {A.shape}; (m, n, n) is required")
    if not np.all(np.isfinite(A)):
        raise ValidationError("Ps holds NaN or infinite entries; finite matrices are required")
    return _cdi_from_eigs(np.linalg.eigvals(A), r_min)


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
    """Singular values of ``P - I``, decreasing (no vectors: cheap enough for posteriors)."""
    A = _as_matrix(P)
    return np.linalg.svd(A - np.eye(A.shape[0]), compute_uv=False)


def u1(P) -> np.ndarray:
    """The dominant spatial pattern ``u_1`` (first column of :func:`spatial_modes`)."""
    return spatial_modes(P)[1][:, 0]


# ---------------------------------------------------------------------- stationary etc.
def isolated_states(P) -> np.ndarray:
    """Bool (n,): states with a pure self-loop and no transition into them from elsewhere.

    These are the unvisited cells of an identified model; they are left out of the stationary
    distribution, SLEM and mixing time.
    """
    A = _as_matrix(P)
    off = A - np.diag(np.diag(A))
    return (off.sum(axis=0) == 0.0) & (off.sum(axis=1) == 0.0)


def closed_classes(P) -> list[np.ndarray]:
    """The closed (recurrent) communicating classes of P, as arrays of state indices."""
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
    tol : float
        Target in (0, 1).
    method : {"spectral", "tv"}
        ``"spectral"``: ``ln(1/tol) / -ln(slem)``, the steps for the slowest mode to decay by
        ``tol`` (asymptotic; ``inf`` when slem = 1; never below one step). ``"tv"``: the
        smallest k with ``max_j TV(P^k e_j, pi) <= tol`` over non-isolated start cells, by
        direct powers (``inf`` if not reached by ``k_max``).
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
        if 0.5 * np.abs(M - pi[:, None]).sum(axis=0).max() <= tol:
            return float(k)
    return math.inf


def check_distribution(S, n: int, name: str = "S", *, normalised: bool = True,
                       tol: float = 1e-6) -> np.ndarray:
    """Return ``S``, shape (n,) or (n, m), as float if every column is a distribution.

    ``normalised=True`` requires each column to sum to 1 within ``tol``; ``False`` accepts
    any non-negative column with positive mass (a count vector, say).
    """
    s = np.asarray(S, dtype=float)
    if s.ndim not in (1, 2) or s.shape[0] != n:
        raise ValidationError(f"{name} has shape {s.shape}; ({n},) or ({n}, m) is required "
                              "(one fraction per cell)")
    if not np.all(np.isfinite(s)) or s.min(initial=0.0) < -tol:
        raise ValidationError(f"{name} has negative or non-finite entries; fractions of "
                              "particles per cell must be finite and >= 0")
    sums = np.atleast_1d(s.sum(axis=0))
    if np.any(sums <= 0):
        raise ValidationError(f"{name} sums to 0; a distribution needs positive mass")
    if normalised and np.any(np.abs(sums - 1.0) > tol):
        bad = sums[np.argmax(np.abs(sums - 1.0))]
        raise ValidationError(f"{name} sums to {bad:.6g}; each distribution must sum to 1 "
                              "(normalise it)")
    return s


def _renormalise(M: np.ndarray) -> np.ndarray:
    # Rounding makes products of stochastic matrices drift off the simplex; project back.
    np.maximum(M, 0.0, out=M)
    M /= M.sum(axis=0, keepdims=True)
    return M


def matrix_power(P, k: int) -> np.ndarray:
    """``P^k`` by repeated squaring, kept column-stochastic after every product."""
    A = _as_matrix(P)
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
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


# ---------------------------------------------------------------------- regimes
def regime_bands(scene=None) -> list[tuple[str, float, float]]:
    """The paper's regime table in rpm, scaled to a drum by its critical speed.

    The paper gives rolling < 120 <= cascading < 180 <= cataracting < 230 <= centrifuging rpm
    for its drum. Other drums get the same bands at the same Froude numbers
    (rpm scaled by ``scene.critical_rpm / paper.critical_rpm``, i.e. by ``1/sqrt(D)``). This
    ignores fill level, particle size and friction, which also move the boundaries.
    """
    from drumctl.scene import Scene

    paper = Scene.paper()
    scale = 1.0 if scene is None else scene.critical_rpm / paper.critical_rpm
    return [(name, lo * scale, hi * scale) for name, lo, hi in PAPER_REGIME_RPM]
