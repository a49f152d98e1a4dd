"""Figures in the style of the paper. matplotlib is imported only when a function is called.

Every drawing function takes ``ax=None`` (or ``axes=None``; a new figure is made) and returns
what it drew on. Result objects hand their figures off to this module
(:meth:`drumctl.schedule.ScheduleResult.plot` calls :func:`schedule`). Figures meant for a file
come from :func:`new_figure` (drawn off-screen) and go out through :func:`save` (written
atomically, then closed).
"""

from __future__ import annotations

import math

import numpy as np

from drumctl.errors import ValidationError
from drumctl.regimes import observed_bands, regime_bands

# The paper's Fig. 5 colour table for u1 ("percentage particle movement"): five bins of
# particles moving in (u > 0), exactly zero (no particles), five bins moving out (u < 0). The
# extracted paper text keeps the layout and the outer edge 0.1 but not the inner edges; the inner
# edges below are ours, chosen to split the entries of a unit-norm u1 over ~88 cells (typical
# magnitude 1/sqrt(88) ~ 0.1) into readable classes.
U1_EDGES = (0.1, 0.05, 0.02, 0.01)
U1_COLOURS = (
    "#67000d", "#cb181d", "#fb6a4a", "#fcae91", "#fee5d9",  # in: > 0.1 ... (0, 0.01]
    "#ffffff",                                             # = 0
    "#deebf7", "#9ecae1", "#6baed6", "#2171b5", "#08306b",  # out: [-0.01, 0) ... < -0.1
)


def u1_bin_labels() -> list[str]:
    """Labels of the Fig. 5 bins, in the order of :data:`U1_COLOURS`."""
    e = U1_EDGES
    pos = [f"{e[0]:g} < u"] + [f"{e[k + 1]:g} < u <= {e[k]:g}" for k in range(len(e) - 1)] + [
        f"0 < u <= {e[-1]:g}"]
    neg = [f"-{e[-1]:g} <= u < 0"] + [f"-{e[k]:g} <= u < -{e[k + 1]:g}"
                                     for k in range(len(e) - 2, -1, -1)] + [f"u < -{e[0]:g}"]
    return pos + ["u = 0"] + neg


def u1_bins(values, zero_tol: float = 1e-12) -> np.ndarray:
    """Index into :data:`U1_COLOURS` of every entry of u1 (``|u| <= zero_tol`` counts as 0).

    Parameters
    ----------
    values : array_like
        Entries of u1.
    zero_tol : float
        Magnitudes up to this count as zero.
    """
    u = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(u)):
        raise ValidationError("values hold non-finite entries")
    e = np.asarray(U1_EDGES)
    n_side = len(e) + 1
    mag = np.abs(u)
    # 0 for |u| > e[0], 1 for e[1] < |u| <= e[0], ..., len(e) for 0 < |u| <= e[-1]
    level = np.sum(mag[..., None] <= e, axis=-1)
    out = np.where(u > 0, level, 2 * n_side - level)
    out = np.where(mag <= zero_tol, n_side, out)
    return out.astype(int)


def _plt():
    import matplotlib.pyplot as plt

    return plt


def new_figure(nrows: int = 1, ncols: int = 1, **subplots_kw):
    """A figure meant for a file: drawn off-screen (the Agg backend), so no display is needed.

    Parameters
    ----------
    nrows, ncols : int
        The grid of axes.
    **subplots_kw
        Passed to :func:`matplotlib.pyplot.subplots` (``figsize``, ``sharex``, ...).

    Returns
    -------
    (Figure, Axes or ndarray of Axes)
    """
    import matplotlib

    matplotlib.use("Agg")
    return _plt().subplots(nrows, ncols, **subplots_kw)


def save(fig, path, *, dpi: int = 120, tight: bool = True, **savefig_kw):
    """Write ``fig`` to ``path`` atomically (the format follows the suffix), then close it.

    Parameters
    ----------
    fig : Figure
        The figure.
    path : path-like
        Where it goes (a missing folder is created below one that exists).
    dpi : int
        Resolution.
    tight : bool
        Lay the axes out tightly first (``fig.tight_layout()``).
    **savefig_kw
        Passed to :meth:`matplotlib.figure.Figure.savefig` (``bbox_inches``, ...).

    Returns
    -------
    Path
    """
    from drumctl.store import save_figure

    if tight:
        fig.tight_layout()
    try:
        return save_figure(fig, path, dpi=dpi, **savefig_kw)
    finally:
        _plt().close(fig)


def _axes(ax, **subplot_kw):
    if ax is None:
        _, ax = _plt().subplots(subplot_kw=subplot_kw or None)
    return ax


def _matrix(P):
    A = getattr(P, "P", P)  # a TransitionModel works too
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValidationError(f"P has shape {A.shape}; a square matrix is required")
    return A


def cell_map(grid, values, ax=None, *, scheme: str = "u1", cmap: str = "viridis",
             vmin=None, vmax=None, colorbar: bool = True, legend: bool = True,
             labels: bool = False, title: str | None = None, zero_tol: float = 1e-12):
    """Draw one value per cell on the drum cross-section.

    Parameters
    ----------
    ax : Axes, optional
        Where to draw (default: a new figure).
    cmap : str
        Colour map of the ``"continuous"`` scheme.
    vmin, vmax : float, optional
        Its limits (default: the values' range).
    colorbar : bool
        Draw the colour bar (``"continuous"``).
    legend : bool
        Draw the Fig. 5 legend (``"u1"``).
    title : str, optional
        The title.
    zero_tol : float
        See :func:`u1_bins`.
    grid : CellGrid
    values : array_like, shape (n_cells,)
        E.g. ``u1`` from :func:`drumctl.analysis.spatial_modes` or a distribution.
    scheme : {"u1", "continuous"}
        ``"u1"``: the paper's Fig. 5 colour table (:data:`U1_EDGES`, :data:`U1_COLOURS`) with
        its legend; ``"continuous"``: a colour map with a colour bar.
    labels : bool
        Write the cell index at each cell centre.
    """
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Circle, Patch

    v = np.asarray(values, dtype=float)
    if v.shape != (grid.n_cells,):
        raise ValidationError(f"values has shape {v.shape}; ({grid.n_cells},) is required (one "
                              "per cell)")
    if scheme not in ("u1", "continuous"):
        raise ValidationError(f"scheme = {scheme!r}; use 'u1' or 'continuous'")
    ax = _axes(ax)
    polys = PolyCollection(grid.outlines, edgecolors="0.4", linewidths=0.5)
    if scheme == "u1":
        polys.set_facecolor([U1_COLOURS[b] for b in u1_bins(v, zero_tol)])
    else:
        polys.set_array(v)
        polys.set_cmap(cmap)
        polys.set_clim(vmin if vmin is not None else np.nanmin(v),
                       vmax if vmax is not None else np.nanmax(v))
    ax.add_collection(polys)
    ax.add_patch(Circle((0, 0), grid.radius, fill=False, edgecolor="k", linewidth=1.2))
    if labels:
        for i, (x, y) in enumerate(grid.centres):
            ax.text(x, y, str(i), ha="center", va="center", fontsize=6)
    if scheme == "u1" and legend:
        handles = [Patch(facecolor=c, edgecolor="0.4", label=lab)
                   for c, lab in zip(U1_COLOURS, u1_bin_labels())]
        ax.legend(handles=handles, fontsize=6, loc="center left", bbox_to_anchor=(1.02, 0.5),
                  title="u1 (movement)", title_fontsize=7)
    elif scheme == "continuous" and colorbar:
        ax.figure.colorbar(polys, ax=ax)
    r = grid.radius * 1.05
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    return ax


def eigenvalues(P, ax=None, *, annotate: int = 0, title: str | None = None):
    """Eigenvalues of P in the complex plane with the unit circle.

    ``annotate`` labels the first that many modes (sorted as in
    :func:`drumctl.analysis.modes`) with ``r`` and ``omega``. For a TransitionModel only the
    cells with transitions are used (each other cell would add an eigenvalue at 1).

    Parameters
    ----------
    P : array_like or TransitionModel
        ``P[to, from]``.
    ax : Axes, optional
        Where to draw (default: a new figure).
    annotate : int
        Modes to label.
    title : str, optional
        The title.
    """
    from drumctl.analysis import eigen_modes

    A = _matrix(P)
    active = getattr(P, "active", None)
    if active is not None and 0 < active.size < A.shape[0]:
        A = A[np.ix_(active, active)]
    m = eigen_modes(A)
    ax = _axes(ax)
    t = np.linspace(0, 2 * np.pi, 361)
    ax.plot(np.cos(t), np.sin(t), color="0.5", linewidth=0.8)
    ax.axhline(0, color="0.8", linewidth=0.5)
    ax.axvline(0, color="0.8", linewidth=0.5)
    ax.scatter(m.values.real, m.values.imag, s=14, color="C0", zorder=3)
    for k in range(min(annotate, m.r.size)):
        ax.annotate(f"r={m.r[k]:.2f}, w={m.omega[k]:.2f}", (m.values[k].real, m.values[k].imag),
                    fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.set_aspect("equal")
    ax.set_xlabel("Re(lambda)")
    ax.set_ylabel("Im(lambda)")
    ax.set_title(title or "eigenvalues of P")
    return ax


def transition_matrix(P, ax=None, *, log: bool = True, floor: float = 1e-4,
                      colorbar: bool = True, title: str | None = None):
    """P as a heat map (rows: to-cell, columns: from-cell); log colour scale by default.

    Parameters
    ----------
    P : array_like or TransitionModel
        ``P[to, from]``.
    ax : Axes, optional
        Where to draw (default: a new figure).
    log : bool
        Logarithmic colour scale.
    floor : float
        Smallest probability drawn on the log scale.
    colorbar : bool
        Draw the colour bar.
    title : str, optional
        The title.
    """
    from matplotlib.colors import LogNorm

    A = _matrix(P)
    ax = _axes(ax)
    if log:
        im = ax.imshow(np.maximum(A, floor), norm=LogNorm(vmin=floor, vmax=1.0), cmap="magma_r",
                       interpolation="nearest")
    else:
        im = ax.imshow(A, vmin=0.0, vmax=max(A.max(), 1e-12), cmap="magma_r",
                       interpolation="nearest")
    if colorbar:
        ax.figure.colorbar(im, ax=ax, label="transition probability")
    ax.set_xlabel("from cell")
    ax.set_ylabel("to cell")
    ax.set_title(title or "P[to, from]")
    return ax


_BAND_COLOURS = {"rolling": "#e5f5e0", "cascading": "#deebf7", "cataracting": "#fee6ce",
                 "centrifuging": "#f2f0f7"}


def cdi_vs_rpm(rpm, cdi, low=None, high=None, labels=None, ax=None, *, paper_bands: bool = True,
               scene=None, title: str | None = None):
    """CDI against drum speed with its intervals and regime bands (the paper's Fig. 3).

    Parameters
    ----------
    ax : Axes, optional
        Where to draw (default: a new figure).
    scene : Scene, optional
        The drum the paper's bands are scaled to (default: the paper's).
    title : str, optional
        The title.
    rpm, cdi : array_like, shape (m,)
    low, high : array_like, shape (m,), optional
        Interval bounds drawn as error bars.
    labels : sequence of str, shape (m,), optional
        The regime observed in the bed at each speed (e.g. ``TransitionModel.regime``); the
        background is shaded and named by them (:func:`observed_bands`).
    paper_bands : bool
        Also draw the paper's regime table (scaled to ``scene`` by its critical speed,
        :func:`drumctl.regimes.regime_bands`) as a thin strip along the bottom, labelled as the
        paper's: a reference, not a label of these data.
    """
    x = np.asarray(rpm, dtype=float)
    y = np.asarray(cdi, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValidationError(f"rpm has shape {x.shape} and cdi {y.shape}; equal 1-D shapes "
                              "are required")
    if (low is None) != (high is None):
        raise ValidationError("give both low and high, or neither")
    if labels is not None and len(labels) != x.size:
        raise ValidationError(f"labels has {len(labels)} entries; one per speed ({x.size}) is "
                              "required")
    ax = _axes(ax)
    top = x.max() * 1.1 if x.size else 1.0
    if labels is not None and x.size:
        for name, lo, hi in observed_bands(x, labels):
            ax.axvspan(lo, hi, color=_BAND_COLOURS.get(name, "0.95"), zorder=0)
            ax.text(0.5 * (lo + hi), 1.0, name, transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=7)
    if paper_bands:
        for name, lo, hi in regime_bands(scene):
            hi_draw = min(hi, max(top, lo)) if math.isinf(hi) else hi
            if hi_draw <= lo:
                continue
            ax.axvspan(lo, hi_draw, ymin=0.0, ymax=0.035, color=_BAND_COLOURS.get(name, "0.95"),
                       ec="0.6", lw=0.5, zorder=1)
        ax.text(0.01, 0.045, "paper's regime bands", transform=ax.transAxes, fontsize=6,
                color="0.4", va="bottom")
    order = np.argsort(x)
    if low is not None:
        lo_, hi_ = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
        if lo_.shape != x.shape or hi_.shape != x.shape:
            raise ValidationError("low and high must have the shape of rpm")
        yerr = np.vstack([np.maximum(y - lo_, 0), np.maximum(hi_ - y, 0)])[:, order]
        ax.errorbar(x[order], y[order], yerr=yerr, marker="o", capsize=3, color="C3")
    else:
        ax.plot(x[order], y[order], marker="o", color="C3")
    ax.set_xlabel("drum speed (rpm)")
    ax.set_ylabel("CDI = sum r |omega|")
    if title:
        ax.set_title(title, pad=14)
    return ax


def sweep_cdi(result, path):
    """Write the CDI-against-rpm figure of a :class:`drumctl.sweep.SweepResult` to ``path``:
    CDI with its interval, shaded by the regime observed at each speed, the paper's bands as a
    reference strip.

    Parameters
    ----------
    result : SweepResult
        A sweep with finished speeds.
    path : path-like
        The image file.
    """
    done = result.finished
    fig, ax = new_figure(figsize=(6, 4))
    rpm = [j.rpm for j in done]
    cdi_vs_rpm(rpm, [j.summary["cdi"] for j in done],
               low=[j.summary["cdi_low"] for j in done],
               high=[j.summary["cdi_high"] for j in done],
               labels=[j.summary["regime"] for j in done], scene=result.scene, ax=ax)
    ax.plot(rpm, [j.summary["cdi_raw"] for j in done], "o", mfc="none", color="0.3", ms=4,
            label="eq. 19 of the estimated P, bias included")
    ax.lines[0].set_label("CDI, 95 % interval (particles and revolutions resampled)")
    ax.legend(fontsize=7, loc="best")
    return save(fig, path, dpi=120)


def chapman_kolmogorov(result, ax=None, *, title: str | None = None):
    """Chapman-Kolmogorov error against k with the finite-data noise level.

    ``result`` is a :class:`drumctl.markov.CKResult`.

    Parameters
    ----------
    result : CKResult
        From :func:`drumctl.markov.chapman_kolmogorov`.
    ax : Axes, optional
        Where to draw (default: a new figure).
    title : str, optional
        The title.
    """
    ax = _axes(ax)
    k = np.asarray(result.k)
    ax.fill_between(k, 0, 2 * np.asarray(result.noise), color="0.85",
                    label="2 x finite-data noise")
    ax.plot(k, result.error, marker="o", label="mean TV(P(tau)^k, P(k tau))")
    ax.plot(k, result.max_error, marker="^", linestyle="--", label="max TV over cells")
    ax.set_xlabel("k (multiples of the lag)")
    ax.set_ylabel("total-variation distance")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7)
    ax.set_title(title or f"Chapman-Kolmogorov test (lag {result.lag} samples)")
    return ax


def schedule(result, axes=None):
    """A designed speed schedule: speed per revolution, and the distance to its target with
    the tolerance and the revolution where it is reached.

    Parameters
    ----------
    result : ScheduleResult
        From :func:`drumctl.schedule.design_schedule` or a solver.
    axes : pair of Axes, optional
        Where to draw (default: a new figure with two panels).

    Returns
    -------
    pair of Axes
    """
    if axes is None:
        _, axes = _plt().subplots(2, 1, sharex=True, figsize=(6.5, 5.0))
    a0, a1 = axes
    K = result.rpm.size
    a0.step(np.arange(K + 1), np.concatenate([result.rpm, result.rpm[-1:]]), where="post")
    a0.axhline(result.problem.from_rpm, color="0.6", lw=0.8, ls=":")
    a0.set_ylabel("drum speed (rpm)")
    a0.set_title(result.problem.target.description, fontsize=8)
    a1.plot(np.arange(K + 1), result.distance, marker=".")
    a1.axhline(result.problem.target.tolerance, color="C3", ls="--", lw=0.8, label="tolerance")
    if result.reached_at is not None:
        a1.axvline(result.reached_at, color="C2", lw=0.8, label="reached")
    a1.set_xlabel("revolution")
    a1.set_ylabel("TV distance to target")
    a1.legend(fontsize=8)
    return axes


def prediction(schedule, fraction, tv, axes=None, *, title: str | None = None):
    """A surrogate prediction over a speed schedule: the speeds, the fraction of the followed
    particles still in their start cells and the distance to the steady bed.

    Parameters
    ----------
    schedule : array_like, shape (K,)
        Speed per revolution, rpm.
    fraction, tv : array_like, shape (K+1,)
        Per revolution: fraction in the start cells, TV distance to the steady bed.
    axes : pair of Axes, optional
        Where to draw (default: a new figure with two panels).
    title : str, optional

    Returns
    -------
    pair of Axes
    """
    if axes is None:
        _, axes = _plt().subplots(2, 1, sharex=True, figsize=(7, 5))
    a0, a1 = axes
    k = np.arange(len(fraction))
    a0.step(np.arange(len(schedule)), schedule, where="post")
    a0.set_ylabel("drum speed (rpm)")
    a1.plot(k, fraction, label="fraction in start cells")
    a1.plot(k, tv, label="TV distance to steady bed")
    a1.set_xlabel("revolution")
    a1.set_ylim(0, 1.05)
    a1.legend()
    if title:
        a0.figure.suptitle(title)
    return axes


def bed(traj, sample: int = -1, ax=None, *, colour: str | None = None, grid=None,
        tag="left-half", tag_sample: int = 0, vmax: float | None = None,
        colorbar: bool = True, title: str | None = None):
    """The particle bed of one sample on the drum cross-section, particles to scale.

    Parameters
    ----------
    traj : Trajectory
    sample : int
        Which sample (default: the last).
    ax : Axes, optional
        Where to draw (default: a new figure).
    colour : {"speed", "tag", "cell"}, optional
        Particle colours (default: speed when the trajectory stores velocities, else cell);
        see :mod:`drumctl.movie`.
    grid : CellGrid, optional
        The faint cell grid (default: the paper's 88 cells over the trajectory's drum).
    tag, tag_sample
        The tagged set for ``colour="tag"`` (:func:`drumctl.movie.tagged_particles`).
    vmax : float, optional
        Top of the speed scale, m/s (default: the drum wall speed).
    colorbar : bool
        Draw the speed colour bar or the tag legend.
    title : str, optional
        Default: time, drum angle and rpm of the sample.
    """
    from drumctl.movie import BedView

    ax = _axes(ax)
    if not -traj.n_samples <= sample < traj.n_samples:
        raise ValidationError(f"sample = {sample} is not allowed: the trajectory has "
                              f"{traj.n_samples} samples")
    view = BedView(traj, ax, colour=colour, grid=grid, tag=tag, tag_sample=tag_sample,
                   vmax=vmax)
    view.decorate(colorbar=colorbar, legend=colorbar)
    view.show(sample % traj.n_samples, title)
    return ax
