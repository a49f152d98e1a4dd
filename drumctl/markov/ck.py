"""The Chapman-Kolmogorov test: is the chain Markovian at its lag?

``P(lag)^k`` predicts the transitions over ``k`` lags; ``P(k lag)`` estimated directly measures
them. They agree, up to the noise of finite data, when the cell process is Markovian at that
lag.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drumctl.errors import ValidationError, is_integer
from drumctl.markov.counting import check_cell_traj, check_lag
from drumctl.markov.model import estimate
from drumctl.stochastic import tv_distance


@dataclass(frozen=True, eq=False)
class CKResult:
    """Chapman-Kolmogorov test: P(lag)^k against P(k lag) estimated directly.

    Attributes
    ----------
    k : ndarray of int, shape (K,)
    predicted, estimated : ndarray, shape (K, n, n)
        ``P(lag)^k`` and ``P(k lag)``.
    error : ndarray, shape (K,)
        Count-weighted mean over start cells of the total-variation distance between the
        predicted and estimated columns.
    max_error : ndarray, shape (K,)
        Largest total-variation distance over start cells with counted exits.
    noise : ndarray, shape (K,)
        The same weighted mean distance between posterior samples of ``P(k lag)`` and its
        estimate: the error expected from finite data alone. ``error`` well above ``noise``
        means the chain is not Markovian at this lag.
    lag : int
    """

    k: np.ndarray
    predicted: np.ndarray
    estimated: np.ndarray
    error: np.ndarray
    max_error: np.ndarray
    noise: np.ndarray
    lag: int

    def table(self) -> str:
        """The test as a text table: k, mean and max TV, noise and their ratio."""
        lines = [f"Chapman-Kolmogorov test, lag {self.lag} samples",
                 f"{'k':>4} {'mean TV':>10} {'max TV':>10} {'noise':>10} {'ratio':>7}"]
        for k, e, m, s in zip(self.k, self.error, self.max_error, self.noise):
            ratio = e / s if s > 0 else float("inf")
            lines.append(f"{k:>4d} {e:10.4f} {m:10.4f} {s:10.4f} {ratio:7.2f}")
        return "\n".join(lines)

    @property
    def passed(self) -> bool:
        """True if at every k the error is within twice the finite-data noise."""
        return bool(np.all(self.error <= 2.0 * self.noise + 1e-12))

    def plot(self, ax=None):
        """The error against k with the noise level (:func:`drumctl.plots.chapman_kolmogorov`).

        Parameters
        ----------
        ax : Axes, optional
            Where to draw (default: a new figure).
        """
        from drumctl import plots

        return plots.chapman_kolmogorov(self, ax)


def chapman_kolmogorov(cell_traj, lag: int, k_max: int = 5, *, mode: str = "sliding",
                       n_cells: int | None = None, n_noise: int = 50, rng=None) -> CKResult:
    """Compare ``P(lag)^k`` with ``P(k lag)`` for ``k = 1, ..., k_max``.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell indices (-1: in no cell).
    lag : int
        Step in samples.
    k_max : int
        Largest multiple of the lag; the data need more than ``k_max * lag`` samples.
    mode : {"sliding", "strided"}
        See :func:`drumctl.markov.count_transitions`.
    n_cells : int, optional
        Number of cells (default: largest index + 1).
    n_noise : int
        Posterior samples used for the noise level.
    rng : Generator or int, optional
        Random source (or seed) of the posterior samples.
    """
    lag = check_lag(lag)
    if not is_integer(k_max) or k_max < 1:
        raise ValidationError(f"k_max = {k_max!r}; a positive integer is required")
    traj, n = check_cell_traj(cell_traj, n_cells)
    if traj.shape[0] <= k_max * lag:
        raise ValidationError(f"cell_traj has {traj.shape[0]} samples; k_max * lag + 1 = "
                              f"{k_max * lag + 1} are needed")
    rng = np.random.default_rng(rng)
    base = estimate(traj, lag, mode=mode, n_cells=n)
    ks = np.arange(1, k_max + 1)
    pred = np.empty((k_max, n, n))
    est = np.empty((k_max, n, n))
    err = np.empty(k_max)
    mx = np.empty(k_max)
    noise = np.empty(k_max)
    Pk = np.eye(n)
    for idx, k in enumerate(ks):
        Pk = base.P @ Pk
        mk = estimate(traj, int(k * lag), mode=mode, n_cells=n)
        pred[idx], est[idx] = Pk, mk.P
        w = np.asarray(mk.counts).sum(axis=0).astype(float)
        has = w > 0
        tv = tv_distance(Pk, mk.P, axis=0)
        err[idx] = np.average(tv[has], weights=w[has]) if has.any() else 0.0
        mx[idx] = tv[has].max() if has.any() else 0.0
        samples = mk.sample_P(n_noise, rng)
        tv_s = tv_distance(samples, np.broadcast_to(mk.P, samples.shape), axis=1)
        noise[idx] = np.average(tv_s[:, has].mean(axis=0), weights=w[has]) if has.any() else 0.0
    return CKResult(ks, pred, est, err, mx, noise, lag)
