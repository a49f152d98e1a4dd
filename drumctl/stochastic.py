"""Column-stochastic matrices and distributions: checks, distances, counts to P, projection.

The ground floor of the Markov code: bare NumPy arrays in, bare arrays out, no drumctl model
imported. ``P[to, from]`` is column-stochastic (every column sums to 1) and ``S_next = P @ S``
with ``S`` the fraction of particles per cell (see the design notes).
"""

from __future__ import annotations

import numpy as np

from drumctl.errors import ValidationError


def check_stochastic(P, name: str = "P", atol: float = 1e-8) -> np.ndarray:
    """Raise unless ``P`` is a finite column-stochastic matrix or a stack of them.

    Parameters
    ----------
    P : array_like, shape (n, n) or (..., n, n)
        ``P[to, from]``: entries >= 0, every column summing to 1 within ``atol * (n + 1)``.
    name : str
        The parameter, as the message names it.
    atol : float
        Tolerance of the entries (>= ``-atol``) and of the column sums.

    Returns
    -------
    ndarray
        ``P`` as float.
    """
    P = np.asarray(P, dtype=float)
    if P.ndim < 2 or P.shape[-1] != P.shape[-2] or P.shape[-1] < 1:
        raise ValidationError(f"{name} has shape {P.shape}; a square (n, n) matrix (or a stack "
                              "(..., n, n)) is required")
    if not np.all(np.isfinite(P)):
        raise ValidationError(f"{name} holds non-finite entries")
    if P.min() < -atol:
        where = tuple(int(i) for i in np.unravel_index(np.argmin(P), P.shape))
        raise ValidationError(f"{name}{list(where)} = {P[where]:.3g} < 0; transition "
                              "probabilities must be >= 0")
    sums = P.sum(axis=-2)
    dev = np.abs(sums - 1.0)
    if dev.max() > atol * P.shape[-1] + atol:
        where = tuple(int(i) for i in np.unravel_index(np.argmax(dev), dev.shape))
        raise ValidationError(f"column {where[-1]} of {name}{list(where[:-1]) or ''} sums to "
                              f"{sums[where]:.12g}; {name} must be column-stochastic "
                              "(P[to, from], every column sums to 1; transpose a row-stochastic "
                              "matrix)")
    return P


def check_distribution(S, n: int, name: str = "S", *, normalised: bool = True,
                       tol: float = 1e-6) -> np.ndarray:
    """Return ``S`` as float if every column is a distribution over ``n`` cells.

    Parameters
    ----------
    S : array_like, shape (n,) or (n, m)
        One distribution, or ``m`` of them as columns.
    n : int
        Number of cells.
    name : str
        The parameter, as the message names it.
    normalised : bool
        Require each column to sum to 1 within ``tol``; ``False`` accepts any non-negative
        column with positive mass (a count vector, say).
    tol : float
        Tolerance of the sums and of negative entries.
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


def tv_distance(a, b, axis: int | None = None) -> np.ndarray:
    """Total-variation distance ``0.5 * sum |a - b|`` over the cells.

    Parameters
    ----------
    a, b : array_like
        Distributions of equal shape.
    axis : int, optional
        The axis of the cells. Default: -2 for 3-D arrays (states ``(K, n, m)`` as
        :meth:`drumctl.surrogate.SpeedScheduledModel.simulate` returns them), else -1 (one
        distribution per row). Columns of transition matrices ``P[to, from]``: ``axis=0``.

    Returns
    -------
    ndarray or float
        The distance for every other index (a 0-d array for two vectors).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValidationError(f"a has shape {a.shape} and b {b.shape}; equal shapes are required")
    if axis is None:
        axis = -2 if a.ndim == 3 else -1
    return 0.5 * np.abs(a - b).sum(axis=axis)


def counts_to_P(C) -> np.ndarray:
    """Column-normalise counts ``C[to, from]`` into P; a column without counts gets a self-loop.

    Parameters
    ----------
    C : array_like, shape (n, n) or (K, n, n)
        Transition counts (>= 0).

    Returns
    -------
    ndarray
        Column-stochastic P of the same shape: the maximum-likelihood estimate of the chain.
    """
    C = np.asarray(C, dtype=float)
    if C.ndim not in (2, 3) or C.shape[-1] != C.shape[-2]:
        raise ValidationError(f"counts has shape {C.shape}; (n, n) or (K, n, n) C[to, from] is "
                              "required")
    if not np.all(np.isfinite(C)) or C.min(initial=0.0) < 0:
        raise ValidationError("counts has negative or non-finite entries; counts must be >= 0")
    tot = C.sum(axis=-2, keepdims=True)
    P = C / np.where(tot > 0, tot, 1.0)
    n = C.shape[-1]
    empty = np.broadcast_to(tot == 0, C.shape) & np.eye(n, dtype=bool)
    P[empty] = 1.0
    return P


def project_columns_to_simplex(X: np.ndarray, support=None) -> np.ndarray:
    """Euclidean projection of every column of ``X`` onto the probability simplex.

    Parameters
    ----------
    X : ndarray, shape (n, m)
    support : ndarray of bool, shape (n, m), optional
        Entries allowed to be non-zero: each column is projected onto the face of the simplex
        they span (entries outside stay exactly zero). Every column needs one allowed entry.

    Returns
    -------
    ndarray, shape (n, m)
        Non-negative columns summing to one, each the nearest such column to the input.

    Notes
    -----
    The sort-based algorithm (Held, Wolfe & Crowder 1974; Duchi et al. 2008): the projection of
    ``v`` is ``max(v - theta, 0)`` with ``theta`` chosen so the result sums to one. Since
    ``theta >= max(v) - 1``, entries set to ``max(v) - 2`` end at zero without changing theta,
    which is how ``support`` is applied.
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or not np.all(np.isfinite(X)):
        raise ValidationError(f"X has shape {X.shape} or non-finite entries; a finite 2-D array "
                              "is required")
    if support is not None:
        support = np.asarray(support, dtype=bool)
        if support.shape != X.shape or not support.any(axis=0).all():
            raise ValidationError(f"support has shape {support.shape} or an empty column; a "
                                  f"bool array of shape {X.shape} with an allowed entry in "
                                  "every column is required")
        top = np.where(support, X, -np.inf).max(axis=0)
        X = np.where(support, X, top[None, :] - 2.0)
    n = X.shape[0]
    U = -np.sort(-X, axis=0)  # each column in descending order
    css = np.cumsum(U, axis=0) - 1.0
    j = np.arange(1, n + 1, dtype=float)[:, None]
    cond = U - css / j > 0
    # rho = last index where cond holds (cond is true on a prefix)
    rho = n - 1 - np.argmax(cond[::-1], axis=0)
    theta = css[rho, np.arange(X.shape[1])] / (rho + 1.0)
    return np.maximum(X - theta[None, :], 0.0)


def simplex_projection_tangent(Pproj: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Derivative of :func:`project_columns_to_simplex` applied to a direction ``G``.

    Where the set of positive entries of a projected column is locally constant, the projection
    is affine on it: the derivative keeps ``G`` on the positive entries minus its mean there, and
    is zero elsewhere. Columns keep summing to zero.

    Parameters
    ----------
    Pproj : ndarray, shape (n, m)
        The projected matrix.
    G : ndarray, shape (n, m)
        The direction (e.g. the derivative of what was projected).
    """
    support = Pproj > 0
    k = support.sum(axis=0)
    mean = np.where(support, G, 0.0).sum(axis=0) / np.maximum(k, 1)
    return np.where(support, G - mean[None, :], 0.0)
