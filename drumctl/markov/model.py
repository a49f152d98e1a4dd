"""The identified operator: :class:`TransitionModel` (P with the counts it came from), its
estimators and its file.

Estimation pools the counts of all steps, ``P[j, i] = C[j, i] / sum_j C[j, i]``: the fraction of
particles that start in cell ``i`` and are in cell ``j`` one lag later (the maximum-likelihood
estimate; :func:`drumctl.markov.paper_eq8` computes the paper's eq. 8 as printed). Cells with no
counted exit keep a self-loop so that P stays stochastic; :attr:`TransitionModel.visited` records
which cells any particle visited.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from drumctl.analysis import cdi, eigen_modes, spatial_modes, stationary_distribution
from drumctl.cells import CellGrid
from drumctl.errors import StoreError, ValidationError, check_integer
from drumctl.kinematics import regime_meta
from drumctl.markov.counting import (
    MODES,
    check_cell_traj,
    check_lag,
    count_transitions,
    parse_lag,
    visited_cells,
)
from drumctl.markov.posterior import CDISummary, Posterior
from drumctl.markov.resampling import RESAMPLES, CDIEstimate, cdi_estimate, check_unit_counts
from drumctl.markov.resampling import unit_counts as split_counts
from drumctl.scene import read_scene
from drumctl.stochastic import check_stochastic, counts_to_P
from drumctl.store import atomic_h5, attr_text, open_h5, read_meta

KIND = "transition_model"
"""The ``drumctl_kind`` of a transition-model file."""

COUNT_CORRECTIONS = ("lag", "none")
"""How sliding counts become effective counts (see :func:`effective_counts`)."""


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
    unit_counts : ndarray, shape (groups, blocks, n, n), or None
        The counts split by particle group and revolution block
        (:func:`drumctl.markov.unit_counts`; they sum to ``counts``), behind the headline CDI
        (:meth:`cdi_estimate`). None for a model built from bare counts.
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
    unit_counts: np.ndarray | None = None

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
        object.__setattr__(self, "lag", check_lag(self.lag))
        object.__setattr__(self, "samples_per_revolution",
                           check_integer("samples_per_revolution", self.samples_per_revolution, 1))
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
        if self.unit_counts is not None:
            U = check_unit_counts(self.unit_counts, n)
            U = np.array(U, dtype=np.int32 if U.max(initial=0) < 2**31 else np.int64)
            if not np.array_equal(U.sum(axis=(0, 1)), C):
                raise ValidationError("unit_counts do not sum to counts: they must split the "
                                      "same transitions by particle group and revolution block")
            U.setflags(write=False)
            object.__setattr__(self, "unit_counts", U)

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
        return eigen_modes(self.P)

    @cached_property
    def cdi(self) -> float:
        """The collective dynamics index of P (paper eq. 19)."""
        return cdi(self.P)

    @cached_property
    def spatial(self):
        """``(sigma, U)`` of P - I (see :func:`drumctl.analysis.spatial_modes`)."""
        return spatial_modes(self.P)

    @cached_property
    def stationary(self) -> np.ndarray:
        """The stationary distribution of P (:func:`drumctl.analysis.stationary_distribution`)."""
        return stationary_distribution(self.P)

    # ------------------------------------------------------------------ uncertainty
    @cached_property
    def posterior(self) -> Posterior:
        """The Bayesian posterior of P (:class:`drumctl.markov.Posterior`): samples, credible
        intervals, the CDI summary."""
        return Posterior(self.P, self.counts, self.effective_counts, self.prior)

    def sample_P(self, n: int, rng=None) -> np.ndarray:
        """Posterior samples of P, shape (n, n_cells, n_cells) (:meth:`Posterior.sample`).

        Parameters
        ----------
        n, rng
            As in :meth:`Posterior.sample`.
        """
        return self.posterior.sample(n, rng)

    def credible_interval(self, func, level: float = 0.95, n: int = 1000, rng=None,
                          batched: bool = False):
        """Credible interval of ``func(P)`` (:meth:`Posterior.credible_interval`).

        Parameters
        ----------
        func, level, n, rng, batched
            As in :meth:`Posterior.credible_interval`.
        """
        return self.posterior.credible_interval(func, level, n, rng, batched)

    def cdi_samples(self, n: int = 1000, rng=None, r_min: float = 0.0) -> np.ndarray:
        """CDI of posterior samples of P (:meth:`Posterior.cdi_samples`).

        Parameters
        ----------
        n, rng, r_min
            As in :meth:`Posterior.cdi_samples`.
        """
        return self.posterior.cdi_samples(n, rng, r_min)

    def noise_radius(self, n: int = 100, rng=None) -> float:
        """Radius below which eigenvalues are sampling noise (:meth:`Posterior.noise_radius`).

        Parameters
        ----------
        n, rng
            As in :meth:`Posterior.noise_radius`.
        """
        return self.posterior.noise_radius(n, rng)

    def cdi_interval(self, level: float = 0.95, n: int = 1000, rng=None):
        """Credible interval ``(low, high)`` of the CDI (:meth:`Posterior.cdi_interval`).

        Parameters
        ----------
        level, n, rng
            As in :meth:`Posterior.cdi_interval`.
        """
        return self.posterior.cdi_interval(level, n, rng)

    def cdi_summary(self, level: float = 0.95, n: int = 1000, rng=None) -> CDISummary:
        """The CDI with its interval and finite-data bias (:meth:`Posterior.cdi_summary`).

        Parameters
        ----------
        level, n, rng
            As in :meth:`Posterior.cdi_summary`.
        """
        return self.posterior.cdi_summary(level, n, rng)

    def cdi_estimate(self, level: float = 0.95, n: int = RESAMPLES, rng=0) -> CDIEstimate:
        """The headline CDI with its interval (:func:`drumctl.markov.cdi_estimate`).

        Parameters
        ----------
        level, n, rng
            As in :func:`drumctl.markov.cdi_estimate` (with an integer seed the same
            arguments give the same figures, computed once).

        Raises
        ------
        ValidationError
            If the model has no :attr:`unit_counts` (it was built from bare counts).
        """
        if self.unit_counts is None:
            raise ValidationError("this model carries no unit counts (it was built from bare "
                                  "counts, or by a drumctl before 0.9): identify it from a "
                                  "trajectory (drumctl identify) for the headline CDI")
        if not isinstance(rng, int):  # a Generator's next draws differ: nothing to reuse
            return cdi_estimate(self.unit_counts, level=level, n=n, rng=rng)
        key = (float(level), int(n), rng)
        cache = self.__dict__.setdefault("_cdi_estimates", {})
        if key not in cache:
            cache[key] = cdi_estimate(self.unit_counts, level=level, n=n, rng=rng)
        return cache[key]

    @property
    def active(self) -> np.ndarray:
        """Indices of cells with a counted transition in or out (:attr:`Posterior.active`)."""
        return self.posterior.active.copy()

    @property
    def exits(self) -> np.ndarray:
        """Bool (n,): cells with at least one counted transition out."""
        return np.asarray(self.counts).sum(axis=0) > 0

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
        """Write the model to HDF5 atomically (kind ``"transition_model"``).

        Parameters
        ----------
        path : path-like
            The file.
        """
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
            if self.unit_counts is not None:
                fh.create_dataset("unit_counts", data=self.unit_counts, compression="gzip",
                                  shuffle=True)
        return Path(path)

    @classmethod
    def read(cls, path: str | Path) -> TransitionModel:
        """Read a model written by :meth:`write`.

        Parameters
        ----------
        path : path-like
            A file of kind ``"transition_model"``.
        """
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
            units = fh["unit_counts"][()] if "unit_counts" in fh else None
        return cls(P, counts, visited, lag, spr, None if math.isnan(rpm) else rpm, grid, scene,
                   mode, eff, corr, prior, meta, units)


def effective_counts(counts, lag: int, mode: str, correction: str = "lag") -> np.ndarray:
    """Counts corrected for the overlap of sliding windows (see :mod:`drumctl.markov`).

    Parameters
    ----------
    counts : array_like, shape (n, n)
        Raw counts ``C[to, from]``.
    lag : int
        Step in samples.
    mode : {"sliding", "strided"}
        How the counts were taken.
    correction : {"lag", "none"}
        ``"lag"``: sliding counts are divided by the lag (each particle adds about one
        independent transition per lag); ``"none"``: the counts as they are.
    """
    C = np.asarray(counts, dtype=float)
    if correction == "lag" and mode == "sliding":
        return C / lag
    return C.copy()


# ---------------------------------------------------------------------- estimators
def estimate_from_counts(counts, *, lag: int, samples_per_revolution: int, rpm=None, grid=None,
                         scene=None, mode: str = "sliding", visited=None,
                         effective_counts=None, count_correction: str = "lag",
                         prior: float = 0.0, meta=None, unit_counts=None) -> TransitionModel:
    """Build a :class:`TransitionModel` from counts ``C[to, from]`` (paper eq. 8).

    ``visited`` defaults to cells with any counted transition in or out.

    Parameters
    ----------
    counts : array_like, shape (n, n)
        ``C[to, from]``, finite and >= 0.
    lag : int
        Step of the chain in samples.
    samples_per_revolution : int
        Samples per drum revolution of the data.
    rpm, grid, scene
        Metadata stored with the model (see :class:`TransitionModel`).
    mode : {"sliding", "strided"}
        How the counts were taken.
    visited : array_like of bool, shape (n,), optional
        Default: cells with any counted transition in or out.
    effective_counts : array_like, shape (n, n), optional
        Default: from the counts (:func:`effective_counts`).
    count_correction : {"lag", "none"}
        See :func:`effective_counts`.
    prior : float
        Dirichlet pseudo-count on the observed support.
    meta : dict, optional
        Scalars stored with the model.
    unit_counts : array_like, shape (groups, blocks, n, n), optional
        The same counts split by particle group and revolution block (see
        :class:`TransitionModel`).
    """
    C = np.asarray(counts)
    if C.ndim != 2 or C.shape[0] != C.shape[1] or C.shape[0] < 1:
        raise ValidationError(f"counts has shape {C.shape}; a square (n, n) matrix C[to, from] "
                              "is required")
    if C.dtype.kind not in "iuf" or not np.all(np.isfinite(C)) or (C.size and C.min() < 0):
        raise ValidationError("counts must be finite numbers >= 0")
    if visited is None:
        visited = (C.sum(axis=0) > 0) | (C.sum(axis=1) > 0)
    return TransitionModel(counts_to_P(C), C, visited, lag, samples_per_revolution,
                           rpm, grid, scene, mode, effective_counts, count_correction, prior,
                           dict(meta or {}), unit_counts)


def estimate(cell_traj, lag: int, *, rpm=None, scene=None, grid=None, mode: str = "sliding",
             samples_per_revolution: int | None = None, start_mask=None,
             n_cells: int | None = None, count_correction: str = "lag", prior: float = 0.0,
             meta=None) -> TransitionModel:
    """Estimate P from a cell trajectory.

    Parameters
    ----------
    meta : dict, optional
        Scalars stored with the model.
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
    traj, n = check_cell_traj(cell_traj, n_cells)
    lag = check_lag(lag)
    if traj.shape[0] <= lag:
        raise ValidationError(f"cell_traj has {traj.shape[0]} samples; at least lag + 1 = "
                              f"{lag + 1} are needed for one transition")
    if samples_per_revolution is None:
        samples_per_revolution = scene.run.samples_per_revolution if scene is not None else lag
    C = count_transitions(traj, lag, mode, start_mask, n)
    units = split_counts(traj, lag, samples_per_revolution=samples_per_revolution, mode=mode,
                         start_mask=start_mask, n_cells=n)
    return estimate_from_counts(C, lag=lag, samples_per_revolution=samples_per_revolution,
                                rpm=rpm, grid=grid, scene=scene, mode=mode,
                                visited=visited_cells(traj, n),
                                count_correction=count_correction, prior=prior, meta=meta,
                                unit_counts=units)


def constant_rpm(rpm_per_sample) -> float | None:
    """The drum speed if it is the same (and finite) at every sample, else None.

    Parameters
    ----------
    rpm_per_sample : array_like
        The speed at each sample, rpm.
    """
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
