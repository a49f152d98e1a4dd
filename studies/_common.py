"""Helpers shared by the run-time-against-error studies (``bench_identification.py``,
``bench_fidelity.py``): the small scene, timed DEM runs, error measures between identified
operators, and the Pareto plot.

Error measures (``P`` column-stochastic, ``P[to, from]``):

* ``column_tv``: mean over the reference's columns with counted exits of the total-variation
  distance ``0.5 * sum_j |P[j, i] - P_ref[j, i]|`` (0: same column, 1: disjoint supports). A
  column the estimate never left is its self-loop and counts as it is (usually near 1).
* ``stationary_tv``: TV between the stationary distributions, each on its chain's largest
  strongly connected set of cells (see :func:`stationary`).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

# The paper's drum at 35 % fill with 6 mm particles (250 of them): a DEM revolution takes about
# a second on one core (studies/surrogate_vs_dem.py uses the same scene).
SMALL = {"particles": {"count": 250, "diameter": 0.006},
         "run": {"time_step": None, "time_step_fraction": 0.2, "settle_time": 0.3}}


def small_scene(rpm: float = 60.0, seed: int = 7, samples_per_revolution: int = 10, **updates):
    """The small study scene; ``updates`` are section dicts merged over :data:`SMALL`."""
    from drumctl.scene import Scene

    sections = {k: dict(v) for k, v in SMALL.items()}
    sections["run"].update(rpm=float(rpm), seed=int(seed),
                           samples_per_revolution=int(samples_per_revolution))
    for key, value in updates.items():
        sections.setdefault(key, {}).update(value)
    return Scene.paper().updated(**sections)


def timed_settle(scene):
    """Settled bed and the CPU seconds it took."""
    from drumctl import dem

    t0 = time.process_time()
    bed = dem.settle(scene, progress=False)
    return bed, time.process_time() - t0


def timed_run(scene, bed, *, warmup: int, revolutions: int, samples_per_revolution=None,
              velocities: bool = False):
    """Run the DEM; returns ``(trajectory, cost)``.

    ``cost`` is a dict of CPU and wall seconds per simulated revolution (``cpu_per_rev``,
    ``wall_per_rev``). The CPU time of this process is the cost the studies quote: the
    kernels run on one thread, and on a shared machine wall time mostly measures the other
    jobs (it is kept for reference). Warm-up and learning revolutions count alike (both are
    simulated); the kernels are compiled, or loaded from numba's cache, by the settle that
    precedes every run.
    """
    from drumctl import dem

    c0, t0 = time.process_time(), time.perf_counter()
    tr = dem.run(scene, bed=bed, warmup_revolutions=warmup, revolutions=revolutions,
                 samples_per_revolution=samples_per_revolution, velocities=velocities,
                 progress=False, threads=1)
    revs = warmup + revolutions
    return tr, {"cpu_per_rev": (time.process_time() - c0) / revs,
                "wall_per_rev": (time.perf_counter() - t0) / revs}


def exits(model) -> np.ndarray:
    """Columns (cells) with at least one counted transition out."""
    return np.asarray(model.counts).sum(axis=0) > 0


def column_tv(P, P_ref, columns) -> float:
    """Mean TV distance between the ``columns`` of ``P`` and ``P_ref``."""
    cols = np.flatnonzero(columns)
    if cols.size == 0:
        return math.nan
    d = 0.5 * np.abs(np.asarray(P)[:, cols] - np.asarray(P_ref)[:, cols]).sum(axis=0)
    return float(d.mean())


def occupation(cells: np.ndarray, n: int) -> np.ndarray:
    """Fraction of (particle, sample) pairs in each cell (cells < 0 are ignored)."""
    c = np.asarray(cells).ravel()
    h = np.bincount(c[c >= 0], minlength=n).astype(float)
    return h / h.sum()


def stationary(model, S0) -> np.ndarray:
    """Stationary distribution of ``model.P`` on its largest strongly connected set of cells.

    An estimated P can have traps: a cell some particle entered in the last revolution of the
    data and never left keeps its self-loop, is absorbing, and the long-run limit of the whole
    chain then drains into it (a TV of 1 to any other estimate). As in Markov-state-model
    practice, P is restricted to the largest strongly connected set of counted transitions
    (largest by the occupation ``S0``), its columns renormalised, and the result embedded in
    all cells (zero elsewhere).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    from drumctl.analysis import stationary_distribution

    C = np.asarray(model.counts)
    _, label = connected_components(csr_matrix(C > 0), directed=True, connection="strong")
    S0 = np.asarray(S0, dtype=float)
    weight = np.bincount(label, weights=S0, minlength=label.max() + 1)
    keep = np.flatnonzero(label == int(np.argmax(weight)))
    P = np.asarray(model.P)[np.ix_(keep, keep)]
    P = P / P.sum(axis=0, keepdims=True)
    out = np.zeros(C.shape[0])
    out[keep] = stationary_distribution(P)
    return out


def tv(a, b) -> float:
    return float(0.5 * np.abs(np.asarray(a) - np.asarray(b)).sum())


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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, len(panels), figsize=(5.0 * len(panels), 4.0),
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
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_json(path: Path, payload: dict) -> Path:
    from drumctl.store import atomic_write_text

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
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
