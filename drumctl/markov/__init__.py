"""Markov-chain operator P of a drum: count cell transitions, estimate P, quantify its uncertainty,
and pool the transients and start-ups of runs by speed (identification lives here, only here).

Modules: :mod:`~drumctl.markov.counting` (cell trajectories to counts),
:mod:`~drumctl.markov.model` (:class:`TransitionModel`, estimators, file),
:mod:`~drumctl.markov.posterior` (:class:`Posterior`, :class:`CDISummary`),
:mod:`~drumctl.markov.ck` (the Chapman-Kolmogorov test), :mod:`~drumctl.markov.pooling`
(transient and start-up counts by speed, for the surrogate). Everything public is importable
from ``drumctl.markov``.

Conventions (see the design notes): ``P[to, from]`` is column-stochastic, ``S_next = P @ S`` with
``S`` the fraction of particles per cell, and one step is ``lag`` samples (one drum revolution by
default). deeptime/PyEMMA/msmtools use the row-stochastic transpose; convert at the boundary.

Estimation pools the counts of all steps, ``P[j, i] = C[j, i] / sum_j C[j, i]``: the fraction of
particles that start in cell ``i`` and are in cell ``j`` one lag later (the maximum-likelihood
estimate). The paper's eq. (8) as printed averages the per-step fractions instead;
:func:`paper_eq8` computes that form for comparison. Cells with no counted exit keep a
self-loop so that P stays stochastic; :attr:`TransitionModel.visited` records which cells any
particle visited.

Uncertainty (:attr:`TransitionModel.posterior`) is a Bayesian posterior: each column of P is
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
transitions per cell are few (``python -m studies.bench_markov --accuracy`` measures their
coverage).
"""


from drumctl.markov.ck import CKResult, chapman_kolmogorov
from drumctl.markov.counting import (
    MODES,
    cell_distributions,
    count_transitions,
    occupancy,
    paper_eq8,
    parse_lag,
    start_samples,
    visited_cells,
)
from drumctl.markov.model import (
    COUNT_CORRECTIONS,
    KIND,
    TransitionModel,
    constant_rpm,
    effective_counts,
    estimate,
    estimate_from_counts,
    estimate_from_trajectory,
)
from drumctl.markov.pooling import (
    fill_trap_columns,
    lag_in_samples,
    pool_chained_steps,
    pool_counts_by_speed,
    pool_startups,
    pool_steps,
    pool_transients,
    startup_counts,
    startup_revolution_counts,
    step_counts,
    with_startup_runs,
    with_step_runs,
    with_transients,
)
from drumctl.markov.posterior import CDISummary, Posterior
from drumctl.markov.resampling import CDIEstimate, cdi_estimate, unit_counts
from drumctl.stochastic import check_stochastic

__all__ = [
    "CDIEstimate", "CDISummary", "CKResult", "COUNT_CORRECTIONS", "KIND", "MODES", "Posterior",
    "TransitionModel", "cdi_estimate", "cell_distributions", "chapman_kolmogorov",
    "check_stochastic", "constant_rpm", "count_transitions", "effective_counts", "estimate",
    "estimate_from_counts", "estimate_from_trajectory", "fill_trap_columns", "lag_in_samples",
    "occupancy", "paper_eq8", "parse_lag", "pool_chained_steps", "pool_counts_by_speed",
    "pool_startups", "pool_steps",
    "pool_transients", "start_samples", "startup_counts",
    "startup_revolution_counts", "step_counts", "unit_counts",
    "visited_cells", "with_startup_runs", "with_step_runs", "with_transients",
]
