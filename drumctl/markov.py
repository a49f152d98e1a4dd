"""Markov-chain operator P of a drum: count cell transitions, estimate P, quantify its uncertainty.

Conventions (see the design notes): ``P[to, from]`` is column-stochastic, ``S_next = P @ S`` with
``S`` the fraction of particles per cell, and one step is ``lag`` samples (one drum revolution by
default). deeptime/PyEMMA/msmtools use the row-stochastic transpose; convert at the boundary.

Estimation pools the counts of all steps, ``P[j, i] = C[j, i] / sum_j C[j, i]``: the fraction of
particles that start in cell ``i`` and are in cell ``j`` one lag later (the maximum-likelihood
estimate). The paper's eq. (8) as printed averages the per-step fractions instead;
:func:`paper_eq8` computes that form for comparison. Cells with no counted exit keep a
self-loop so that P stays stochastic; :attr:`TransitionModel.visited` records which cells any
particle visited.

Uncertainty (:meth:`TransitionModel.sample_P`) is a Bayesian posterior: each column of P is
Dirichlet-distributed with parameters ``C_eff[:, i] + prior`` on the observed support, where
``C_eff`` are *effective* counts. Sliding-window counts (``mode="sliding"``, every start sample)
reuse each particle's path ``lag`` times within one lag, so they are divided by ``lag``: a
particle contributes about one statistically independent transition per lag, the number that
strided counting (``mode="strided"``, non-overlapping windows) gives. This is deeptime's
``"sliding-effective"`` count. It is right when successive samples are strongly correlated (a
drum sampled several times per revolution, particles moving little between samples: measured
coverage of 95 % intervals 0.99 vs 0.70 uncorrected in ``tests/test_markov.py``) and
conservative, up to ``sqrt(lag)`` too wide, when the chain forgets its state within one sample
(use ``count_correction="none"`` there). Particles are treated as independent walkers; in a
dense bed their motion is correlated, which the intervals do not capture (state this when
reporting them).

Derived numbers are nonlinear in P, and the CDI in particular is biased upwards by sampling
noise (noise scatters the many small eigenvalues over the unit disc). Use
:meth:`TransitionModel.cdi_summary`, which reports that bias next to the interval. The CDI
intervals describe posterior spread; they are not calibrated against the true CDI when
transitions per cell are few (``studies/bench_markov.py --accuracy`` measures their coverage).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from numba import njit

from drumctl.errors import StoreError, ValidationError
from drumctl.store import atomic_h5, attr_text, open_h5, read_meta, read_scene

KIND = "transition_model"
MODES = ("sliding", "strided")
COUNT_CORRECTIONS = ("lag", "none")


# ---------------------------------------------------------------------- counting
def _check_lag(lag) -> int:
    if isinstance(lag, bool) or not isinstance(lag, (int, np.integer)) or lag < 1:
        raise ValidationError(f"lag = {lag!r} is not allowed: it must be an integer number of "
                              "samples >= 1")
    return int(lag)


def _check_cell_traj(cell_traj, n_cells=None):
    traj = np.asarray(cell_traj)
    if traj.ndim == 1:
        traj = traj[:, None]
    if traj.ndim != 2:
        raise ValidationError(f"cell_traj has shape {traj.shape}; (n_samples, n_particles) is "
                              "required")
    if traj.dtype.kind not in "iu":
        if traj.dtype.kind == "f" and traj.size and np.all(np.isfinite(traj)) and np.all(
                traj == np.round(traj)):
            traj = traj.astype(np.int64)
        elif traj.size:
            raise ValidationError(f"cell_traj has dtype {traj.dtype}; integer cell indices "
                                  "(-1 for 'no cell') are required")
    traj = np.ascontiguousarray(traj, dtype=np.int64)
    lo = int(traj.min()) if traj.size else -1
    hi = int(traj.max()) if traj.size else -1
    if lo < -1:
        raise ValidationError(f"cell_traj holds {lo}; cell indices must be >= 0 (or -1 for "
                              "'no cell, ignore')")
    if n_cells is None:
        n_cells = hi + 1
        if n_cells < 1:
            raise ValidationError("cell_traj holds no cell index (all -1 or empty); pass "
                                  "n_cells or give data")
    else:
        if isinstance(n_cells, bool) or not isinstance(n_cells, (int, np.integer)) or n_cells < 1:
            raise ValidationError(f"n_cells = {n_cells!r}; a positive integer is required")
        n_cells = int(n_cells)
        if hi >= n_cells:
            raise ValidationError(f"cell_traj holds cell {hi}, but n_cells = {n_cells} allows "
                                  f"0..{n_cells - 1}")
    return traj, n_cells


def start_samples(n_samples: int, lag: int, mode: str = "sliding", start_mask=None) -> np.ndarray:
    """Indices of the samples at which counted transitions start.

    ``"sliding"``: every sample ``t`` with ``t + lag < n_samples``; ``"strided"``: ``0, lag,
    2 lag, ...`` (non-overlapping windows, the paper's eq. 8). ``start_mask`` (bool, one per
    sample) then keeps only the starts where it is True.
    """
    lag = _check_lag(lag)
    if mode not in MODES:
        raise ValidationError(f"mode = {mode!r} is not allowed: use one of "
                              f"{', '.join(map(repr, MODES))}")
    step = 1 if mode == "sliding" else lag
    starts = np.arange(0, max(n_samples - lag, 0), step, dtype=np.int64)
    if start_mask is not None:
        mask = np.asarray(start_mask)
        if mask.shape != (n_samples,) or mask.dtype != bool:
            raise ValidationError(f"start_mask has shape {mask.shape} and dtype {mask.dtype}; a "
                                  f"bool array of shape ({n_samples},) is required")
        starts = starts[mask[starts]]
    return starts


def count_transitions(cell_traj, lag: int, mode: str = "sliding", start_mask=None,
                      n_cells: int | None = None) -> np.ndarray:
    """Count cell-to-cell transitions of all particles over ``lag`` samples.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell index of each particle at each sample; -1 marks "in no cell": a transition with
        either end -1 is not counted.
    lag : int
        Lag in samples (one revolution = ``samples_per_revolution``).
    mode : {"sliding", "strided"}
        ``"sliding"`` counts a transition from every start sample; ``"strided"`` only from
        samples ``0, lag, 2 lag, ...`` (the paper's eq. 8, non-overlapping revolutions).
    start_mask : array_like of bool, shape (n_samples,), optional
        Only start samples where this is True are counted (e.g. to pool the transitions of a
        scheduled run by the speed in effect at the start).
    n_cells : int, optional
        Number of cells (default: largest index + 1).

    Returns
    -------
    ndarray of int64, shape (n_cells, n_cells)
        ``C[to, from]``.
    """
    lag = _check_lag(lag)
    traj, n = _check_cell_traj(cell_traj, n_cells)
    starts = start_samples(traj.shape[0], lag, mode, start_mask)
    counts = np.zeros((n, n), dtype=np.int64)
    _count_kernel(traj, starts, lag, counts)
    return counts


@njit(cache=True)
def _count_kernel(traj, starts, lag, counts):
    n_p = traj.shape[1]
    for s in range(starts.shape[0]):
        t = starts[s]
        for p in range(n_p):
            a = traj[t, p]
            b = traj[t + lag, p]
            if a >= 0 and b >= 0:
                counts[b, a] += 1


def visited_cells(cell_traj, n_cells: int) -> np.ndarray:
    """Bool (n_cells,): cells that any particle occupies at any sample."""
    traj, n = _check_cell_traj(cell_traj, n_cells)
    flat = traj.ravel()
    return np.bincount(flat[flat >= 0], minlength=n) > 0


def parse_lag(text, samples_per_revolution: int) -> int:
    """Turn a lag given as ``"1rev"``, ``"0.5rev"`` or ``"20"`` (samples) into samples."""
    if isinstance(text, (int, np.integer)) and not isinstance(text, bool):
        return _check_lag(text)
    s = str(text).strip().lower()
    m = re.fullmatch(r"([0-9]*\.?[0-9]+)\s*(rev|revs|revolutions?)?", s)
    if not m:
        raise ValidationError(f"lag = {text!r} is not understood: give samples ('10') or "
                              "revolutions ('1rev', '0.5rev')")
    value = float(m.group(1))
    if m.group(2):
        samples = value * samples_per_revolution
        if abs(samples - round(samples)) > 1e-9 or round(samples) < 1:
            raise ValidationError(f"lag = {text!r} is {samples:g} samples at "
                                  f"{samples_per_revolution} samples per revolution; it must be "
                                  "a whole number >= 1")
        return int(round(samples))
    if value != int(value):
        raise ValidationError(f"lag = {text!r}: a lag in samples must be a whole number")
    return _check_lag(int(value))


# ---------------------------------------------------------------------- model
@dataclass(frozen=True, eq=False)
class TransitionModel:
    """An identified Markov operator with the counts it came from.

    Attributes
    ----------
    P : ndarray, shape (n, n)
        Column-stochastic transition matrix, ``P[to, from]``, for one step of ``lag`` samples.
    counts : ndarray, shape (n, n)
        Raw transition counts ``C[to, from]``.
    visited : ndarray of bool, shape (n,)
        Cells any particle visited (unvisited ones have ``P[i, i] = 1``).
    lag : int
        Step of the chain in samples.
    samples_per_revolution : int
        Samples per drum revolution of the data (``lag / samples_per_revolution`` revolutions per
        step).
    rpm : float or None
        Drum speed, when constant.
    grid : CellGrid or None
    scene : Scene or None
    mode : {"sliding", "strided"}
        How the counts were taken.
    effective_counts : ndarray, shape (n, n)
        Counts corrected for the correlation of sliding windows (``counts / lag`` for sliding
        counts with ``count_correction="lag"``, else the counts); they set the posterior width.
    count_correction : {"lag", "none"}
    prior : float
        Dirichlet pseudo-count added to every entry of the observed support.
    meta : dict
        Free-form scalars (stored as attributes).
    """

    P: np.ndarray
    counts: np.ndarray
    visited: np.ndarray
    lag: int
    samples_per_revolution: int
    rpm: float | None = None
    grid: object | None = None
    scene: object | None = None
    mode: str = "sliding"
    effective_counts: np.ndarray | None = None
    count_correction: str = "lag"
    prior: float = 0.0
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        P = np.array(self.P, dtype=float)
        n = P.shape[0] if P.ndim == 2 else -1
        if P.ndim != 2 or P.shape != (n, n) or n < 1:
            raise ValidationError(f"P has shape {P.shape}; a square (n, n) matrix is required")
        check_stochastic(P, "P")
        P.setflags(write=False)
        object.__setattr__(self, "P", P)
        C = np.array(self.counts)
        if C.shape != (n, n):
            raise ValidationError(f"counts has shape {C.shape}; {(n, n)} is required (like P)")
        C.setflags(write=False)
        object.__setattr__(self, "counts", C)
        vis = np.array(self.visited, dtype=bool)
        if vis.shape != (n,):
            raise ValidationError(f"visited has shape {vis.shape}; ({n},) is required")
        vis.setflags(write=False)
        object.__setattr__(self, "visited", vis)
        object.__setattr__(self, "lag", _check_lag(self.lag))
        spr = self.samples_per_revolution
        if isinstance(spr, bool) or not isinstance(spr, (int, np.integer)) or spr < 1:
            raise ValidationError(f"samples_per_revolution = {spr!r}; a positive integer is "
                                  "required")
        object.__setattr__(self, "samples_per_revolution", int(spr))
        if self.rpm is not None:
            rpm = float(self.rpm)
            object.__setattr__(self, "rpm", None if math.isnan(rpm) else rpm)
        if self.mode not in MODES:
            raise ValidationError(f"mode = {self.mode!r}; use one of {MODES}")
        if self.count_correction not in COUNT_CORRECTIONS:
            raise ValidationError(f"count_correction = {self.count_correction!r}; use one of "
                                  f"{COUNT_CORRECTIONS}")
        if self.effective_counts is None:
            eff = effective_counts(C, self.lag, self.mode, self.count_correction)
        else:
            eff = np.array(self.effective_counts, dtype=float)
            if eff.shape != (n, n):
                raise ValidationError(f"effective_counts has shape {eff.shape}; {(n, n)} is "
                                      "required")
        eff.setflags(write=False)
        object.__setattr__(self, "effective_counts", eff)
        prior = float(self.prior)
        if not (prior >= 0.0 and math.isfinite(prior)):
            raise ValidationError(f"prior = {self.prior!r}; a finite number >= 0 is required")
        object.__setattr__(self, "prior", prior)
        if self.grid is not None and getattr(self.grid, "n_cells", n) != n:
            raise ValidationError(f"grid has {self.grid.n_cells} cells but P has {n} states")

    # ------------------------------------------------------------------ shape and units
    @property
    def n_cells(self) -> int:
        return self.P.shape[0]

    @property
    def lag_revolutions(self) -> float:
        """Step of the chain in drum revolutions."""
        return self.lag / self.samples_per_revolution

    @property
    def n_transitions(self) -> int:
        return int(np.asarray(self.counts).sum())

    # ------------------------------------------------------------------ derived (cached)
    @cached_property
    def eigen(self):
        """:class:`drumctl.analysis.EigenModes` of P."""
        from drumctl.analysis import eigen_modes

        return eigen_modes(self.P)

    @cached_property
    def cdi(self) -> float:
        """The collective dynamics index of P (paper eq. 19)."""
        from drumctl.analysis import cdi

        return cdi(self.P)

    @cached_property
    def spatial(self):
        """``(sigma, U)`` of P - I (see :func:`drumctl.analysis.spatial_modes`)."""
        from drumctl.analysis import spatial_modes

        return spatial_modes(self.P)

    @cached_property
    def stationary(self) -> np.ndarray:
        from drumctl.analysis import stationary_distribution

        return stationary_distribution(self.P)

    # ------------------------------------------------------------------ uncertainty
    def sample_P(self, n: int, rng=None) -> np.ndarray:
        """Draw ``n`` posterior samples of P, shape (n, n_cells, n_cells).

        Each column ``i`` with counted exits is Dirichlet(``effective_counts[:, i] + prior``)
        over the entries observed in the counts (transitions never seen stay impossible);
        columns without exits keep their self-loop. See the module docstring for the method.

        Parameters
        ----------
        n : int
            Number of samples.
        rng : numpy.random.Generator or int, optional
            Random source (or seed); a seed reproduces the samples.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValidationError(f"n = {n!r}; a positive integer number of samples is required")
        rng = np.random.default_rng(rng)
        rows, cols, alpha = self._posterior_support
        m = self.n_cells
        out = np.zeros((int(n), m, m))
        fixed = ~np.isin(np.arange(m), cols)
        out[:, fixed, fixed] = 1.0
        if alpha.size == 0:
            return out
        g = rng.standard_gamma(alpha, size=(int(n), alpha.size))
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

    @cached_property
    def _posterior_support(self):
        C = np.asarray(self.counts)
        rows, cols = np.nonzero(C > 0)
        alpha = np.asarray(self.effective_counts)[rows, cols] + self.prior
        return rows, cols, alpha

    def posterior(self, func, n: int = 1000, rng=None, chunk: int = 200,
                  batched: bool = False) -> np.ndarray:
        """``func`` of ``n`` posterior samples of P, as an array of the results.

        With ``batched=True`` ``func`` receives a stack (k, n_cells, n_cells) of samples and
        returns k results, which avoids Python overhead per sample.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValidationError(f"n = {n!r}; a positive integer number of samples is required")
        rng = np.random.default_rng(rng)
        vals = []
        left = int(n)
        while left > 0:
            k = min(chunk, left)
            block = self.sample_P(k, rng)
            if batched:
                vals.extend(np.asarray(func(block)))
            else:
                vals.extend(func(p) for p in block)
            left -= k
        return np.asarray(vals)

    def credible_interval(self, func, level: float = 0.95, n: int = 1000, rng=None,
                          batched: bool = False):
        """Equal-tailed posterior credible interval ``(low, high)`` of ``func(P)``."""
        if not 0.0 < level < 1.0:
            raise ValidationError(f"level = {level!r}; it must lie in (0, 1)")
        vals = self.posterior(func, n, rng, batched=batched)
        q = [(1.0 - level) / 2.0, (1.0 + level) / 2.0]
        lo, hi = np.quantile(vals, q, axis=0)
        return lo, hi

    @cached_property
    def _active(self) -> np.ndarray:
        C = np.asarray(self.counts)
        return np.flatnonzero((C.sum(axis=0) > 0) | (C.sum(axis=1) > 0))

    @property
    def active(self) -> np.ndarray:
        """Indices of cells with a counted transition in or out.

        The other cells are isolated self-loops: each adds a mode ``r = 1, omega = 0`` and
        nothing else, so analyses of the dynamics can use ``P[np.ix_(active, active)]``, which
        is column-stochastic.
        """
        return self._active.copy()

    def _posterior_eigenvalues(self, n: int, rng) -> np.ndarray:
        keep = self._active
        if keep.size == 0:
            return np.zeros((int(n), 0), dtype=complex)
        return self.posterior(lambda S: np.linalg.eigvals(S[:, keep][:, :, keep]), n, rng,
                              batched=True)

    def cdi_samples(self, n: int = 1000, rng=None, r_min: float = 0.0) -> np.ndarray:
        """CDI of ``n`` posterior samples of P (modes with ``r > r_min`` only, if given).

        Cells without any counted transition in or out are left out of the eigenvalue problem:
        their self-loop adds ``r = 1, omega = 0``, i.e. nothing, to the CDI.
        """
        from drumctl.analysis import _cdi_from_eigs

        return np.asarray(_cdi_from_eigs(self._posterior_eigenvalues(n, rng), r_min),
                          dtype=float).reshape(int(n))

    def noise_radius(self, n: int = 100, rng=None) -> float:
        """Median spectral radius of ``P_sample - P`` over posterior samples.

        Eigenvalues of the estimate with ``r`` below this radius cannot be told apart from
        sampling noise.
        """
        keep = self._active
        if keep.size == 0:
            return 0.0
        P = np.asarray(self.P)[np.ix_(keep, keep)]
        radii = self.posterior(
            lambda S: np.abs(np.linalg.eigvals(S[:, keep][:, :, keep] - P)).max(axis=1), n,
            rng, batched=True)
        return float(np.median(radii))

    def cdi_interval(self, level: float = 0.95, n: int = 1000, rng=None):
        """Equal-tailed credible interval ``(low, high)`` of the CDI."""
        if not 0.0 < level < 1.0:
            raise ValidationError(f"level = {level!r}; it must lie in (0, 1)")
        vals = self.cdi_samples(n, rng)
        lo, hi = np.quantile(vals, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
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
        ``studies/bench_markov.py --accuracy``); quote them as posterior spread, with the bias.
        """
        if not 0.0 < level < 1.0:
            raise ValidationError(f"level = {level!r}; it must lie in (0, 1)")
        from drumctl.analysis import _cdi_from_eigs, cdi

        rng = np.random.default_rng(rng)
        eigs = self._posterior_eigenvalues(n, rng)
        q = [(1.0 - level) / 2.0, 0.5, (1.0 + level) / 2.0]
        lo, med, hi = np.quantile(_cdi_from_eigs(eigs, 0.0), q)
        c = self.cdi
        r_noise = self.noise_radius(min(int(n), 100), rng)
        resolved = cdi(self.P, r_min=r_noise)
        r_lo, _, r_hi = np.quantile(_cdi_from_eigs(eigs, r_noise), q)
        return CDISummary(float(c), float(level), float(lo), float(hi), float(med),
                          float(med - c), float(2 * c - med), float(2 * c - hi),
                          float(2 * c - lo), int(n), r_noise, float(resolved), float(r_lo),
                          float(r_hi))

    # ------------------------------------------------------------------ conversion
    @property
    def regime(self) -> str | None:
        """The flow regime observed in the bed the model was identified from (co-rotating
        share, free flight, surface shape; :mod:`drumctl.kinematics`), or None when the data
        had no velocities."""
        label = self.meta.get("regime")
        return None if label is None else str(label)

    def to_row_stochastic(self) -> np.ndarray:
        """``P.T``: the row-stochastic convention of deeptime / PyEMMA / msmtools."""
        return np.array(self.P.T)

    def summary(self) -> str:
        rpm = "n/a" if self.rpm is None else f"{self.rpm:g}"
        grid = self.grid.description if self.grid is not None else "no grid stored"
        return (f"TransitionModel: {self.n_cells} cells ({int(self.visited.sum())} visited), "
                f"lag {self.lag} samples = {self.lag_revolutions:g} rev, rpm {rpm}, "
                f"{self.n_transitions} transitions ({self.mode}), {grid}")

    # ------------------------------------------------------------------ files
    def write(self, path: str | Path) -> Path:
        """Write the model to HDF5 atomically (kind ``"transition_model"``)."""
        with atomic_h5(path, KIND, scene=self.scene) as fh:
            fh.create_dataset("P", data=self.P)
            fh.create_dataset("counts", data=self.counts)
            fh.create_dataset("effective_counts", data=self.effective_counts)
            fh.create_dataset("visited", data=self.visited)
            fh.attrs["lag"] = self.lag
            fh.attrs["samples_per_revolution"] = self.samples_per_revolution
            fh.attrs["rpm"] = np.nan if self.rpm is None else self.rpm
            fh.attrs["mode"] = self.mode
            fh.attrs["count_correction"] = self.count_correction
            fh.attrs["prior"] = self.prior
            for key, value in self.meta.items():
                fh.attrs[f"meta_{key}"] = value
            if self.grid is not None:
                self.grid.to_h5(fh.create_group("grid"))
        return Path(path)

    @classmethod
    def read(cls, path: str | Path) -> TransitionModel:
        """Read a model written by :meth:`write`."""
        from drumctl.cells import CellGrid

        with open_h5(path, KIND) as fh:
            try:
                P = fh["P"][()]
                counts = fh["counts"][()]
                eff = fh["effective_counts"][()]
                visited = fh["visited"][()]
                lag = int(fh.attrs["lag"])
                spr = int(fh.attrs["samples_per_revolution"])
                rpm = float(fh.attrs["rpm"])
                mode = attr_text(fh.attrs["mode"])
                corr = attr_text(fh.attrs["count_correction"])
                prior = float(fh.attrs["prior"])
            except KeyError as exc:
                raise StoreError(f"{path}: damaged transition model file, missing {exc}") \
                    from None
            grid = CellGrid.from_h5(fh["grid"]) if "grid" in fh else None
            meta = read_meta(fh)
            scene = read_scene(fh)
        return cls(P, counts, visited, lag, spr, None if math.isnan(rpm) else rpm, grid, scene,
                   mode, eff, corr, prior, meta)


@dataclass(frozen=True)
class CDISummary:
    """CDI of a model with uncertainty (see :meth:`TransitionModel.cdi_summary`).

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
        :meth:`TransitionModel.noise_radius`: eigenvalues below it are indistinguishable from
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


def check_stochastic(P, name: str = "P", atol: float = 1e-8) -> np.ndarray:
    """Raise unless ``P`` is a finite column-stochastic matrix, or a stack ``(..., n, n)`` of
    them (entries >= 0, columns sum to 1 within ``atol * (n + 1)``); returns it as float."""
    P = np.asarray(P, dtype=float)
    if P.ndim < 2 or P.shape[-1] != P.shape[-2] or P.shape[-1] < 1:
        raise ValidationError(f"{name} has shape {P.shape}; a square (n, n) matrix (or a stack "
                              "(..., n, n)) is required")
    if not np.all(np.isfinite(P)):
        raise ValidationError(f"{name} holds non-finite entries")
    if P.min() < -atol:
        where = np.unravel_index(np.argmin(P), P.shape)
        raise ValidationError(f"{name}{list(where)} = {P[where]:.3g} < 0; transition "
                              "probabilities must be >= 0")
    sums = P.sum(axis=-2)
    dev = np.abs(sums - 1.0)
    if dev.max() > atol * P.shape[-1] + atol:
        where = np.unravel_index(np.argmax(dev), dev.shape)
        raise ValidationError(f"column {where[-1]} of {name}{list(where[:-1]) or ''} sums to "
                              f"{sums[where]:.12g}; {name} must be column-stochastic "
                              "(P[to, from], every column sums to 1; transpose a row-stochastic "
                              "matrix)")
    return P


def effective_counts(counts, lag: int, mode: str, correction: str = "lag") -> np.ndarray:
    """Counts corrected for the overlap of sliding windows (see the module docstring)."""
    C = np.asarray(counts, dtype=float)
    if correction == "lag" and mode == "sliding":
        return C / lag
    return C.copy()


# ---------------------------------------------------------------------- estimators
def _row_normalise_columns(counts) -> np.ndarray:
    C = np.asarray(counts, dtype=float)
    tot = C.sum(axis=0)
    P = np.zeros_like(C)
    has = tot > 0
    P[:, has] = C[:, has] / tot[has]
    idx = np.flatnonzero(~has)
    P[idx, idx] = 1.0  # no exit seen: keep a self-loop so P stays stochastic
    return P


def estimate_from_counts(counts, *, lag: int, samples_per_revolution: int, rpm=None, grid=None,
                         scene=None, mode: str = "sliding", visited=None,
                         effective_counts=None, count_correction: str = "lag",
                         prior: float = 0.0, meta=None) -> TransitionModel:
    """Build a :class:`TransitionModel` from counts ``C[to, from]`` (paper eq. 8).

    ``visited`` defaults to cells with any counted transition in or out.
    """
    C = np.asarray(counts)
    if C.ndim != 2 or C.shape[0] != C.shape[1] or C.shape[0] < 1:
        raise ValidationError(f"counts has shape {C.shape}; a square (n, n) matrix C[to, from] "
                              "is required")
    if C.dtype.kind not in "iuf" or not np.all(np.isfinite(C)) or (C.size and C.min() < 0):
        raise ValidationError("counts must be finite numbers >= 0")
    if visited is None:
        visited = (C.sum(axis=0) > 0) | (C.sum(axis=1) > 0)
    return TransitionModel(_row_normalise_columns(C), C, visited, lag, samples_per_revolution,
                           rpm, grid, scene, mode, effective_counts, count_correction, prior,
                           dict(meta or {}))


def estimate(cell_traj, lag: int, *, rpm=None, scene=None, grid=None, mode: str = "sliding",
             samples_per_revolution: int | None = None, start_mask=None,
             n_cells: int | None = None, count_correction: str = "lag", prior: float = 0.0,
             meta=None) -> TransitionModel:
    """Estimate P from a cell trajectory.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
        Cell indices (-1: in no cell, ignored).
    lag : int
        Step of the chain in samples.
    rpm, scene, grid
        Metadata stored with the model. ``grid`` also fixes the number of cells.
    mode : {"sliding", "strided"}
        See :func:`count_transitions`.
    samples_per_revolution : int, optional
        Default: ``scene.run.samples_per_revolution`` with a scene, else ``lag`` (one step is
        taken to be one revolution).
    start_mask, n_cells
        See :func:`count_transitions`.
    count_correction : {"lag", "none"}
        How sliding counts are turned into effective counts for the posterior.
    prior : float
        Dirichlet pseudo-count on the observed support (0: posterior mean = the estimate).
    """
    if grid is not None:
        if n_cells is not None and n_cells != grid.n_cells:
            raise ValidationError(f"n_cells = {n_cells} disagrees with grid ({grid.n_cells} "
                                  "cells)")
        n_cells = grid.n_cells
    traj, n = _check_cell_traj(cell_traj, n_cells)
    lag = _check_lag(lag)
    if traj.shape[0] <= lag:
        raise ValidationError(f"cell_traj has {traj.shape[0]} samples; at least lag + 1 = "
                              f"{lag + 1} are needed for one transition")
    if samples_per_revolution is None:
        samples_per_revolution = scene.run.samples_per_revolution if scene is not None else lag
    C = count_transitions(traj, lag, mode, start_mask, n)
    return estimate_from_counts(C, lag=lag, samples_per_revolution=samples_per_revolution,
                                rpm=rpm, grid=grid, scene=scene, mode=mode,
                                visited=visited_cells(traj, n),
                                count_correction=count_correction, prior=prior, meta=meta)


def paper_eq8(cell_traj, lag: int, n_cells: int | None = None) -> np.ndarray:
    """P exactly as the paper's eq. (8) writes it: the per-step fractions averaged over steps.

    ``P[j, i] = mean_k  n_{i->j}(k) / n_i(k - 1)`` over the non-overlapping steps ``k`` of
    ``lag`` samples in which cell ``i`` is occupied at the start (eq. 8 divides by zero
    otherwise). :func:`estimate` instead pools the counts, ``sum_k n_{i->j}(k) / sum_k
    n_i(k - 1)``: the maximum-likelihood estimate, which weights steps by how many particles
    they carry. Both agree when the occupancy of every cell is the same at every step; cells
    never occupied get a self-loop here too.
    """
    lag = _check_lag(lag)
    traj, n = _check_cell_traj(cell_traj, n_cells)
    starts = start_samples(traj.shape[0], lag, "strided")
    total = np.zeros((n, n))
    steps = np.zeros(n)
    C = np.zeros((n, n), dtype=np.int64)
    for t in starts:
        C[:] = 0
        _count_kernel(traj, np.array([t], dtype=np.int64), lag, C)
        occ = C.sum(axis=0)
        has = occ > 0
        total[:, has] += C[:, has] / occ[has]
        steps += has
    P = np.zeros((n, n))
    seen = steps > 0
    P[:, seen] = total[:, seen] / steps[seen]
    idx = np.flatnonzero(~seen)
    P[idx, idx] = 1.0
    return P


def constant_rpm(rpm_per_sample) -> float | None:
    """The drum speed if it is the same (and finite) at every sample, else None."""
    r = np.asarray(rpm_per_sample, dtype=float)
    if r.size and np.all(np.isfinite(r)) and np.all(r == r[0]):
        return float(r[0])
    return None


def estimate_from_trajectory(traj, grid=None, lag=None, *, mode: str = "sliding",
                             drop_outside: bool = False, start_mask=None,
                             count_correction: str = "lag", prior: float = 0.0
                             ) -> TransitionModel:
    """Estimate P from a :class:`drumctl.trajectory.Trajectory`.

    Parameters
    ----------
    traj : Trajectory
    grid : CellGrid, optional
        Default: the paper's 88-cell grid for the trajectory's drum (needs ``traj.scene``).
    lag : int or str, optional
        Samples, or revolutions as ``"1rev"``; default one revolution.
    mode, start_mask, count_correction, prior
        See :func:`estimate`.
    drop_outside : bool
        Ignore samples of particles outside the drum instead of raising.

    Notes
    -----
    A trajectory with velocities and a scene also gives the model its observed flow regime
    (:func:`drumctl.kinematics.regime_meta`, in ``meta``; see :attr:`TransitionModel.regime`).
    """
    from drumctl.cells import CellGrid
    from drumctl.kinematics import regime_meta

    spr = traj.samples_per_revolution
    if grid is None:
        if traj.scene is None:
            raise ValidationError("grid is required: the trajectory carries no scene to take "
                                  "the drum diameter from")
        grid = CellGrid.paper(traj.scene.drum.diameter)
    lag = spr if lag is None else parse_lag(lag, spr)
    cells = grid.assign(traj.cross_section, drop_outside=drop_outside)
    meta = {"source": str(traj.meta.get("source", "trajectory")), "n_particles": traj.n_particles,
            "n_samples": traj.n_samples, **regime_meta(traj)}
    return estimate(cells, lag, rpm=constant_rpm(traj.rpm), scene=traj.scene, grid=grid,
                    mode=mode, samples_per_revolution=spr, start_mask=start_mask,
                    count_correction=count_correction, prior=prior, meta=meta)


# ---------------------------------------------------------------------- Chapman-Kolmogorov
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


def chapman_kolmogorov(cell_traj, lag: int, k_max: int = 5, *, mode: str = "sliding",
                       n_cells: int | None = None, n_noise: int = 50, rng=None) -> CKResult:
    """Compare ``P(lag)^k`` with ``P(k lag)`` for ``k = 1, ..., k_max``.

    Parameters
    ----------
    cell_traj : array_like of int, shape (n_samples, n_particles)
    lag : int
    k_max : int
        Largest multiple of the lag; the data need more than ``k_max * lag`` samples.
    mode, n_cells
        See :func:`count_transitions`.
    n_noise : int
        Posterior samples used for the noise level.
    rng : Generator or int, optional
    """
    lag = _check_lag(lag)
    if isinstance(k_max, bool) or not isinstance(k_max, (int, np.integer)) or k_max < 1:
        raise ValidationError(f"k_max = {k_max!r}; a positive integer is required")
    traj, n = _check_cell_traj(cell_traj, n_cells)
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
        tv = 0.5 * np.abs(Pk - mk.P).sum(axis=0)
        err[idx] = np.average(tv[has], weights=w[has]) if has.any() else 0.0
        mx[idx] = tv[has].max() if has.any() else 0.0
        samples = mk.sample_P(n_noise, rng)
        tv_s = 0.5 * np.abs(samples - mk.P[None]).sum(axis=1)  # (n_noise, n)
        noise[idx] = np.average(tv_s[:, has].mean(axis=0), weights=w[has]) if has.any() else 0.0
    return CKResult(ks, pred, est, err, mx, noise, lag)
