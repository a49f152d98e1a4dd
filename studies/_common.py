"""Helpers shared by the run-time-against-error studies (``bench_identification.py``,
``bench_fidelity.py``): an error measure between identified operators, the Pareto plot, JSON
and text tables. The studies import it as a package module (``from studies import _common``;
run them as ``python -m studies.NAME`` from the repository root); everything that is not
particular to these studies lives in the library (the small study scene in
:mod:`drumctl.testing`, timed and cached DEM runs in :mod:`drumctl.runcache`, the stationary
distribution on the largest connected set in :mod:`drumctl.analysis`).

``column_tv`` (``P`` column-stochastic, ``P[to, from]``): the mean over the reference's columns
with counted exits of the total-variation distance ``0.5 * sum_j |P[j, i] - P_ref[j, i]|`` (0:
same column, 1: disjoint supports). A column the estimate never left is its self-loop and
counts as it is (usually near 1).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from drumctl import plots
from drumctl.stochastic import tv_distance
from drumctl.store import atomic_write_text


def column_tv(P, P_ref, columns) -> float:
    """Mean TV distance between the ``columns`` (a bool mask) of ``P`` and ``P_ref``."""
    cols = np.flatnonzero(columns)
    if cols.size == 0:
        return math.nan
    return float(tv_distance(np.asarray(P)[:, cols], np.asarray(P_ref)[:, cols], axis=0).mean())


def pareto_front(cost, err) -> np.ndarray:
    """Indices of the points not dominated (lower cost and lower error), by cost."""
    cost, err = np.asarray(cost, float), np.asarray(err, float)
    order = np.argsort(cost, kind="stable")
    keep, best = [], math.inf
    for i in order:
        if np.isfinite(err[i]) and err[i] < best:
            keep.append(int(i))
            best = err[i]
    return np.asarray(keep, dtype=int)


def pareto_plot(path: Path, panels, title: str, floor=None, front: bool = True,
                ylog: bool = True, floor_label: str = "noise floor") -> Path:
    """Write a figure with one log-log cost/error panel per entry of ``panels``.

    Parameters
    ----------
    panels : list of (ylabel, list of (label, cost array, error array[, point labels]))
    floor : list of float or None, optional
        One horizontal line per panel (the noise floor), drawn dotted when given.
    front : bool
        Draw the Pareto front over all points of a panel (only meaningful when they share one
        reference).
    ylog : bool
        Logarithmic error axis (linear when the errors sit in a narrow band near a floor).
    floor_label : str
        Legend text of the floor lines.
    """
    import matplotlib.ticker

    fig, axes = plots.new_figure(1, len(panels), figsize=(5.0 * len(panels), 4.0),
                                 squeeze=False)
    for k, (ax, (ylabel, series)) in enumerate(zip(axes[0], panels)):
        all_c, all_e = [], []
        for label, c, e, *names in series:
            order = np.argsort(c)
            ax.plot(np.asarray(c)[order], np.asarray(e)[order], "o-", label=label, ms=4)
            for x, y, name in zip(c, e, names[0] if names else ()):
                ax.annotate(str(name), (x, y), fontsize=6, xytext=(3, 3),
                            textcoords="offset points")
            all_c.extend(c)
            all_e.extend(e)
        best = pareto_front(all_c, all_e) if front else np.zeros(0, dtype=int)
        if best.size:
            ax.plot(np.asarray(all_c)[best], np.asarray(all_e)[best], "k--", lw=0.8,
                    label="Pareto front")
        if floor is not None and floor[k] is not None and np.isfinite(floor[k]):
            ax.axhline(floor[k], color="grey", ls=":", label=floor_label)
        ax.set_xscale("log")
        if ylog:
            ax.set_yscale("log")
        else:
            ax.set_ylim(bottom=0.0)
        # plain numbers: minor labels overlap on log axes
        for axis in (ax.xaxis, ax.yaxis) if ylog else (ax.xaxis,):
            axis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("DEM CPU seconds, one core (this machine)")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return plots.save(fig, path, dpi=110)


def write_json(path: Path, payload: dict) -> Path:
    """Write ``payload`` as JSON atomically (NumPy scalars and arrays as plain values)."""
    path = Path(path)
    atomic_write_text(path, json.dumps(payload, indent=2, default=_jsonable))
    return path


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def fmt_table(rows, columns) -> str:
    """Fixed-width text table; ``columns`` is a list of (key, header, format)."""
    cells = [[h for _, h, _ in columns]]
    for r in rows:
        cells.append([("-" if r.get(k) is None or (isinstance(r.get(k), float)
                                                   and math.isnan(r.get(k)))
                       else format(r[k], f)) for k, _, f in columns])
    widths = [max(len(row[i]) for row in cells) for i in range(len(columns))]
    lines = ["  ".join(v.rjust(w) for v, w in zip(row, widths)) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
