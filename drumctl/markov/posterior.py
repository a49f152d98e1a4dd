"""The Bayesian posterior of an identified P and the summaries drawn from it.

Each column ``i`` of P with counted exits is Dirichlet-distributed with parameters
``C_eff[:, i] + prior`` over the entries observed in the counts (transitions never seen stay
impossible); columns without exits keep their self-loop. ``C_eff`` are the *effective* counts
of :func:`drumctl.markov.effective_counts` (see the package docstring for why sliding counts
are divided by the lag).

:class:`Posterior` draws samples of P and turns functions of them into intervals;
:meth:`Posterior.cdi_summary` gathers the CDI, its interval, its finite-data bias and the
resolved CDI in one :class:`CDISummary` (deeptime's ``BayesianMSMPosterior.gather_stats`` plays
that part there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from drumctl.analysis import cdi, cdi_from_eigenvalues
from drumctl.errors import ValidationError, check_integer


@dataclass(frozen=True)
class CDISummary:
    """CDI of a model with uncertainty (see :meth:`Posterior.cdi_summary`).

    Attributes
    ----------
    value : float
        CDI of the estimated P (the paper's eq. 19 number).
    level : float
        Credible level of the intervals.
    low, high : float
        Equal-tailed posterior credible interval.
    median : float
        Posterior median.
    bias : float
        ``median - value``: the estimated upward bias from finite data.
    corrected, corrected_low, corrected_high : float
        ``2 value - median`` and the reflected interval ``(2 value - high, 2 value - low)``.
    n_samples : int
    noise_radius : float
        :meth:`Posterior.noise_radius`: eigenvalues below it are indistinguishable from
        sampling noise.
    resolved, resolved_low, resolved_high : float
        The CDI summed over modes with ``r > noise_radius`` only, and its posterior interval
        (same threshold). Not the paper's number: it drops the modes noise makes up (and any
        true modes that small).
    """

    value: float
    level: float
    low: float
    high: float
    median: float
    bias: float
    corrected: float
    corrected_low: float
    corrected_high: float
    n_samples: int
    noise_radius: float = 0.0
    resolved: float = math.nan
    resolved_low: float = math.nan
    resolved_high: float = math.nan

    def __str__(self) -> str:
        pct = f"{100 * self.level:g}%"
        return (f"CDI = {self.value:.4f}, posterior {pct} interval {self.low:.4f} .. "
                f"{self.high:.4f} (median {self.median:.4f}); finite-data bias ~ "
                f"{self.bias:+.4f}, bias-corrected CDI = {self.corrected:.4f} "
                f"({pct}: {self.corrected_low:.4f} .. {self.corrected_high:.4f}); resolved "
                f"CDI (modes with r > {self.noise_radius:.3g}) = {self.resolved:.4f} "
                f"({pct}: {self.resolved_low:.4f} .. {self.resolved_high:.4f})")


def _check_level(level) -> float:
    if not 0.0 < level < 1.0:
        raise ValidationError(f"level = {level!r}; it must lie in (0, 1)")
    return float(level)


def _check_samples(n) -> int:
    return check_integer("n", n, 1, what="an integer number of samples")


@dataclass(frozen=True, eq=False)
class Posterior:
    """Dirichlet posterior of a column-stochastic P given its counts.

    Build it from a model: ``model.posterior`` (:class:`drumctl.markov.TransitionModel`).

    Attributes
    ----------
    P : ndarray, shape (n, n)
        The estimate (the posterior's reference point for the noise radius and the bias).
    counts : ndarray, shape (n, n)
        Raw counts ``C[to, from]``: their support is the support of every sample.
    effective_counts : ndarray, shape (n, n)
        The Dirichlet parameters, before the prior.
    prior : float
        Pseudo-count added to every entry of the observed support.
    """

    P: np.ndarray
    counts: np.ndarray
    effective_counts: np.ndarray
    prior: float = 0.0

    @property
    def n_cells(self) -> int:
        return self.P.shape[0]

    @cached_property
    def _support(self):
        rows, cols = np.nonzero(np.asarray(self.counts) > 0)
        alpha = np.asarray(self.effective_counts)[rows, cols] + self.prior
        return rows, cols, alpha

    @cached_property
    def active(self) -> np.ndarray:
        """Indices of cells with a counted transition in or out.

        The other cells are isolated self-loops: each adds a mode ``r = 1, omega = 0`` and
        nothing else, so analyses of the dynamics can use ``P[np.ix_(active, active)]``, which
        is column-stochastic.
        """
        C = np.asarray(self.counts)
        out = np.flatnonzero((C.sum(axis=0) > 0) | (C.sum(axis=1) > 0))
        out.setflags(write=False)
        return out

    def sample(self, n: int, rng=None) -> np.ndarray:
        """Draw ``n`` posterior samples of P, shape (n, n_cells, n_cells).

        Parameters
        ----------
        n : int
            Number of samples.
        rng : numpy.random.Generator or int, optional
            Random source (or seed); a seed reproduces the samples.
        """
        n = _check_samples(n)
        rng = np.random.default_rng(rng)
        rows, cols, alpha = self._support
        m = self.n_cells
        out = np.zeros((n, m, m))
        fixed = ~np.isin(np.arange(m), cols)
        out[:, fixed, fixed] = 1.0
        if alpha.size == 0:
            return out
        g = rng.standard_gamma(alpha, size=(n, alpha.size))
        out[:, rows, cols] = g
        sums = out.sum(axis=1)  # (n, m)
        empty = (sums[:, cols] == 0.0)
        if empty.any():
            # All gamma draws of a column underflowed (tiny alpha): put the column's mass on its
            # largest parameter, the limit of the Dirichlet as alpha -> 0.
            for s, c in {(int(s), int(cols[k])) for s, k in zip(*np.nonzero(empty))}:
                sel = cols == c
                out[s, rows[sel][np.argmax(alpha[sel])], c] = 1.0
            sums = out.sum(axis=1)
        out /= sums[:, None, :]
        return out

    def apply(self, func, n: int = 1000, rng=None, chunk: int = 200,
              batched: bool = False) -> np.ndarray:
        """``func`` of ``n`` posterior samples of P, as an array of the results.

        Parameters
        ----------
        func : callable
            ``func(P) -> value``; with ``batched=True`` ``func(stack) -> values`` for a stack
            (k, n_cells, n_cells) of samples, which avoids Python overhead per sample.
        n : int
            Number of samples.
        rng : numpy.random.Generator or int, optional
            Random source (or seed).
        chunk : int
            Samples drawn at a time (bounds the memory).
        batched : bool
            See ``func``.
        """
        n = _check_samples(n)
        rng = np.random.default_rng(rng)
        vals = []
        left = n
        while left > 0:
            k = min(chunk, left)
            block = self.sample(k, rng)
            if batched:
                vals.extend(np.asarray(func(block)))
            else:
                vals.extend(func(p) for p in block)
            left -= k
        return np.asarray(vals)

    def credible_interval(self, func, level: float = 0.95, n: int = 1000, rng=None,
                          batched: bool = False):
        """Equal-tailed posterior credible interval ``(low, high)`` of ``func(P)``.

        Parameters
        ----------
        func : callable
            As in :meth:`apply`.
        level : float
            Credible level in (0, 1).
        n : int
            Number of samples.
        rng : numpy.random.Generator or int, optional
            Random source (or seed).
        batched : bool
            As in :meth:`apply`.
        """
        q = _quantiles(_check_level(level))
        vals = self.apply(func, n, rng, batched=batched)
        lo, hi = np.quantile(vals, q, axis=0)
        return lo, hi

    def eigenvalues(self, n: int, rng=None) -> np.ndarray:
        """Eigenvalues of ``n`` posterior samples on the :attr:`active` cells, (n, n_active).

        Parameters
        ----------
        n : int
            Number of samples.
        rng : numpy.random.Generator or int, optional
            Random source (or seed).
        """
        keep = self.active
        if keep.size == 0:
            return np.zeros((_check_samples(n), 0), dtype=complex)
        return self.apply(lambda S: np.linalg.eigvals(S[:, keep][:, :, keep]), n, rng,
                          batched=True)

    def cdi_samples(self, n: int = 1000, rng=None, r_min: float = 0.0) -> np.ndarray:
        """CDI of ``n`` posterior samples of P (modes with ``r > r_min`` only, if given).

        Cells without any counted transition in or out are left out of the eigenvalue problem:
        their self-loop adds ``r = 1, omega = 0``, i.e. nothing, to the CDI.

        Parameters
        ----------
        n : int
            Number of samples.
        rng : numpy.random.Generator or int, optional
            Random source (or seed).
        r_min : float
            Noise threshold on the mode magnitudes (see :func:`drumctl.analysis.cdi`).
        """
        return np.asarray(cdi_from_eigenvalues(self.eigenvalues(n, rng), r_min),
                          dtype=float).reshape(int(n))

    def noise_radius(self, n: int = 100, rng=None) -> float:
        """Median spectral radius of ``P_sample - P`` over posterior samples.

        Eigenvalues of the estimate with ``r`` below this radius cannot be told apart from
        sampling noise.

        Parameters
        ----------
        n : int
            Number of samples.
        rng : numpy.random.Generator or int, optional
            Random source (or seed).
        """
        keep = self.active
        if keep.size == 0:
            return 0.0
        P = np.asarray(self.P)[np.ix_(keep, keep)]
        radii = self.apply(
            lambda S: np.abs(np.linalg.eigvals(S[:, keep][:, :, keep] - P)).max(axis=1), n,
            rng, batched=True)
        return float(np.median(radii))

    def cdi_interval(self, level: float = 0.95, n: int = 1000, rng=None):
        """Equal-tailed credible interval ``(low, high)`` of the CDI.

        Parameters
        ----------
        level : float
            Credible level in (0, 1).
        n : int
            Number of samples.
        rng : numpy.random.Generator or int, optional
            Random source (or seed).
        """
        q = _quantiles(_check_level(level))
        lo, hi = np.quantile(self.cdi_samples(n, rng), q)
        return float(lo), float(hi)

    def cdi_summary(self, level: float = 0.95, n: int = 1000, rng=None) -> CDISummary:
        """The CDI with its posterior interval and an estimate of its finite-data bias.

        The CDI sums ``r |omega|`` over *all* modes, and sampling noise in P scatters the small
        eigenvalues over the disc, adding ``r |omega|`` that the true operator does not have:
        the CDI of an estimated P is biased upwards, more so for few transitions per cell and
        slowly moving beds. Posterior samples carry that noise once more, so their median lies
        above the estimate by about the same amount. :class:`CDISummary` reports that shift as
        ``bias`` and the reflected (basic bootstrap) correction ``2 CDI - median`` with its
        interval. The correction removes part of the bias, not all of it. It also reports the
        *resolved* CDI, summed over modes above the noise radius only (:meth:`noise_radius`),
        which drops the modes noise makes up but also true modes below the radius, so it can
        undershoot. None of these intervals is calibrated against the true CDI: measured
        coverage is far below the nominal level when transitions per cell are few (see
        ``python -m studies.bench_markov --accuracy``); quote them as posterior spread, with
        the bias.

        Parameters
        ----------
        level : float
            Credible level in (0, 1).
        n : int
            Number of samples.
        rng : numpy.random.Generator or int, optional
            Random source (or seed).
        """
        level = _check_level(level)
        rng = np.random.default_rng(rng)
        eigs = self.eigenvalues(n, rng)
        lo, hi = _quantiles(level)
        q = [lo, 0.5, hi]
        lo, med, hi = np.quantile(cdi_from_eigenvalues(eigs, 0.0), q)
        c = cdi(self.P)
        r_noise = self.noise_radius(min(int(n), 100), rng)
        resolved = cdi(self.P, r_min=r_noise)
        r_lo, _, r_hi = np.quantile(cdi_from_eigenvalues(eigs, r_noise), q)
        return CDISummary(float(c), float(level), float(lo), float(hi), float(med),
                          float(med - c), float(2 * c - med), float(2 * c - hi),
                          float(2 * c - lo), int(n), r_noise, float(resolved), float(r_lo),
                          float(r_hi))


def _quantiles(level: float) -> list[float]:
    return [(1.0 - level) / 2.0, (1.0 + level) / 2.0]
