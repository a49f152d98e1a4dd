"""The headline CDI: one estimate and one interval, from resampling particles and revolutions.

The transitions of a run are not independent: a particle's successive transitions overlap
(sliding windows), and all particles of one revolution share the bed's motion in it (an
avalanche, a surge of the shoulder). The natural independent units are therefore *particles*
and *revolutions*. :func:`unit_counts` keeps the run's counts split by ``(particle group,
revolution block)``, and :func:`cdi_estimate` resamples them.

The estimate removes the CDI's finite-data bias by extrapolation in the amount of data, in
particles and in revolutions: with half the particle groups (half the revolution blocks) the
bias grows by ``2**a`` (it falls as ``data**-a``; ``a = 1``, the order of the bias of a smooth
function of counts, is what the long runs of ``studies/cdi_convergence.py`` support), so

    CDI = CDI_all - (CDI_half_particles - CDI_all) - (CDI_half_revolutions - CDI_all)

for ``a = 1``. Halving the particles shows the noise of counting; halving the revolutions shows
that of the bed's own history: a short window sees a few states of the bed, and the CDI of their
P lies above that of the long run.

Its variance is that over resampled particle groups plus that over resampled revolution blocks,
less that over (group, block) cells resampled one by one: each one-way resample also carries
the noise of single cells, which would otherwise be counted twice (the classical estimate of a
crossed two-way design; resampling groups and blocks at once would count it three times).
Every resample repeats the extrapolation. Two corrections for the few units a run has:

* the bed's history is correlated over more than one block when blocks are short, and
  resampling blocks as if they were independent then misses part of its variance. The blocks
  are therefore also merged in pairs (a coarser blocking level, as long as it keeps
  :data:`MIN_BLOCKS` blocks) and the larger block variance of the levels is used (the blocking
  analysis of Flyvbjerg and Petersen, 1989: the variance of a mean grows with the block length
  until blocks outlast the correlation);
* the bootstrap variance over ``m`` units is ``(m - 1) / m`` of the statistic's variance, and
  a variance from ``m`` units is itself uncertain: each component is scaled by ``m / (m - 1)``,
  and the interval uses Student's t with the Welch-Satterthwaite degrees of freedom of the sum
  instead of the normal quantile.

The interval is the estimate plus or minus ``t`` standard deviations, so it always holds the
estimate; its calibration against independent runs is measured by
``studies/cdi_convergence.py`` and reported in the README.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
from numba import njit

from drumctl.analysis import cdi_from_eigenvalues
from drumctl.errors import ValidationError, check_integer
from drumctl.markov.counting import check_cell_traj, check_lag, start_samples
from drumctl.stochastic import counts_to_P

GROUPS = 20
"""Particle groups of :func:`unit_counts` (each a random share of the particles)."""

BLOCKS = 10
"""Most revolution blocks of :func:`unit_counts` (consecutive revolutions are merged)."""

BIAS_EXPONENT = 1.0
"""The CDI's finite-data bias falls as ``data**-BIAS_EXPONENT`` (see the module docstring)."""

MAX_REVOLUTIONS = 100
"""Default cap on learning revolutions when a run learns towards a CDI target."""

RESAMPLES = 40
"""Resamples of each kind behind one :class:`CDIEstimate` (what the calibration study used)."""

MIN_BLOCKS = 5
"""Fewest blocks of a coarser blocking level of the interval (:func:`cdi_estimate`)."""


@dataclass(frozen=True)
class CDIEstimate:
    """The headline CDI of a model with its interval (:func:`cdi_estimate`).

    Attributes
    ----------
    value : float
        The CDI, finite-data bias removed.
    low, high : float
        ``value -+ t sd`` over resamples of particle groups and revolution blocks (``low`` no
        lower than 0).
    level : float
        Nominal level of the interval.
    raw : float
        Eq. 19 of the estimated P, bias included.
    n_resamples, groups, blocks : int
        Resamples, particle groups and revolution blocks behind the interval.
    dof : float
        Degrees of freedom of the interval's variance (inf: the normal quantile).
    """

    value: float
    low: float
    high: float
    level: float
    raw: float
    n_resamples: int
    groups: int
    blocks: int
    dof: float = math.inf

    @property
    def halfwidth(self) -> float:
        """Half the width of the interval."""
        return 0.5 * (self.high - self.low)

    @property
    def relative_halfwidth(self) -> float:
        """:attr:`halfwidth` over :attr:`value` (inf for a CDI of 0)."""
        return self.halfwidth / abs(self.value) if self.value else math.inf

    def __str__(self) -> str:
        return (f"CDI = {self.value:.3f} +- {self.halfwidth:.3f} ({100 * self.level:g} % "
                f"interval {self.low:.3f} .. {self.high:.3f}; eq. 19 of the estimated P "
                f"{self.raw:.3f} before the finite-data correction)")


@njit(cache=True)
def _unit_kernel(traj, starts, lag, group, block, out):
    n_p = traj.shape[1]
    for s in range(starts.shape[0]):
        t = starts[s]
        b = block[s]
        for p in range(n_p):
            a = traj[t, p]
            c = traj[t + lag, p]
            if a >= 0 and c >= 0:
                out[group[p], b, c, a] += 1


def unit_counts(cell_traj, lag: int, *, samples_per_revolution: int, mode: str = "sliding",
                start_mask=None, n_cells: int | None = None, groups: int = GROUPS,
                blocks: int = BLOCKS, seed: int = 0) -> np.ndarray:
    """Transition counts split by particle group and revolution block.

    Summed over the first two axes they are :func:`drumctl.markov.count_transitions` of the
    same arguments.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell indices (-1: in no cell, not counted).
    lag : int
        Step in samples.
    samples_per_revolution : int
        A transition belongs to the revolution its start sample lies in.
    mode, start_mask, n_cells
        As in :func:`drumctl.markov.count_transitions`.
    groups : int
        Particle groups (at most the number of particles); particle ``p`` joins a group by a
        random permutation drawn from ``seed``.
    blocks : int
        Most revolution blocks; with more revolutions than blocks, consecutive revolutions
        share a block.
    seed : int
        Seed of the particles' groups.

    Returns
    -------
    ndarray of int64, shape (groups, n_blocks, n_cells, n_cells)
        ``U[g, b, to, from]``.
    """
    lag = check_lag(lag)
    spr = check_integer("samples_per_revolution", samples_per_revolution, 1)
    traj, n = check_cell_traj(cell_traj, n_cells)
    n_s, n_p = traj.shape
    groups = min(check_integer("groups", groups, 1), max(n_p, 1))
    blocks = check_integer("blocks", blocks, 1)
    starts = start_samples(n_s, lag, mode, start_mask)
    if starts.size == 0:
        return np.zeros((groups, 1, n, n), dtype=np.int64)
    rev = starts // spr
    first, revs = int(rev[0]), int(rev[-1] - rev[0]) + 1
    n_blocks = min(blocks, revs)
    block = ((rev - first) * n_blocks // revs).astype(np.int64)
    group = np.random.default_rng(seed).permutation(np.arange(n_p) % groups).astype(np.int64)
    out = np.zeros((groups, n_blocks, n, n), dtype=np.int64)
    _unit_kernel(traj, starts, lag, group, block, out)
    return out


def check_unit_counts(units, n_cells: int | None = None) -> np.ndarray:
    """``units`` as an int64 array of shape (groups, blocks, n, n), or a ValidationError.

    Parameters
    ----------
    units : array_like
    n_cells : int, optional
        The number of cells ``n`` it must have.
    """
    U = np.asarray(units)
    if (U.ndim != 4 or U.shape[2] != U.shape[3] or 0 in U.shape
            or (n_cells is not None and U.shape[2] != n_cells)):
        want = "n" if n_cells is None else str(n_cells)
        raise ValidationError(f"unit counts have shape {U.shape}; (groups, blocks, {want}, "
                              f"{want}) is required")
    if U.dtype.kind not in "iu" or U.min() < 0:
        raise ValidationError("unit counts must be integers >= 0")
    return U.astype(np.int64, copy=False)


def _cdis(stack: np.ndarray) -> np.ndarray:
    """CDI of P of each count matrix in a stack (k, n, n)."""
    return np.asarray(cdi_from_eigenvalues(np.linalg.eigvals(counts_to_P(stack)), 0.0),
                      dtype=float).reshape(len(stack))


EXTRAPOLATE = ("particles", "revolutions")
"""The amounts of data the CDI is extrapolated in (see :func:`cdi_estimate`)."""


def _extrapolated(U: np.ndarray, rng, halves: int, exponent: float, over) -> float:
    # U: (G, B, n, n) unit counts of one (re)sample. The half-data CDIs are means over
    # ``halves`` random splits of the groups (of the blocks) into two complementary halves.
    full = _cdis(U.sum(axis=(0, 1))[None])[0]
    value = full
    for axis, name in ((0, "particles"), (1, "revolutions")):
        m = U.shape[axis]
        if name not in over or m < 2:
            continue
        h = m // 2
        per = U.sum(axis=1 - axis)  # (m, n, n)
        order = np.stack([rng.permutation(m) for _ in range(halves)])
        parts = np.concatenate([per[order[:, :h]].sum(axis=1),
                                per[order[:, h:2 * h]].sum(axis=1)])
        half = _cdis(parts).mean()
        # each half holds h of m units: its bias is (m / h)**a times the full one's
        value -= (half - full) / ((m / h) ** exponent - 1.0)
    return value


def cdi_estimate(units, *, level: float = 0.95, n: int = RESAMPLES, rng=0, halves: int = 1,
                 exponent: float = BIAS_EXPONENT, extrapolate=EXTRAPOLATE) -> CDIEstimate:
    """The headline CDI and its interval from a model's unit counts.

    Parameters
    ----------
    units : array_like, shape (groups, blocks, n, n)
        :func:`unit_counts` of the run(s).
    level : float
        Nominal level of the interval, in (0, 1).
    n : int
        Resamples (with replacement) of each kind: particle groups, (group, block) cells, and
        revolution blocks at each blocking level (:func:`blocking_levels`).
    rng : numpy.random.Generator or int
        Random source (or seed); the default makes the figure reproducible.
    halves : int
        Random splits of the particle groups into two halves, averaged in each
        extrapolation.
    exponent : float
        How fast the finite-data bias falls (``data**-exponent``), > 0.
    extrapolate : sequence of {"particles", "revolutions"}
        The amounts of data the bias is removed in: halving the particle groups shows the
        noise of counting, halving the revolution blocks that of the bed's own history (a
        short window sees a few states of the bed, and the CDI of their P is biased against
        that of the long run). Empty: no correction (the estimate is eq. 19).

    Returns
    -------
    CDIEstimate
        The estimate, and ``value -+ t sd`` with Student's t of the interval's degrees of
        freedom (:attr:`CDIEstimate.dof`).
    """
    U = check_unit_counts(units)
    level = float(level)
    if not 0.0 < level < 1.0:
        raise ValidationError(f"level = {level!r}; a number in (0, 1) is required")
    n = check_integer("n", n, 2)
    halves = check_integer("halves", halves, 1)
    exponent = float(exponent)
    if not exponent > 0.0 or not math.isfinite(exponent):
        raise ValidationError(f"exponent = {exponent!r}; a finite number > 0 is required")
    over = tuple(extrapolate)
    unknown = set(over) - set(EXTRAPOLATE)
    if unknown:
        raise ValidationError(f"extrapolate = {over!r}: use some of {EXTRAPOLATE}")
    rng = np.random.default_rng(rng)
    G, B = U.shape[:2]
    raw = float(_cdis(U.sum(axis=(0, 1))[None])[0])
    value = float(_extrapolated(U, rng, halves, exponent, over))
    v_group, v_cell, v_blocks = _resampled_variances(U, rng, n, halves, exponent, over)
    sd, dof = _interval_sd(G, B, v_group, v_cell, v_blocks)
    q = _quantile(level, dof)
    # a CDI is >= 0: the extrapolation may not take it, or its interval, below
    value = max(value, 0.0)
    return CDIEstimate(value, max(value - q * sd, 0.0), value + q * sd, level, raw, n, G, B,
                       dof)


def blocking_levels(blocks: int) -> list[int]:
    """Block counts of the interval's blocking levels: ``blocks``, then merged in pairs while
    at least :data:`MIN_BLOCKS` remain.

    Parameters
    ----------
    blocks : int
        Revolution blocks of the unit counts.
    """
    levels = [blocks]
    while levels[-1] // 2 >= MIN_BLOCKS:
        levels.append(levels[-1] // 2)
    return levels


def _merged(U: np.ndarray, m: int) -> np.ndarray:
    """Consecutive blocks of ``U`` merged into ``m`` blocks, as :func:`unit_counts` merges
    revolutions."""
    B = U.shape[1]
    if m == B:
        return U
    which = np.arange(B) * m // B
    return np.stack([U[:, which == b].sum(axis=1) for b in range(m)], axis=1)


def _resampled_variances(U: np.ndarray, rng, n: int, halves: int, exponent: float, over):
    """Variances of the extrapolated CDI over ``n`` resamples of particle groups, of single
    (group, block) cells and, at each blocking level, of blocks: ``(v_group, v_cell,
    [(m, v_block), ...])``."""
    G, B = U.shape[:2]
    cells = U.reshape(G * B, *U.shape[2:])
    levels = [(m, _merged(U, m)) for m in blocking_levels(B)]
    draws = np.empty((2 + len(levels), n))
    for k in range(n):
        resamples = [U[rng.integers(0, G, size=G)],
                     cells[rng.integers(0, G * B, size=G * B)].reshape(U.shape)]
        resamples += [Um[:, rng.integers(0, m, size=m)] for m, Um in levels]
        for j, Us in enumerate(resamples):
            draws[j, k] = _extrapolated(Us, rng, halves, exponent, over)
    v = np.var(draws, axis=1, ddof=1)
    return float(v[0]), float(v[1]), [(m, float(vm)) for (m, _), vm in zip(levels, v[2:])]


def _interval_sd(G: int, B: int, v_group: float, v_cell: float, v_blocks) -> tuple[float, float]:
    """Standard deviation of the headline CDI and its degrees of freedom from the resampled
    variances (see the module docstring)."""
    def unbiased(v, m):
        # the bootstrap variance over m exchangeable units is (m - 1) / m of the variance
        return v * m / (m - 1) if m > 1 else 0.0

    vg, vc = unbiased(v_group, G), unbiased(v_cell, G * B)
    vb, mb = max((unbiased(v, m), m) for m, v in v_blocks)
    # Resampling groups sees the particles' spread and resampling blocks the bed's history;
    # each also sees the noise of single (group, block) cells, which resampling the cells one
    # by one measures: subtract it once so that it is counted once.
    total = vg + vb - vc
    if total < max(vg, vb):
        total, dof = (vg, G - 1.0) if vg >= vb else (vb, mb - 1.0)
    else:
        parts = [(vg, G - 1), (vb, mb - 1), (vc, G * B - 1)]
        spread = sum(v * v / d for v, d in parts if d > 0)
        dof = total * total / spread if spread > 0 else math.inf
    return math.sqrt(max(total, 0.0)), (dof if dof > 0 else math.inf)


def _quantile(level: float, dof: float) -> float:
    """Two-sided quantile of Student's t with ``dof`` degrees of freedom (normal for inf)."""
    if math.isinf(dof):
        return NormalDist().inv_cdf(0.5 + level / 2.0)
    from scipy.stats import t

    return float(t.ppf(0.5 + level / 2.0, dof))


def parse_cdi_target(text) -> str:
    """A CDI stopping target as text: a half-width (``"0.3"``) or one relative to the CDI
    (``"5%"``); a ValidationError names the value otherwise.

    Parameters
    ----------
    text : str or float
        The target.
    """
    raw = str(text).strip()
    number = raw[:-1] if raw.endswith("%") else raw
    try:
        value = float(number)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValidationError(f"cdi target = {text!r} is not allowed: give the half-width of "
                              "the 95 % interval, a number > 0 ('0.3'), or a share of the CDI "
                              "('5%')")
    return f"{value:g}%" if raw.endswith("%") else f"{value:g}"


def describe_cdi_target(target: str) -> str:
    """``"5% of the CDI"`` or ``"+- 0.3"``: a :func:`parse_cdi_target` for messages.

    Parameters
    ----------
    target : str
        From :func:`parse_cdi_target`.
    """
    return f"{target} of the CDI" if target.endswith("%") else f"+- {target}"


def cdi_target_met(halfwidth: float, value: float, target: str) -> bool:
    """Whether an interval of this half-width around ``value`` meets ``target``
    (:func:`parse_cdi_target`).

    Parameters
    ----------
    halfwidth, value : float
        Of the headline CDI.
    target : str
        ``"0.3"`` (absolute) or ``"5%"`` (relative to ``value``).
    """
    if target.endswith("%"):
        return halfwidth <= float(target[:-1]) / 100.0 * abs(value)
    return halfwidth <= float(target)
