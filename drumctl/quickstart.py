"""The main job: the whole drumctl pipeline on the built-in paper drum, with a report.

``drumctl quickstart`` settles the paper's drum once, runs a short DEM sweep at six speeds that
span the four regimes, identifies P per speed, analyses it (modes, the CDI with its interval,
u1), builds the speed-scheduled surrogate, designs one speed schedule with cvxpy, and writes a
Markdown report with its figures. Short runs are marked as such in the report, with the command
for the full-quality version (``--full``: the scene's 2 warm-up and 20 learning revolutions).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from drumctl import analysis, plots, regions
from drumctl import schedule as sch
from drumctl import sweep as sweeps
from drumctl.errors import DrumctlError
from drumctl.markov import with_startup_runs, with_step_runs
from drumctl.scene import Scene
from drumctl.stochastic import tv_distance
from drumctl.store import atomic_write_text, ensure_folder
from drumctl.surrogate import SpeedScheduledModel
from drumctl.trajectory import Trajectory

QUICK_SETTLE = 6
"""Warm-up revolutions the quickstart's sweep may add until the bed has settled
(:func:`drumctl.sweep.run_sweep`, ``settle_revolutions``)."""

QUICK_SPEEDS = (40.0, 70.0, 100.0, 150.0, 210.0, 260.0)
"""Speeds of the quickstart sweep, rpm: rolling to centrifuging on the paper's drum."""

QUICK_RUN = {"warmup_revolutions": 2, "revolutions": 5}
"""Run settings of the short version (the full version keeps the scene's own). Two warm-up
revolutions: at centrifuging speeds the bed locks onto the wall over the first few revolutions
out of the settled bed, and a learning window that starts in the second puts most of that
lock-in into P and into the bed a regime target aims at."""


def quick_speeds(scene: Scene) -> tuple[float, ...]:
    """:data:`QUICK_SPEEDS` carried to another drum at equal Froude number (scaled by the
    ratio of critical speeds, rounded to whole rpm), so they span its regimes the same way.

    Parameters
    ----------
    scene : Scene
        The drum.
    """
    ratio = scene.critical_rpm / Scene.paper().critical_rpm
    return tuple(float(max(1, round(r * ratio))) for r in QUICK_SPEEDS)


def quickstart(out_dir: str | Path = "drumctl-quickstart", *, full: bool = False,
               speeds=None, scene: Scene | None = None, workers: int | None = None,
               progress: bool = True, log=print, command: str | None = None) -> Path:
    """Run the pipeline on the paper drum and write ``report.md`` into ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        Output folder (created). Re-running resumes the sweep inside it.
    full : bool
        Use the scene's full run length (2 warm-up + 20 learning revolutions) instead of the
        short version (2 + 5).
    speeds : sequence of float, optional
        Drum speeds, rpm (default: :func:`quick_speeds` of the scene, :data:`QUICK_SPEEDS` on
        the paper drum).
    scene : Scene, optional
        Another drum instead of the paper's (its run settings are used as given).
    workers : int, optional
        Parallel DEM jobs (default: one per core).
    progress : bool
        Progress bars.
    log : callable
        Receives progress lines.
    command : str, optional
        The command line that reproduces the report, quoted at its end (default: the
        ``drumctl quickstart`` of the paper drum).

    Returns
    -------
    Path
        The report.
    """
    out = Path(out_dir)
    ensure_folder(out)
    timings: dict[str, float] = {}
    own_scene = scene is not None
    if scene is None:
        scene = Scene.paper() if full else Scene.paper().updated(run=QUICK_RUN)
    if speeds is None:
        speeds = quick_speeds(scene)
    t0 = time.perf_counter()
    # steps between neighbouring speeds only: every pair would cost several times the
    # quickstart's short steady runs
    sweep = sweeps.run_sweep(scene, speeds, out / "sweep", progress=progress, workers=workers,
                             settle_revolutions=QUICK_SETTLE, step_to="neighbours", log=log)
    timings["DEM sweep + identification"] = time.perf_counter() - t0
    resumed = sum(j.status == "skipped" for j in sweep.jobs)
    if resumed:
        timings[f"DEM sweep + identification ({resumed} speeds resumed)"] = timings.pop(
            "DEM sweep + identification")
    timings["DEM jobs, summed over speeds (they run in parallel)"] = sum(
        j.wall_time for j in sweep.jobs)
    if not sweep.finished:
        raise_failed(sweep)
    t = time.perf_counter()
    plots.sweep_cdi(sweep, out / "cdi_vs_rpm.png")
    models = sweep.models()
    _plot_u1(models, out / "u1_maps.png")
    _plot_eigen(models, out / "eigenvalues.png")
    beds = _plot_beds(sweep, out / "beds.png")
    timings["analysis figures"] = time.perf_counter() - t

    t = time.perf_counter()
    surrogate, demo = _surrogate_demo(models, out)
    timings["surrogate build + demo"] = time.perf_counter() - t

    t = time.perf_counter()
    design = _schedule_demo(surrogate, out)
    timings["schedule design"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0

    if command is None:
        command = "drumctl quickstart" + (" --full" if full else "")
    report = _report(scene, sweep, surrogate, demo, design, timings, full, beds, own_scene,
                     command)
    path = atomic_write_text(out / "report.md", report)
    log(f"report: {path}")
    return path


def raise_failed(sweep):
    """Raise a DrumctlError that says why each speed of a sweep failed.

    Parameters
    ----------
    sweep : SweepResult
        A sweep in which no speed finished.
    """
    reasons = "; ".join(f"{j.rpm:g} rpm: {j.error.splitlines()[0]}" for j in sweep.failed)
    raise DrumctlError(f"no speed of the sweep finished ({reasons})")


def _plot_u1(models, path):
    n = len(models)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plots.new_figure(rows, cols, figsize=(3.6 * cols, 3.4 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for k, (ax, m) in enumerate(zip(axes.flat, models)):
        u1 = analysis.spatial_modes(m.P)[1][:, 0]
        plots.cell_map(m.grid, u1, ax=ax, legend=(k == n - 1), title=f"u1 at {m.rpm:g} rpm")
    plots.save(fig, path, dpi=90)


def _plot_eigen(models, path):
    picks = [models[0], models[len(models) // 2], models[-1]]
    fig, axes = plots.new_figure(1, len(picks), figsize=(3.4 * len(picks), 3.4), squeeze=False)
    for ax, m in zip(axes.flat, picks):
        plots.eigenvalues(m.P, ax=ax, title=f"{m.rpm:g} rpm")
    plots.save(fig, path, dpi=90)


def _plot_beds(sweep, path):
    """One snapshot of the bed per regime observed in the sweep (the last sample at the middle
    one of the speeds showing it), in rpm order; returns the ``(regime, rpm)`` shown."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    from drumctl.cells import CellGrid
    from drumctl.movie import wall_speed

    by_regime: dict[str, list[float]] = {}
    for j in sorted(sweep.finished, key=lambda j: j.rpm):
        if j.summary["regime"] != "unknown":
            by_regime.setdefault(j.summary["regime"], []).append(j.rpm)
    shown = sorted(((lab, rpms[len(rpms) // 2]) for lab, rpms in by_regime.items()),
                   key=lambda pick: pick[1])
    if not shown:
        return shown
    snaps = [sweep.trajectory(rpm).select(slice(-1, None)) for _, rpm in shown]
    colour = "speed" if all(t.velocities is not None for t in snaps) else "cell"
    # one speed scale for the whole strip: the wall speed of the fastest drum shown
    vmax = wall_speed(snaps[-1], CellGrid.for_trajectory(snaps[-1]))
    fig, axes = plots.new_figure(1, len(shown), figsize=(2.4 * len(shown) + 0.9, 2.6),
                                 squeeze=False, layout="constrained")
    for ax, (lab, rpm), t in zip(axes.flat, shown, snaps):
        plots.bed(t, ax=ax, colour=colour, vmax=vmax, colorbar=False,
                  title=f"{lab}, {rpm:g} rpm")
    if colour == "speed":
        fig.colorbar(ScalarMappable(Normalize(0.0, vmax), "viridis"), ax=list(axes.flat),
                     extend="max", shrink=0.85, label="speed (m/s)")
    plots.save(fig, path, dpi=90, tight=False)  # the constrained layout places the colour bar
    return shown


def _surrogate_demo(models, out: Path):
    """Build the surrogate (with the start-up operator from the sweep's first revolutions and
    the step responses from its step runs); follow a tagged left half through a schedule
    crossing regimes."""
    model = SpeedScheduledModel.from_models(models)
    # the start-up and step runs of this sweep's speeds (jobs finished by older versions may
    # have none)
    found = sweeps.sweep_files(out / "sweep", [m.rpm for m in models])
    startup_tv = None
    if found.startup:
        model = with_startup_runs(model, [Trajectory.read(p) for p in found.startup])
        rest = model.rest_occupancy()
        lo = float(model.rpms[0])
        # how much the first revolution out of the bed at rest differs from what the steady
        # operator alone predicts
        startup_tv = float(tv_distance(model.simulate(rest, [lo], from_rest=True)[1],
                                       model.simulate(rest, [lo])[1]))
    if found.steps:
        model = with_step_runs(model, [Trajectory.read(p) for p, _ in found.steps],
                               from_rpms=[a for _, a in found.steps],
                               chain_runs=[Trajectory.read(p) for p, _ in found.chains],
                               chains=[c for _, c in found.chains])
    model.write(out / "surrogate.h5")
    lo, hi = model.rpm_range
    mid = float(np.median(model.rpms))
    schedule = np.array([lo] * 5 + [mid] * 5 + [hi] * 5)
    S0 = regions.tag(model, "left-half", rpm=lo)
    left = regions.region(model, "left-half", rpm=lo).astype(float)
    S = model.simulate(S0, schedule)
    frac_left = S @ left
    # well mixed: the tagged particles spread like the whole bed at the last speed
    mixed_left = float(sch.steady_bed(model, float(schedule[-1])) @ left)
    fig, ax = plots.new_figure(figsize=(6, 3.2))
    ax.step(np.arange(len(frac_left)), frac_left, where="post", color="C0")
    ax.axhline(mixed_left, color="C0", ls=":", lw=1)
    ax.text(0, mixed_left, " well mixed", color="C0", fontsize=7, va="bottom")
    ax.set_xlabel("revolution")
    ax.set_ylabel("tagged particles in the left half", color="C0")
    ax2 = ax.twinx()
    ax2.step(np.arange(len(schedule)), schedule, where="post", color="C3", alpha=0.6)
    ax2.set_ylabel("drum speed (rpm)", color="C3")
    ax.set_title("surrogate: spread of particles tagged in the left half at "
                 f"{lo:g} rpm", fontsize=9)
    plots.save(fig, out / "surrogate_tagged.png", dpi=90)
    t = time.perf_counter()
    n_rep = 200
    for _ in range(n_rep):
        model.simulate(S0, schedule)
    per_schedule = (time.perf_counter() - t) / n_rep
    return model, {"schedule": schedule, "frac_left": frac_left, "mixed_left": mixed_left,
                   "seconds_per_prediction": per_schedule, "startup_tv": startup_tv}


def _schedule_demo(model, out: Path):
    """Design a schedule from the lowest speed to the cataracting regime (or the top speed)."""
    lo, hi = model.rpm_range
    labels = [lab for _, lab, _ in sch.speed_labels(model)]
    regime = "cataracting" if "cataracting" in labels else labels[-1]
    target = sch.regime_target(model, regime)
    horizon, ramp = 15, 40.0
    try:
        res = sch.design_schedule(model, target, from_rpm=lo, horizon=horizon, max_ramp=ramp,
                                  method="scp")
    except DrumctlError as exc:
        return {"error": str(exc), "regime": regime}
    res.write_csv(out / "schedule.csv")
    fig, axes = plots.new_figure(2, 1, figsize=(6, 4.4), sharex=True)
    res.plot(axes)
    axes[0].set_title(f"designed schedule: {lo:g} rpm -> {regime} "
                      f"(ramp <= {ramp:g} rpm/rev)", fontsize=9)
    plots.save(fig, out / "schedule.png", dpi=90)
    return {"result": res, "regime": regime, "target": target, "horizon": horizon,
            "ramp": ramp}


def _report(scene, sweep, surrogate, demo, design, timings, full, beds, own_scene,
            command) -> str:
    quality = "full quality" if full else "SHORT RUNS"
    name = "Paper drum" if scene.drum == Scene.paper().drum else "Drum"
    lines = [
        "# drumctl quickstart report",
        "",
        f"{name} ({scene.drum.diameter * 1000:g} mm x {scene.drum.length * 1000:g} mm, "
        f"{scene.particles.count} particles of {scene.particles.diameter * 1000:g} mm, "
        f"fill {100 * scene.fill_fraction:.0f} %, critical speed {scene.critical_rpm:.0f} rpm), "
        f"{scene.run.warmup_revolutions} warm-up + {scene.run.revolutions} learning revolutions "
        f"per speed, {scene.run.samples_per_revolution} samples per revolution, "
        f"dt = {scene.time_step:.3g} s ({scene.time_step_fraction:.2f} of the Rayleigh step).",
        "",
    ]
    if own_scene:
        lines += [
            f"Run settings: the scene's own ({scene.run.revolutions} learning revolutions per "
            "speed; the paper uses 20, and fewer make P, the CDI and its interval noisier).",
            "",
        ]
    elif not full:
        lines += [
            f"**{quality}**: {scene.run.revolutions} learning revolutions per speed instead of "
            "the paper's 20, so P, the CDI and its interval are noisier than a full run. "
            "Full quality: `drumctl quickstart --full` (about 3x longer); the paper "
            "reproduction at 13+ speeds: `python studies/paper/reproduce.py`.",
            "",
        ]
    lines += ["## Identified operators", "", "```", sweep.table(), "```", "",
              "CDI = sum r_i |omega_i| over the eigenvalues of P, its finite-data bias removed, "
              "with its 95 % interval from resampling particle groups and revolution blocks "
              "(`TransitionModel.cdi_estimate`; eq. 19 of the estimated P beside it). Regime: "
              "observed in the bed at each speed (share of particles turning with the drum, "
              "particles in free flight, shape of the free surface; `drumctl.kinematics`). The "
              "figure shades the observed regimes; the strip along its bottom is the paper's "
              "speed table, for reference.", "",
              "![CDI against rpm](cdi_vs_rpm.png)", "",
              "![u1: dominant spatial pattern of net particle movement](u1_maps.png)", "",
              "![eigenvalues of P in the unit circle](eigenvalues.png)", ""]
    added = [(j.rpm, j.summary.get("settle_revolutions", 0)) for j in sweep.finished]
    if any(n for _, n in added):
        lines += ["Warm-up revolutions added until the bed had settled (the share turning with "
                  "the wall stopped changing): " + ", ".join(
                      f"{w:g} rpm: {n}" for w, n in added if n) + ".", ""]
    warned = [sweeps.drift_warning(j.rpm, j.summary) for j in sweep.finished]
    lines += [w for w in warned if w] + ([""] if any(warned) else [])
    lines += ["## The bed in each regime", ""]
    if beds:
        lines += ["The last sample of the speed observed in each regime (the middle one where "
                  "several speeds show it): "
                  + ", ".join(f"{lab} at {rpm:g} rpm" for lab, rpm in beds)
                  + ". Particles to scale, seen along the drum axis; the tick on the wall turns "
                  "with the drum. Animate a run: `drumctl movie RUN.h5 -o bed.gif`.", "",
                  "![the bed in each observed regime](beds.png)", ""]
    else:
        lines += ["No speed has an observed regime: the labels are read from the particle "
                  "velocities, which this sweep's trajectories do not hold.", ""]
    lines += ["## Surrogate S(k+1) = P(w_k) S(k)", "",
              f"Built from {surrogate.n_speeds} identified speeds "
              f"({surrogate.rpm_range[0]:g}-{surrogate.rpm_range[1]:g} rpm, element-wise "
              "linear interpolation): `surrogate.h5`. Particles tagged in the left half of the "
              "bed, followed through the schedule "
              f"{_schedule_text(demo['schedule'])}: the fraction still in the left half after "
              f"15 revolutions is {demo['frac_left'][-1]:.3f} (well mixed, the share of the whole "
              f"bed in the left half at {demo['schedule'][-1]:g} rpm: "
              f"{demo['mixed_left']:.3f}). "
              f"One 15-revolution prediction takes {1e3 * demo['seconds_per_prediction']:.2f} ms.",
              "", "![tagged subset](surrogate_tagged.png)", ""]
    if demo["startup_tv"] is not None:
        lo, hi = surrogate.rpm_range
        revs = 1 if surrogate.startup_later is None else 1 + surrogate.startup_later.shape[1]
        between = surrogate.startup.n_speeds - surrogate.n_speeds
        lines += [f"The sweep recorded the first {revs} revolution{'s' if revs > 1 else ''} out "
                  "of the settled bed at every speed"
                  + (f" and at {between} speed{'s' * (between > 1)} between them where the "
                     "start-ups of neighbouring speeds differ" if between > 0 else "")
                  + ", so the surrogate also has a start-up operator (the first; the later "
                  "ones are interpolated between those speeds while a schedule from rest holds "
                  "its first speed, and records of a bed still getting under way where it had "
                  "not settled): from the bed at rest, "
                  f"its first revolution at {lo:g} rpm differs from what the steady-state "
                  f"operator alone predicts by TV {demo['startup_tv']:.3f}. Try `drumctl "
                  f"surrogate simulate surrogate.h5 --schedule \"{lo:g}x3,{hi:g}x3\" "
                  "--from-rest`.", ""]
    if surrogate.steps is not None:
        steps = surrogate.steps
        paths = "; ".join(steps.label(m) for m in range(steps.pairs.shape[0]))
        lines += [f"It also has step responses: the first {steps.revolutions} "
                  f"revolutions after each speed step the sweep recorded ({paths}; a path "
                  "through a third speed is a step from a bed that had not settled), which "
                  "carry the bed into centrifuging and out of it where steady operators "
                  "cannot (see the README, \"The surrogate across regimes\").", ""]
    lines += ["## A designed speed schedule", ""]
    if "error" in design:
        lines += [f"Designing a schedule to {design['regime']} failed: {design['error']}", ""]
    else:
        res = design["result"]
        reached = (f"reached after {res.reached_at} revolutions" if res.reached_at is not None
                   else "not reached within the horizon")
        lines += [
            f"Target: the {design['regime']} regime (the bed observed at "
            f"{design['target'].rpm:g} rpm, tolerance {design['target'].tolerance:g} in "
            f"total variation), from {surrogate.rpm_range[0]:g} rpm, horizon "
            f"{design['horizon']} revolutions, ramp <= {design['ramp']:g} rpm per revolution. "
            f"Sequential convex programming (cvxpy): {res.iterations} iterations, "
            f"{res.seconds:.2f} s; target {reached}. Schedule: `schedule.csv`.",
            "", "![schedule](schedule.png)", ""]
    lines += ["## Run time", "", "| step | seconds |", "|---|---|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in timings.items()]
    lines += ["", f"Reproduce: `{command}`.", ""]
    return "\n".join(lines)


def _schedule_text(schedule) -> str:
    parts, k = [], 0
    while k < len(schedule):
        j = k
        while j < len(schedule) and schedule[j] == schedule[k]:
            j += 1
        parts.append(f"{schedule[k]:g}x{j - k}")
        k = j
    return ",".join(parts)
