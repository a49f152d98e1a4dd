"""Speed sweeps that survive a crash: one DEM run and one identified P per drum speed.

Layout of a sweep folder::

    SWEEP_DIR/
      scene.toml                 the scene of the sweep (rpm of each job overrides run.rpm)
      bed_<key>.h5               the settled bed, shared by every speed (settled once)
      jobs/<job key>/seg_000.h5  trajectory segments of one speed, each followed by
      jobs/<job key>/seg_000.bed.h5   the checkpoint at its end
      model_<rpm>rpm.h5          the identified TransitionModel of one speed (the result)
      startup_<rpm>rpm.h5        the first revolutions out of the settled bed (as many as a step
                                 run, at least one), recorded: start-up data for ``drumctl
                                 surrogate build --startup``; the job's warm-up continues from
                                 the same run; also at speeds between identified ones
                                 where the start-ups of neighbouring speeds differ
      step_<a>to<b>rpm.h5        a step change of the drum speed: the steady bed at ``a`` rpm
                                 (the end of its job) followed for a few revolutions at ``b``,
                                 for every other speed ``b`` of the sweep (or only its
                                 neighbours): the transitions a surrogate needs to cross regimes
      chain_<a>to<b>x<m>to<c>rpm.h5  a chained step: the steady bed at ``a`` after ``m``
                                 revolutions at ``b``, followed at ``c``; recorded after the
                                 jobs for every step ``a -> b`` whose bed has not settled at
                                 ``b`` after one revolution (a ring forming), with ``m = 1``,
                                 or never settles (a ring stepped down to a cataracting
                                 speed), for every ``m``, to each speed ``c`` that ``b`` steps
                                 to (other than ``a``)
      index.json                 every job: rpm, key, status, summary numbers, error

A job's key is a hash of the scene (with the job's rpm), the grid and the segmenting (the step
runs after it do not enter it: adding or changing them reuses the steady model); a re-run
skips jobs whose result file reads back, and restarts unfinished ones from their latest complete
segment. Every file is written to a temporary file and renamed into place, so a sweep killed at any
moment (SIGKILL included) loses no finished speed and leaves no file that reads as complete but is
not; the temporaries a killed job leaves are removed when it resumes. Jobs always run segment by
segment from a stored checkpoint, so an interrupted and resumed sweep computes exactly what an
uninterrupted one computes.

Executors: local processes (default, one job per core) or Dask (``dask="local"`` for a
LocalCluster, or a scheduler address). Every job runs the DEM on one thread, so the same seeds give
the same results whichever executor runs them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from drumctl.errors import DrumctlError, StoreError, ValidationError, check_integer
from drumctl.scene import Scene
from drumctl.signals import call_in_worker, stop_worker_on_signals
from drumctl.store import (
    atomic_write_text,
    ensure_folder,
    remove_own_temporaries,
    remove_temporaries,
)

INDEX_NAME = "index.json"
INDEX_VERSION = 1
STEP_REVOLUTIONS = 4
"""Revolutions each step change is followed for (the bed locks into centrifuging, or the ring
collapses, within a few revolutions)."""

STEP_TARGETS = ("all", "neighbours")
"""Which speeds a sweep steps each speed's steady bed to: every other speed of the sweep, or
only the next slower and the next faster one."""


# ---------------------------------------------------------------------- speeds
def parse_rpm_range(text: str) -> list[float]:
    """Parse ``START:STOP:STEP`` (STOP included when it falls on the grid) into speeds, rpm.

    Parameters
    ----------
    text : str
        ``START:STOP:STEP`` or one speed.
    """
    parts = str(text).split(":")
    try:
        if len(parts) == 1:
            values = [float(parts[0])]
        elif len(parts) == 3:
            start, stop, step = (float(p) for p in parts)
            if step <= 0 or stop < start:
                raise ValueError
            count = int(np.floor((stop - start) / step + 1e-9)) + 1
            values = [start + i * step for i in range(count)]
        else:
            raise ValueError
    except ValueError:
        raise ValidationError(f"--rpm {text!r}: use START:STOP:STEP with STEP > 0 and STOP >= "
                              "START (e.g. 10:320:20), or a single speed") from None
    return [round(v, 9) for v in values]


def parse_rpm_list(text: str) -> list[float]:
    """Parse a comma-separated list of speeds, rpm.

    Parameters
    ----------
    text : str
        Comma-separated speeds.
    """
    try:
        return [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise ValidationError(f"--rpm-list {text!r}: use comma-separated numbers, e.g. "
                              "40,150,210,230") from None


def _check_speeds(rpms) -> list[float]:
    speeds = sorted({float(r) for r in rpms})
    if not speeds:
        raise ValidationError("rpms is empty; give at least one drum speed")
    bad = [r for r in speeds if not np.isfinite(r) or r <= 0]
    if bad:
        raise ValidationError(f"rpm = {bad[0]!r} is not allowed: drum speeds must be > 0")
    return speeds


# ---------------------------------------------------------------------- jobs
@dataclass(frozen=True)
class JobSpec:
    """Everything one speed needs; plain data, so any executor can ship it.

    Attributes
    ----------
    rpm : float
        The speed.
    key : str
        Hash of the job's scene and settings.
    scene_toml : str
        The job's scene.
    bed_path : str
        The settled bed every speed starts from.
    job_dir : str
        Folder of the job's segments.
    result_path : str
        The model file it writes.
    grid : str
        The cell grid (:meth:`drumctl.cells.CellGrid.from_spec`).
    segment_revolutions : int
        Learning revolutions per checkpointed segment.
    velocities : bool
        Store velocities (for the regime labels).
    startup_path : str
        Where the first revolutions out of the settled bed are recorded
        (:attr:`startup_revolutions` of them; empty: not recorded).
    steps : tuple of (float, str)
        ``(to_rpm, path)`` of the step changes to run from the job's final bed.
    step_revolutions : int
        Revolutions of each step change.
    settle_revolutions : int
        Most warm-up revolutions added after the scene's until the bed has settled
        (:func:`drumctl.kinematics.settled`); 0: none.
    cdi_target : str
        Learning goes on, a segment at a time, until the headline CDI interval is this narrow
        (:func:`drumctl.markov.resampling.parse_cdi_target`; empty: the scene's revolutions
        only).
    max_revolutions : int
        With a target: most learning revolutions.
    """

    rpm: float
    key: str
    scene_toml: str
    bed_path: str
    job_dir: str
    result_path: str
    grid: str
    segment_revolutions: int
    velocities: bool = True
    startup_path: str = ""
    steps: tuple = ()
    step_revolutions: int = 0
    settle_revolutions: int = 0
    cdi_target: str = ""
    max_revolutions: int = 0

    @property
    def startup_revolutions(self) -> int:
        """Revolutions of the start-up record: as many as a step run, at least one (the
        surrogate's start-up operator is its first; the later ones are records of a bed that is
        still getting under way)."""
        return max(1, self.step_revolutions)


@dataclass
class JobOutcome:
    """What a finished (or failed) job reports back.

    Attributes
    ----------
    rpm : float
        The speed.
    key : str
        The job's key.
    status : {"done", "skipped", "failed"}
        "skipped": finished by an earlier run.
    result_path : str
        The model file.
    wall_time : float
        Seconds the job took.
    summary : dict
        From :func:`summarize`.
    error : str
        Why it failed.
    """

    rpm: float
    key: str
    status: str  # "done", "skipped" (finished before), "failed"
    result_path: str = ""
    wall_time: float = 0.0
    summary: dict = field(default_factory=dict)
    error: str = ""


def scene_key(scene: Scene, *extra) -> str:
    """A stable hash of a scene (its TOML) and any extra settings.

    Parameters
    ----------
    scene : Scene
        The scene.
    *extra
        Further settings that make the key.
    """
    text = scene.to_toml() + "\n".join(str(e) for e in extra)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _bed_key(scene: Scene) -> str:
    # The bed depends on everything but the drum speed and the revolution counts.
    base = scene.updated(run={"rpm": 1.0, "revolutions": 1, "warmup_revolutions": 0})
    return scene_key(base, "bed")


def _result_name(rpm: float) -> str:
    return f"model_{rpm:g}rpm.h5"


def _segments(total: int, size: int) -> list[int]:
    """Split ``total`` learning revolutions into segments of at most ``size``."""
    full, rest = divmod(total, size)
    return [size] * full + ([rest] if rest else [])


def run_job(spec: JobSpec) -> JobOutcome:
    """Run one speed to completion, resuming from its latest complete segment.

    Runs in a worker process (or the caller's). Never raises: a failure is reported in the
    outcome so that other speeds go on.

    Parameters
    ----------
    spec : JobSpec
        The job.
    """
    return _reported(_run_job, spec, "rpm", "result_path")


def _reported(work, spec, rpm: str, path: str) -> JobOutcome:
    """The outcome of ``work(spec)`` (its summary dict, or None), timed, with the speed and the
    result file named by the attributes ``rpm`` and ``path`` of ``spec``. Never raises but on
    an interrupt: a failure is reported in the outcome so that the other jobs go on."""
    t0 = time.perf_counter()
    try:
        summary = work(spec)
        return JobOutcome(getattr(spec, rpm), spec.key, "done", getattr(spec, path),
                          time.perf_counter() - t0, summary or {})
    except KeyboardInterrupt:
        remove_own_temporaries()  # a worker outlives its job: its exit comes too late
        raise
    except Exception as exc:  # one job's failure must not stop the sweep
        detail = f"{type(exc).__name__}: {exc}"
        if not isinstance(exc, DrumctlError):
            detail += "\n" + traceback.format_exc(limit=3)
        return JobOutcome(getattr(spec, rpm), spec.key, "failed", "",
                          time.perf_counter() - t0, error=detail)


def _run_job(spec: JobSpec) -> dict:
    import numba

    from drumctl import dem

    numba.set_num_threads(1)  # one thread: bit-identical results whichever executor runs us
    scene = Scene.from_toml_string(spec.scene_toml, source=f"job {spec.key}")
    job_dir = Path(spec.job_dir)
    job_dir.mkdir(parents=True, exist_ok=True)
    remove_temporaries(job_dir)  # a killed run's: one process runs a job at a time
    sizes = _segments(scene.run.revolutions, spec.segment_revolutions)
    bed = dem.Bed.read(spec.bed_path)
    recorded = 0
    if scene.run.warmup_revolutions >= 1 and spec.startup_path:
        bed, recorded = _startup_record(scene, spec, bed, job_dir)
    i = 0
    while i < len(sizes) or _more_learning(spec, scene, job_dir, i, sizes):
        revs, first = sizes[i], i == 0
        seg, seg_bed = job_dir / f"seg_{i:03d}.h5", job_dir / f"seg_{i:03d}.bed.h5"
        i += 1
        if seg.exists() and seg_bed.exists():
            try:
                bed = dem.Bed.read(seg_bed)
                continue
            except StoreError:
                pass  # a damaged checkpoint: run the segment again
        warmup = scene.run.warmup_revolutions - recorded if first else 0
        if first and spec.settle_revolutions:
            bed = _settle_flow(scene, spec, bed, warmup, job_dir,
                               _startup_shares(scene, spec, recorded))
            warmup = 0
        _, bed = dem.run(scene, bed=bed, rpm=spec.rpm, warmup_revolutions=warmup,
                         revolutions=revs, output=seg, velocities=spec.velocities,
                         progress=False, return_bed=True)
        bed.write(seg_bed)
    summary = _job_summary(spec, _identify(_learned(job_dir, len(sizes), scene), spec))
    _step_runs(scene, spec, bed)
    return summary


def _job_summary(spec: JobSpec, model) -> dict:
    """:func:`summarize` of a job's model with what the job adds: the warm-up revolutions its
    bed took to settle and whether its CDI target was met. The same whether the job has just
    run or finished in an earlier run.

    Parameters
    ----------
    spec : JobSpec
        The job.
    model : TransitionModel
        Its identified model.
    """
    summary = summarize(model)
    settle = Path(spec.job_dir) / "settle.json"
    if spec.settle_revolutions and settle.exists():
        summary["settle_revolutions"] = json.loads(settle.read_text())["added_revolutions"]
    if spec.cdi_target:
        from drumctl.markov.resampling import cdi_target_met

        summary["cdi_target"] = spec.cdi_target
        summary["cdi_target_met"] = cdi_target_met(summary["cdi_halfwidth"], summary["cdi"],
                                                   spec.cdi_target)
    return summary


def _learned(job_dir: Path, n: int, scene):
    """The first ``n`` segments of a job as one trajectory."""
    from drumctl.trajectory import Trajectory, join

    return join([Trajectory.read(job_dir / f"seg_{i:03d}.h5") for i in range(n)], scene)


def _more_learning(spec: JobSpec, scene, job_dir: Path, done: int, sizes: list) -> bool:
    """Whether a job with a CDI target needs another segment after its first ``done``; if so,
    its size is appended to ``sizes``."""
    if not spec.cdi_target or done < len(sizes):
        return False
    used = sum(sizes)
    if used >= spec.max_revolutions:
        return False
    from drumctl import markov
    from drumctl.cells import CellGrid
    from drumctl.markov.resampling import cdi_target_met

    traj = _learned(job_dir, done, scene)
    model = markov.estimate_from_trajectory(traj, grid=CellGrid.from_spec(
        spec.grid, traj.scene.drum.diameter))
    est = model.cdi_estimate()
    if cdi_target_met(est.halfwidth, est.value, spec.cdi_target):
        return False
    sizes.append(min(spec.segment_revolutions, spec.max_revolutions - used))
    return True


def _step_runs(scene, spec: JobSpec, bed) -> None:
    """Run the job's step changes from its final steady bed (each file is skipped when a
    finished one of the same scene is there)."""
    from drumctl import dem

    for to_rpm, path in spec.steps:
        if step_run_finished(path, scene, to_rpm, spec.step_revolutions):
            continue
        dem.run(scene, bed=bed, rpm=to_rpm, warmup_revolutions=0,
                revolutions=spec.step_revolutions, output=path, velocities=spec.velocities,
                progress=False)


@dataclass(frozen=True)
class ChainSpec:
    """One chained step run (picklable, for the executors).

    Attributes
    ----------
    key : str
        Its file name (:func:`chain_name`).
    from_rpm, via_rpm, to_rpm : float
        The speeds, rpm.
    revolutions : int
        Revolutions at ``via_rpm`` before the step to ``to_rpm``.
    scene_toml : str
        The sweep's scene.
    bed_path : str
        The steady bed at ``from_rpm`` (the last checkpoint of its job).
    path : str
        The trajectory file it writes.
    step_revolutions : int
        Revolutions followed at ``to_rpm``.
    velocities : bool
        Store velocities.
    """

    key: str
    from_rpm: float
    via_rpm: float
    revolutions: int
    to_rpm: float
    scene_toml: str
    bed_path: str
    path: str
    step_revolutions: int
    velocities: bool = True


STARTUP_TV = 0.10
"""Start-ups at two neighbouring speeds whose beds differ by more than this total-variation
distance after some revolution get a start-up run between them (:func:`startup_refinement`).
Above the spread of one start-up run from the next at nearby speeds where the bed only tilts
(rolling, cascading), below what separates a bed lifting into cataracting from a ring forming."""

STARTUP_SPACING = 0.075
"""The finest spacing of start-up speeds, as a share of the drum's critical speed: a gap is
split only where both halves are at least this wide."""


def startup_beds(traj, grid, lag_revolutions: float = 1.0) -> np.ndarray:
    """The bed at the end of each revolution of a start-up run: ``(J, n)`` shares per cell.

    Parameters
    ----------
    traj : Trajectory
        A run out of the settled bed (``startup_<rpm>rpm.h5``).
    grid : CellGrid
        The cell grid.
    lag_revolutions : float
        The surrogate's step, revolutions.
    """
    from drumctl import markov

    _, counts = markov.pool_startups([traj], grid, lag_revolutions)
    arrivals = counts[0].sum(axis=2)
    return arrivals / arrivals.sum(axis=1, keepdims=True)


def startup_refinement(beds: dict, spacing: float, tv: float = STARTUP_TV) -> list[float]:
    """The speeds to add start-up runs at: the midpoint of every gap between neighbouring
    start-up speeds whose beds differ by more than ``tv`` after some revolution, where both
    halves of the gap are at least ``spacing`` rpm wide.

    Parameters
    ----------
    beds : dict
        ``{rpm: (J, n) array}``, :func:`startup_beds` of the start-ups recorded so far.
    spacing : float
        The finest spacing of start-up speeds, rpm.
    tv : float
        The distance above which a gap is split.
    """
    from drumctl.stochastic import tv_distance

    speeds = sorted(beds)
    out = []
    for a, b in zip(speeds, speeds[1:]):
        J = min(len(beds[a]), len(beds[b]))
        if (b - a) / 2.0 >= spacing - 1e-9 and J and \
                np.max(tv_distance(beds[a][:J], beds[b][:J], axis=1)) > tv:
            out.append((a + b) / 2.0)
    return out


@dataclass(frozen=True)
class StartupSpec:
    """One start-up run between identified speeds (picklable, for the executors).

    Attributes
    ----------
    rpm : float
        Its speed, rpm.
    key : str
        Its file name.
    scene_toml : str
        The sweep's scene.
    bed_path : str
        The settled bed every speed starts from.
    path : str
        The trajectory file it writes.
    revolutions : int
        Revolutions recorded.
    velocities : bool
        Store velocities.
    """

    rpm: float
    key: str
    scene_toml: str
    bed_path: str
    path: str
    revolutions: int
    velocities: bool = True


def run_startup(spec: StartupSpec) -> JobOutcome:
    """Run one start-up between identified speeds; never raises (a failure is reported in the
    outcome).

    Parameters
    ----------
    spec : StartupSpec
        The run.
    """
    return _reported(_run_startup, spec, "rpm", "path")


def _run_startup(spec: StartupSpec) -> None:
    import numba

    from drumctl import dem

    numba.set_num_threads(1)  # as the jobs: bit-identical whichever executor runs it
    scene = Scene.from_toml_string(spec.scene_toml, source=f"start-up {spec.key}")
    dem.run(scene, bed=dem.Bed.read(spec.bed_path), rpm=spec.rpm, warmup_revolutions=0,
            revolutions=spec.revolutions, output=spec.path, velocities=spec.velocities,
            progress=False)


def run_chain(spec: ChainSpec) -> JobOutcome:
    """Run one chained step; never raises (a failure is reported in the outcome).

    Parameters
    ----------
    spec : ChainSpec
        The run.
    """
    return _reported(_run_chain, spec, "to_rpm", "path")


def _run_chain(spec: ChainSpec) -> None:
    import numba

    from drumctl import dem

    numba.set_num_threads(1)  # as the jobs: bit-identical whichever executor runs it
    scene = Scene.from_toml_string(spec.scene_toml, source=f"chain {spec.key}")
    _, bed = dem.run(scene, bed=dem.Bed.read(spec.bed_path), rpm=spec.via_rpm,
                     warmup_revolutions=0, revolutions=spec.revolutions, progress=False,
                     return_bed=True)
    dem.run(scene, bed=bed, rpm=spec.to_rpm, warmup_revolutions=0,
            revolutions=spec.step_revolutions, output=spec.path, velocities=spec.velocities,
            progress=False)


def chain_plan(directory: str | Path, specs) -> list[ChainSpec]:
    """The chained steps a sweep folder needs, from its finished jobs and step runs.

    For every recorded step ``a -> b`` whose bed has not settled at ``b`` after its first
    revolution (:meth:`drumctl.step_response.StepResponses.settled_after`, against the bed
    observed at ``b``), one run per speed ``c`` that ``b`` steps to, other than ``a`` (a return
    to ``a`` is read as the step ``b -> a``), after that first revolution (``m = 1``): a ring
    one revolution into forming is neither the bed it came from nor the ring. For a step whose
    bed never settles within its ``J`` revolutions
    (:meth:`~drumctl.step_response.StepResponses.never_settles`: a ring stepped down to a
    cataracting speed stays between the two beds), one per revolution count ``m`` (1 ... J - 1).
    Later revolutions of a bed that goes on to settle are mostly the new bed, and the
    surrogate's nearer-bed rule reads them as that (:mod:`drumctl.step_response`): a chain
    recorded at one identified speed would stand for speeds near it where the bed forms faster
    or slower.

    Parameters
    ----------
    directory : path-like
        The sweep folder.
    specs : list of JobSpec
        The sweep's jobs (:func:`plan`), all finished.
    """
    from drumctl import markov
    from drumctl.surrogate import SpeedScheduledModel
    from drumctl.trajectory import Trajectory

    directory = Path(directory)
    found = sweep_files(directory)
    if not found.steps:
        return []
    model = SpeedScheduledModel.from_models([markov.TransitionModel.read(p)
                                             for p in found.models])
    model = markov.with_step_runs(model, [Trajectory.read(p) for p, _ in found.steps],
                                  from_rpms=[a for _, a in found.steps])
    by_rpm = {sp.rpm: sp for sp in specs}
    targets = {rpm: [float(c) for c, _ in sp.steps] for rpm, sp in by_rpm.items()}
    out = []
    for a, b, m, c in chain_paths(model, targets):
        src = by_rpm[a]
        beds = sorted(Path(src.job_dir).glob("seg_[0-9][0-9][0-9].bed.h5"))
        name = chain_name(a, b, m, c)
        out.append(ChainSpec(name, a, b, m, c, src.scene_toml, str(beds[-1]),
                             str(directory / name), src.step_revolutions, src.velocities))
    return out


def chain_paths(model, targets: dict) -> list[tuple[float, float, int, float]]:
    """The chained steps ``(a, b, m, c)`` that a surrogate's recorded steps call for (the rule
    of :func:`chain_plan`).

    Parameters
    ----------
    model : SpeedScheduledModel
        Its ``steps``: the step responses recorded from steady beds (rows of chained steps
        are skipped).
    targets : dict
        The speeds each speed steps to, ``{rpm: [rpm, ...]}``.
    """
    steps, out = model.steps, []
    for row, (a, b) in enumerate(steps.pairs):
        a, b = float(a), float(b)
        if steps.via[row, 1] or a not in targets or b not in targets:
            continue
        bed = model.steady_bed(b)
        last = steps.revolutions if steps.never_settles(row, bed) \
            else min(steps.settled_after(row, bed), 2)
        for m in range(1, last):
            out.extend((a, b, m, c) for c in targets[b] if c != a)
    return out


def step_run_finished(path, scene, to_rpm: float, revolutions: int) -> bool:
    """Whether ``path`` holds the finished step run from ``scene``'s steady bed to ``to_rpm``.

    Parameters
    ----------
    path : path-like
        The step run's trajectory file.
    scene : Scene
        The sweep's scene.
    to_rpm : float
        The speed stepped to.
    revolutions : int
        Revolutions of the step run.
    """
    from drumctl.trajectory import Trajectory

    if not Path(path).exists():
        return False
    try:
        tr = Trajectory.read(path)
    except StoreError:
        return False
    s = tr.scene
    return (s is not None and s.drum == scene.drum and s.particles == scene.particles
            and s.material == scene.material and s.run.seed == scene.run.seed
            and s.time_step == scene.time_step and float(tr.rpm[0]) == float(to_rpm)
            and tr.n_samples == revolutions * tr.samples_per_revolution + 1)


def _settle_flow(scene, spec: JobSpec, bed, warmup: int, job_dir: Path, shares=()):
    """The rest of the warm-up, then one revolution more at a time until the bed has settled
    (at most ``spec.settle_revolutions``); writes how many were added to ``settle.json``.
    ``shares``: the co-rotating share of each warm-up revolution already run after the first."""
    from drumctl import dem
    from drumctl.kinematics import regime_meta, settled

    shares = list(shares)
    if warmup:
        traj, bed = dem.run(scene, bed=bed, rpm=spec.rpm, warmup_revolutions=0,
                            revolutions=warmup, velocities=True, progress=False,
                            return_bed=True)
        shares += list(regime_meta(traj)["co_rotating_per_revolution"])
    added = 0
    while added < spec.settle_revolutions and not settled(shares):
        traj, bed = dem.run(scene, bed=bed, rpm=spec.rpm, warmup_revolutions=0, revolutions=1,
                            velocities=True, progress=False, return_bed=True)
        shares += list(regime_meta(traj)["co_rotating_per_revolution"])
        added += 1
    atomic_write_text(job_dir / "settle.json", json.dumps(
        {"added_revolutions": added, "settled": settled(shares),
         "co_rotating_per_revolution": [float(c) for c in shares]}))
    return bed


def _startup_record(scene, spec: JobSpec, bed, job_dir: Path):
    """Record the first ``spec.startup_revolutions`` revolutions out of the settled bed; returns
    the bed after the warm-up revolutions among them and how many those are.

    The physics is unchanged (a run continues exactly from its checkpoint): the warm-up goes on
    from the recorded run, and revolutions recorded beyond the warm-up are a branch of their
    own. The recording is what the surrogate's start-up operator (its first revolution) and its
    records of a bed getting under way (the later ones) are identified from: every speed of a
    sweep starts from the same settled bed.
    """
    from drumctl import dem
    from drumctl.trajectory import join

    total = spec.startup_revolutions
    warm = min(scene.run.warmup_revolutions, total)
    ckpt = job_dir / "startup.bed.h5"  # the bed after the `warm` revolutions
    if step_run_finished(spec.startup_path, scene, spec.rpm, total) and ckpt.exists():
        try:
            return dem.Bed.read(ckpt), warm
        except StoreError:
            pass  # damaged: run it again
    head, after = dem.run(scene, bed=bed, rpm=spec.rpm, warmup_revolutions=0, revolutions=warm,
                          velocities=spec.velocities, progress=False, return_bed=True)
    pieces = [head]
    if total > warm:
        pieces.append(dem.run(scene, bed=after, rpm=spec.rpm, warmup_revolutions=0,
                              revolutions=total - warm, velocities=spec.velocities,
                              progress=False))
    join(pieces).write(spec.startup_path)
    after.write(ckpt)
    return after, warm


def _startup_shares(scene, spec: JobSpec, recorded: int) -> list:
    """The co-rotating share of each recorded warm-up revolution after the first (what
    :func:`_settle_flow` goes on from)."""
    if recorded < 2:
        return []
    from drumctl.kinematics import regime_meta
    from drumctl.trajectory import Trajectory

    spr = scene.run.samples_per_revolution
    traj = Trajectory.read(spec.startup_path, samples=slice(spr, recorded * spr + 1))
    return list(regime_meta(traj)["co_rotating_per_revolution"])


def _identify(traj, spec: JobSpec):
    """The job's model from its learned trajectory, written to its result path."""
    from drumctl import markov
    from drumctl.cells import CellGrid

    grid = CellGrid.from_spec(spec.grid, traj.scene.drum.diameter)
    model = markov.estimate_from_trajectory(traj, grid=grid)
    model.write(spec.result_path)
    return model


def summarize(model) -> dict:
    """CDI with its interval, sigma1 and the observed regime of one model.

    ``cdi`` is the headline CDI with its 95 % interval ``[cdi_low, cdi_high]`` and
    ``cdi_halfwidth`` (:meth:`drumctl.markov.TransitionModel.cdi_estimate`: finite-data bias
    removed, particles and revolutions resampled); ``cdi_raw`` is the paper's eq. 19 on the
    estimated P, bias included. A fixed seed makes a summary the same every time it is made.
    ``learning_revolutions`` is how many revolutions P was identified from; ``regime`` is what
    the bed did (:attr:`~drumctl.markov.TransitionModel.regime`), ``"unknown"`` for a run
    without velocities.

    Parameters
    ----------
    model : TransitionModel
        One speed's model, with unit counts (identified from a trajectory).
    """
    from drumctl import analysis
    from drumctl.kinematics import warmup_drift

    est = model.cdi_estimate()
    sigma = analysis.singular_values(model.P)
    per_rev = model.meta.get("co_rotating_per_revolution")
    n_samples = model.meta.get("n_samples")
    return {"cdi": est.value, "cdi_low": est.low, "cdi_high": est.high,
            "cdi_halfwidth": est.halfwidth, "cdi_raw": est.raw,
            "sigma1": float(sigma[0]), "regime": model.regime or "unknown",
            "learning_revolutions": (float("nan") if n_samples is None else
                                     (int(n_samples) - 1) / model.samples_per_revolution),
            "co_rotating": float(model.meta.get("co_rotating", float("nan"))),
            "warmup_drift": float("nan") if per_rev is None else warmup_drift(per_rev)}


def cdi_target_warning(rpm: float, summary: dict) -> str | None:
    """The warning for a speed whose CDI target was not met within the cap, or None.

    Parameters
    ----------
    rpm : float
        The speed.
    summary : dict
        Its :func:`summarize` (with ``cdi_target``).
    """
    if not summary.get("cdi_target") or summary.get("cdi_target_met", True):
        return None
    from drumctl.markov.resampling import describe_cdi_target

    want = describe_cdi_target(summary["cdi_target"])
    return (f"warning: at {rpm:g} rpm the CDI is {summary['cdi']:.3f} +- "
            f"{summary['cdi_halfwidth']:.3f} after the cap of "
            f"{summary['learning_revolutions']:g} learning revolutions; the target was {want}")


def drift_warning(rpm: float, summary: dict) -> str | None:
    """The warning for a speed whose learning window began before the bed settled, or None.

    Parameters
    ----------
    rpm : float
        The speed.
    summary : dict
        Its :func:`summarize` entry (``warmup_drift``).
    """
    from drumctl.kinematics import DRIFT_LIMIT

    drift = summary.get("warmup_drift", float("nan"))
    if not drift > DRIFT_LIMIT:
        return None
    return (f"warning: at {rpm:g} rpm the bed had not settled when learning began: the share "
            f"turning with the wall changed by {drift:.2f} between the first learning "
            f"revolution and the last half of the window (more than {DRIFT_LIMIT:g}); P holds "
            "that transient. More warm-up revolutions (--warmup) leave it out.")


# ---------------------------------------------------------------------- the sweep
@dataclass
class SweepResult:
    """Outcome of a sweep: one entry per speed, in rpm order.

    Attributes
    ----------
    directory : Path
        The sweep folder.
    jobs : list of JobOutcome
        One per speed.
    chains : list of JobOutcome
        One per chained step run or found finished by this call (its ``key`` is the file
        name, its ``rpm`` the speed stepped to).
    startups : list of JobOutcome
        One per start-up run between identified speeds run or found finished by this call
        (``refine_startups``).
    """

    directory: Path
    jobs: list[JobOutcome]
    chains: list[JobOutcome] = field(default_factory=list)
    startups: list[JobOutcome] = field(default_factory=list)

    @property
    def scene(self) -> Scene:
        """The sweep's scene (its ``scene.toml``)."""
        return Scene.from_toml(self.directory / "scene.toml")

    @property
    def failed(self) -> list[JobOutcome]:
        """The speeds, chained steps and start-up runs that failed."""
        return [j for j in self.jobs + self.chains + self.startups if j.status == "failed"]

    @property
    def finished(self) -> list[JobOutcome]:
        return [j for j in self.jobs if j.status in ("done", "skipped")]

    def step_runs(self) -> list[Path]:
        """The recorded step changes of the sweep (``step_<a>to<b>rpm.h5``), by file name."""
        return sorted(self.directory.glob("step_*to*rpm.h5"))

    def models(self):
        """The identified TransitionModels of the finished speeds, in rpm order."""
        from drumctl.markov import TransitionModel

        return [TransitionModel.read(j.result_path) for j in self.finished]

    def trajectory(self, rpm: float):
        """The whole learning trajectory of one finished speed (its segments joined).

        Parameters
        ----------
        rpm : float
            A finished speed.
        """
        from drumctl.markov import TransitionModel
        from drumctl.trajectory import Trajectory, join

        job = next((j for j in self.finished if j.rpm == float(rpm)), None)
        if job is None:
            raise ValidationError(f"rpm = {rpm!r} has no finished job in this sweep; finished: "
                                  f"{', '.join(f'{j.rpm:g}' for j in self.finished)}")
        scene = TransitionModel.read(job.result_path).scene
        segments = sorted((self.directory / "jobs" / job.key).glob("seg_[0-9][0-9][0-9].h5"))
        return join([Trajectory.read(p) for p in segments], scene)

    def table(self) -> str:
        """Summary table: rpm, CDI with interval, sigma1, regime, wall time, status."""
        head = (f"{'rpm':>7}  {'CDI [95 %]':>25}  {'eq. 19':>7}  {'revs':>5}  "
                f"{'sigma1':>7}  {'regime':<13}  {'wall s':>7}  status")
        lines = [head, "-" * len(head)]
        for j in self.jobs:
            s = j.summary
            if s:
                lines.append(f"{j.rpm:7g}  {s['cdi']:7.3f} [{s['cdi_low']:7.3f}, "
                             f"{s['cdi_high']:7.3f}]  {s['cdi_raw']:7.3f}  "
                             f"{s['learning_revolutions']:5g}  {s['sigma1']:7.4f}  "
                             f"{s['regime']:<13}  {j.wall_time:7.1f}  {j.status}")
            else:
                lines.append(f"{j.rpm:7g}  {'-':>25}  {'-':>7}  {'-':>5}  {'-':>7}  "
                             f"{'-':<13}  {j.wall_time:7.1f}  {j.status}")
        for j in self.failed:
            what = f"{j.rpm:g} rpm" if j in self.jobs else j.key
            lines.append(f"failed at {what}: {j.error.splitlines()[0]}")
        return "\n".join(lines)


def read_index(directory: str | Path) -> dict:
    """Read a sweep's ``index.json`` (error if it is missing, damaged or from a newer drumctl).

    Parameters
    ----------
    directory : path-like
        A sweep folder.
    """
    path = Path(directory) / INDEX_NAME
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StoreError(f"{path}: no sweep index here") from None
    except OSError as exc:
        raise StoreError(f"{path}: cannot be read: {exc.strerror}") from None
    except ValueError as exc:  # not JSON, or not UTF-8
        raise StoreError(f"{path}: damaged sweep index: {exc}") from None
    if not isinstance(data, dict) or data.get("kind") != "sweep":
        raise StoreError(f"{path}: not a drumctl sweep index")
    version = data.get("version", 0)
    if not isinstance(version, int):
        raise StoreError(f"{path}: damaged sweep index: version {version!r} is not an integer")
    if version > INDEX_VERSION:
        raise StoreError(f"{path}: sweep index version {version} is newer than this "
                         f"drumctl reads ({INDEX_VERSION}); upgrade drumctl")
    jobs = data.get("jobs")
    if not isinstance(jobs, list) or not all(
            isinstance(j, dict) and isinstance(j.get("key"), str)
            and isinstance(j.get("wall_time", 0.0), (int, float)) for j in jobs):
        raise StoreError(f"{path}: damaged sweep index: 'jobs' is not a list of jobs with a "
                         "key and a wall time")
    return data


def _earlier_wall_times(directory: Path) -> dict[str, float]:
    """Wall times of jobs an earlier run of this sweep finished (empty if there is no index)."""
    try:
        return {j["key"]: float(j.get("wall_time", 0.0)) for j in read_index(directory)["jobs"]}
    except StoreError:
        return {}


def _write_index(directory: Path, scene: Scene, outcomes: dict[float, JobOutcome]) -> None:
    data = {"kind": "sweep", "version": INDEX_VERSION, "scene_key": scene_key(scene),
            "jobs": [asdict(outcomes[r]) for r in sorted(outcomes)]}
    atomic_write_text(directory / INDEX_NAME, json.dumps(data, indent=1))


def plan(scene: Scene, rpms, directory: str | Path, *, grid: str = "paper",
         segment_revolutions: int = 5, velocities: bool = True,
         step_revolutions: int = STEP_REVOLUTIONS, step_to: str = "all",
         settle_revolutions: int = 0, cdi_target=None,
         max_revolutions: int | None = None) -> list[JobSpec]:
    """The jobs of a sweep (one per speed), without running anything.

    ``step_revolutions`` > 0 adds, to every job, step changes to the other speeds (``step_to``:
    all of them, or its neighbours), run from its final steady bed for that many revolutions
    (0: none). The jobs come in the order they should start: the longest first.

    Parameters
    ----------
    scene : Scene
        As in :func:`run_sweep`.
    rpms : sequence of float
        As in :func:`run_sweep`.
    directory : path-like
        As in :func:`run_sweep`.
    grid : str
        As in :func:`run_sweep`.
    segment_revolutions : int
        As in :func:`run_sweep`.
    velocities : bool
        As in :func:`run_sweep`.
    step_revolutions : int
        As in :func:`run_sweep`.
    step_to : str
        As in :func:`run_sweep`.
    settle_revolutions : int
        As in :func:`run_sweep`.
    cdi_target, max_revolutions
        As in :func:`run_sweep`.
    """
    segment_revolutions = check_integer("segment_revolutions", segment_revolutions, 1)
    from drumctl.markov.resampling import MAX_REVOLUTIONS, parse_cdi_target

    target = "" if cdi_target is None else parse_cdi_target(cdi_target)
    if max_revolutions is not None and not target:
        raise ValidationError("max_revolutions caps learning towards a CDI target: give "
                              "cdi_target too")
    cap = 0
    if target:
        cap = check_integer("max_revolutions", MAX_REVOLUTIONS if max_revolutions is None
                            else max_revolutions, scene.run.revolutions,
                            what=f"an integer >= the scene's {scene.run.revolutions} learning "
                                 "revolutions")
    step_revolutions = check_integer("step_revolutions", step_revolutions, 0,
                                     what="an integer (0: no step changes)")
    if step_to not in STEP_TARGETS:
        raise ValidationError(f"step_to = {step_to!r} is not a choice: one of "
                              f"{', '.join(map(repr, STEP_TARGETS))} is allowed")
    settle_revolutions = check_integer("settle_revolutions", settle_revolutions, 0,
                                       what="an integer (0: the scene's warm-up only)")
    if settle_revolutions and not velocities:
        raise ValidationError("settle_revolutions needs velocities: the bed's settling is read "
                              "from the share of particles turning with the wall")
    directory = Path(directory)
    bed_path = directory / f"bed_{_bed_key(scene)}.h5"
    specs = []
    speeds = _check_speeds(rpms)
    for rpm in speeds:
        scene.check_sampling(rpm, rpm_name="rpm", exc=ValidationError)
    names = [_result_name(r) for r in speeds]
    if len(set(names)) < len(names):
        clash = next(r for r, nm in zip(speeds, names) if names.count(nm) > 1)
        raise ValidationError(f"rpm = {clash!r} is too close to another speed of the sweep: "
                              "their result files would share a name; use speeds that differ "
                              "in the first 6 significant digits")
    for k, rpm in enumerate(speeds):
        s = scene.updated(run={"rpm": rpm})
        key = scene_key(s, grid, segment_revolutions, velocities,
                        *((("settle", settle_revolutions),) if settle_revolutions else ()),
                        *((("cdi", target, cap),) if target else ()))
        targets = [b for j, b in enumerate(speeds)
                   if j != k and (step_to == "all" or abs(j - k) == 1)]
        steps = tuple((b, str(directory / step_name(rpm, b))) for b in targets) \
            if step_revolutions else ()
        specs.append(JobSpec(rpm, key, s.to_toml(), str(bed_path), str(directory / "jobs" / key),
                             str(directory / _result_name(rpm)), grid, int(segment_revolutions),
                             velocities, str(directory / f"startup_{rpm:g}rpm.h5"), steps,
                             int(step_revolutions), int(settle_revolutions), target, cap))
    return sorted(specs, key=lambda sp: -_cost(sp, scene))


def step_name(from_rpm: float, to_rpm: float) -> str:
    """File name of the step run from the steady bed at ``from_rpm`` to ``to_rpm``.

    Parameters
    ----------
    from_rpm, to_rpm : float
        The speeds, rpm.
    """
    return f"step_{from_rpm:g}to{to_rpm:g}rpm.h5"


def parse_step_name(name: str) -> tuple[float, float] | None:
    """``(from_rpm, to_rpm)`` of a :func:`step_name`, or None for another file name.

    Parameters
    ----------
    name : str
        A file name.
    """
    stem = Path(name).name
    if not (stem.startswith("step_") and stem.endswith("rpm.h5") and "to" in stem):
        return None
    a, _, b = stem[len("step_"):-len("rpm.h5")].partition("to")
    try:
        return float(a), float(b)
    except ValueError:
        return None


def chain_name(from_rpm: float, via_rpm: float, revolutions: int, to_rpm: float) -> str:
    """File name of the chained step: the steady bed at ``from_rpm``, ``revolutions`` at
    ``via_rpm``, then ``to_rpm``.

    Parameters
    ----------
    from_rpm, via_rpm, to_rpm : float
        The speeds, rpm.
    revolutions : int
        Revolutions at ``via_rpm``.
    """
    return f"chain_{from_rpm:g}to{via_rpm:g}x{int(revolutions)}to{to_rpm:g}rpm.h5"


def parse_chain_name(name: str) -> tuple[float, float, int, float] | None:
    """``(from_rpm, via_rpm, revolutions, to_rpm)`` of a :func:`chain_name`, or None.

    Parameters
    ----------
    name : str
        A file name.
    """
    stem = Path(name).name
    if not (stem.startswith("chain_") and stem.endswith("rpm.h5")):
        return None
    try:
        a, rest = stem[len("chain_"):-len("rpm.h5")].split("to", 1)
        b, rest = rest.split("x", 1)
        m, c = rest.split("to")
        return float(a), float(b), int(m), float(c)
    except ValueError:
        return None


@dataclass(frozen=True)
class SweepFiles:
    """What a sweep folder holds for a surrogate (:func:`sweep_files`).

    Attributes
    ----------
    models : list of Path
        ``model_<rpm>rpm.h5``, one per finished speed, in rpm order.
    startup : list of Path
        ``startup_<rpm>rpm.h5`` of those speeds and of the speeds between them that start-ups
        were added at (``refine_startups`` of :func:`run_sweep`), in rpm order.
    steps : list of (Path, float)
        ``step_<a>to<b>rpm.h5`` between those speeds, with the speed ``a`` stepped from.
    chains : list of (Path, (float, float, int))
        ``chain_<a>to<b>x<m>to<c>rpm.h5`` between those speeds, with ``(a, b, m)``.
    """

    models: list
    startup: list
    steps: list
    chains: list = field(default_factory=list)


def sweep_files(directory: str | Path, rpms=None) -> SweepFiles:
    """The models, start-up runs and step runs of a sweep folder, by the layout above.

    Parameters
    ----------
    directory : path-like
        A sweep folder (``drumctl sweep --out``).
    rpms : sequence of float, optional
        Only these speeds (and the steps between them); default: every identified speed.

    Raises
    ------
    ValidationError
        If the folder holds no identified model.
    """
    d = Path(directory)
    by_rpm = {}
    for path in d.glob("model_*rpm.h5"):
        try:
            by_rpm[float(path.name[len("model_"):-len("rpm.h5")])] = path
        except ValueError:
            continue
    if rpms is not None:
        wanted = {float(w) for w in rpms}
        by_rpm = {w: path for w, path in by_rpm.items() if w in wanted}
    if not by_rpm:
        raise ValidationError(f"{d}: no identified speed (model_<rpm>rpm.h5) in this folder; "
                              "is it a sweep folder (drumctl sweep --out)?")
    speeds = sorted(by_rpm)
    startup = {}  # those of the identified speeds, and the runs between them
    for path in d.glob("startup_*rpm.h5"):
        try:
            w = float(path.name[len("startup_"):-len("rpm.h5")])
        except ValueError:
            continue
        if w in by_rpm or speeds[0] < w < speeds[-1]:
            startup[w] = path
    steps = []
    for path in sorted(d.glob("step_*to*rpm.h5")):
        pair = parse_step_name(path.name)
        if pair is not None and pair[0] in by_rpm and pair[1] in by_rpm:
            steps.append((path, pair[0]))
    chains = []
    for path in sorted(d.glob("chain_*rpm.h5")):
        path_speeds = parse_chain_name(path.name)
        if path_speeds is not None and all(w in by_rpm for w in path_speeds[:2] + path_speeds[3:]):
            chains.append((path, path_speeds[:3]))
    return SweepFiles([by_rpm[w] for w in speeds], [startup[w] for w in sorted(startup)], steps,
                      chains)


def _cost(spec: JobSpec, scene: Scene) -> float:
    """Simulated time of a job in DEM steps (its steady revolutions and its step runs)."""
    warmup = scene.run.warmup_revolutions
    recorded_after = max(0, spec.startup_revolutions - warmup) if spec.startup_path and warmup \
        else 0
    revs = warmup + scene.run.revolutions + recorded_after
    return (revs * 60.0 / spec.rpm + sum(spec.step_revolutions * 60.0 / b
                                         for b, _ in spec.steps)) / scene.time_step


def _step_cost_line(specs, scene: Scene, step_to: str) -> str:
    """What the step runs cost: their number and share of the sweep's simulated time."""
    runs = sum(len(sp.steps) for sp in specs)
    total = sum(_cost(sp, scene) for sp in specs)
    steady = sum(_cost(dataclasses.replace(sp, steps=()), scene) for sp in specs)
    share = (total - steady) / total
    other = ("(--steps neighbours: steps to the next slower and faster speed only)"
             if step_to == "all" else "(--steps all: every pair)")
    return (f"{runs} step runs ({step_to}), {share:.0%} of the sweep's simulated time "
            f"{other}; --no-steps: none")


def _chain_cost_line(chains, specs, scene: Scene) -> str:
    """What the chained step runs cost: their number and share of the sweep's simulated time
    with them (they grow with the steps that do not settle at once times the speeds they step
    on to)."""
    chained = sum(c.revolutions * 60.0 / c.via_rpm + c.step_revolutions * 60.0 / c.to_rpm
                  for c in chains) / scene.time_step
    total = sum(_cost(sp, scene) for sp in specs) + chained
    return (f"{len(chains)} chained step runs (steps from beds that had not settled), "
            f"{chained / total:.0%} of the sweep's simulated time with them; --no-chains: none")


def _finished(spec: JobSpec) -> bool:
    from drumctl.markov import TransitionModel

    if not Path(spec.result_path).exists():
        return False
    try:
        model = TransitionModel.read(spec.result_path)
    except StoreError:
        return False
    # A result file of another job (other scene or settings at this rpm) is not ours; one
    # without unit counts (an older drumctl) is identified again from its segments.
    if (model.scene is None or model.scene.to_toml() != spec.scene_toml
            or model.unit_counts is None):
        return False
    return all(step_run_finished(path, model.scene, b, spec.step_revolutions)
               for b, path in spec.steps) and (
        not spec.startup_path or model.scene.run.warmup_revolutions < 1
        or step_run_finished(spec.startup_path, model.scene, spec.rpm,
                             spec.startup_revolutions))


def run_sweep(scene: Scene, rpms, directory: str | Path, *, grid: str = "paper",
              segment_revolutions: int = 5, velocities: bool = True,
              step_revolutions: int = STEP_REVOLUTIONS, step_to: str = "all",
              settle_revolutions: int = 0, chains: bool = True,
              refine_startups: bool = True, cdi_target=None, max_revolutions: int | None = None,
              workers: int | None = None,
              dask: str | None = None, progress: bool = True, log=print) -> SweepResult:
    """Settle once, run the DEM and identify P at every speed; resumable.

    Parameters
    ----------
    scene : Scene
        The drum; ``run.rpm`` is replaced by each speed of ``rpms``.
    rpms : sequence of float
        Drum speeds, rpm.
    directory : path-like
        Sweep folder (created). Re-running with the same folder resumes.
    grid : str
        A cell grid in the syntax of :meth:`drumctl.cells.CellGrid.from_spec` (default
        ``"paper"``: the paper's 88 cells).
    segment_revolutions : int
        Learning revolutions per checkpointed segment of a job.
    velocities : bool
        Store particle velocities in the trajectories: each model then carries the regime
        observed in its bed (:mod:`drumctl.kinematics`). Without them regimes are unknown.
    step_revolutions : int
        Revolutions of the step changes recorded after every speed's job: from its final
        steady bed to other speeds of the sweep, up and down (``step_<a>to<b>rpm.h5``; what
        the surrogate needs to cross regimes, :mod:`drumctl.step_response`). 0: none.
    step_to : {"all", "neighbours"}
        Step every speed's bed to every other speed (default: ``n (n - 1)`` step runs for ``n``
        speeds), or only to the next slower and faster one (``2 (n - 1)`` runs). A ring that
        collapses into a slow speed, or a bed lifted into the ring from a slow one, moves in
        its first revolution in a way no step between neighbours shows.
    settle_revolutions : int
        At most this many warm-up revolutions added, one at a time, after the scene's own
        until the bed has settled (:func:`drumctl.kinematics.settled`: the share turning with
        the wall changes by at most half of ``DRIFT_LIMIT`` from one revolution to the next),
        so that a bed still locking onto the wall stays out of P. 0 (default): the scene's
        warm-up only. The number added is in each summary (``settle_revolutions``).
    chains : bool
        After the jobs, record the chained steps (``chain_<a>to<b>x<m>to<c>rpm.h5``,
        :func:`chain_plan`): from the beds of the step runs that had not settled after one
        revolution, or never settled, stepped on to the other speeds. A ring stepped down to a
        cataracting speed and then to a slower one moves in a way neither step shows. With step
        runs only; ``False``: none.
    refine_startups : bool
        After the jobs, record start-ups between neighbouring speeds whose start-ups differ
        (beds more than :data:`STARTUP_TV` apart after some revolution), halving each such gap
        down to :data:`STARTUP_SPACING` of the critical speed (``startup_<rpm>rpm.h5`` at
        speeds that are not identified): what the surrogate's first revolutions out of a bed at
        rest are interpolated between. Needs warm-up revolutions (the start-ups are recorded
        from them); ``False``: none.
    cdi_target : str or float, optional
        Learn until the headline CDI is known this well: the half-width of its 95 % interval
        (``0.3``) or that half-width as a share of the CDI (``"5%"``). Learning goes on a
        segment at a time after the scene's revolutions until the target is met or
        ``max_revolutions`` are used (then the summary says ``cdi_target_met: False`` and the
        log warns with the width reached). Each summary holds ``learning_revolutions``.
    max_revolutions : int, optional
        The cap on learning revolutions with a target (default
        :data:`drumctl.markov.resampling.MAX_REVOLUTIONS`).
    workers : int, optional
        Parallel jobs (default: the number of cores).
    dask : str, optional
        ``"local"`` for a Dask LocalCluster, or a scheduler address ``tcp://HOST:PORT``.
    progress : bool
        Show a progress bar for the sweep.
    log : callable
        Receives one line per finished job.

    Returns
    -------
    SweepResult
    """
    from drumctl import dem
    from drumctl.cells import CellGrid

    directory = Path(directory)
    ensure_folder(directory)
    specs = plan(scene, rpms, directory, grid=grid, segment_revolutions=segment_revolutions,
                 velocities=velocities, step_revolutions=step_revolutions, step_to=step_to,
                 settle_revolutions=settle_revolutions, cdi_target=cdi_target,
                 max_revolutions=max_revolutions)
    CellGrid.from_spec(grid, scene.drum.diameter)  # a bad grid fails now, not in every job
    atomic_write_text(directory / "scene.toml", scene.to_toml())
    outcomes: dict[float, JobOutcome] = {}
    todo = []
    earlier = _earlier_wall_times(directory)
    for spec in specs:
        if _finished(spec):
            from drumctl.markov import TransitionModel

            summary = _job_summary(spec, TransitionModel.read(spec.result_path))
            outcomes[spec.rpm] = JobOutcome(spec.rpm, spec.key, "skipped", spec.result_path,
                                            earlier.get(spec.key, 0.0), summary)
        else:
            todo.append(spec)
    if todo and step_revolutions:
        log(_step_cost_line(specs, scene, step_to))
    if todo and not Path(specs[0].bed_path).exists():
        log(f"settling the bed once for {len(specs)} speeds ...")
        bed = dem.settle(scene, progress=progress)
        bed.write(specs[0].bed_path)
    _write_index(directory, scene, outcomes)
    if todo:
        # closing(): an interrupt here stops the workers now, not when the generator is collected
        with contextlib.closing(_execute(todo, workers=workers, dask=dask, progress=progress,
                                         log=log)) as finishing:
            for outcome in finishing:
                _record(outcome, outcomes, directory, scene, log)
    jobs = [outcomes[r] for r in sorted(outcomes)]
    done, startups = [], []
    complete = len(jobs) == len(specs) and not any(j.status == "failed" for j in jobs)
    if complete and refine_startups and scene.run.warmup_revolutions >= 1 and len(specs) > 1:
        startups = _refine_startups(directory, specs, scene, workers=workers, dask=dask,
                                    progress=progress, log=log)
    if chains and step_revolutions and complete:
        done = _run_chains(directory, specs, scene, workers=workers, dask=dask,
                           progress=progress, log=log)
    return SweepResult(directory, jobs, done, startups)


def _refine_startups(directory: Path, specs, scene: Scene, *, workers, dask, progress, log):
    """Add start-up runs between neighbouring start-up speeds whose beds differ
    (:func:`startup_refinement`), a round at a time, until none is called for; the outcomes
    of all of them."""
    from drumctl.cells import CellGrid
    from drumctl.trajectory import Trajectory

    grid = CellGrid.from_spec(specs[0].grid, scene.drum.diameter)
    revolutions = specs[0].startup_revolutions
    beds = {sp.rpm: startup_beds(Trajectory.read(sp.startup_path), grid) for sp in specs}
    spacing = STARTUP_SPACING * scene.critical_rpm
    outcomes = []
    while new := startup_refinement(beds, spacing):  # midpoints: never in beds yet
        todo = []
        for w in new:
            path = directory / f"startup_{w:g}rpm.h5"
            if step_run_finished(path, scene, w, revolutions):
                outcomes.append(JobOutcome(w, path.name, "skipped", str(path)))
                beds[w] = startup_beds(Trajectory.read(path), grid)
            else:
                todo.append(StartupSpec(w, path.name, scene.updated(run={"rpm": w}).to_toml(),
                                        specs[0].bed_path, str(path), revolutions,
                                        specs[0].velocities))
        if not todo:
            continue
        log(f"start-ups differ between neighbouring speeds: {len(todo)} start-up "
            f"run{'s' * (len(todo) > 1)} at " + ", ".join(f"{sp.rpm:g}" for sp in todo)
            + " rpm (--no-startup-refinement: none)")
        with contextlib.closing(_execute(todo, workers=workers, dask=dask, progress=progress,
                                         log=log, run=run_startup, unit="start-up")) as finishing:
            for outcome in finishing:
                outcomes.append(outcome)
                if outcome.status == "failed":
                    _say_failed(outcome, log)
                else:
                    beds[outcome.rpm] = startup_beds(Trajectory.read(outcome.result_path), grid)
        if any(o.status == "failed" for o in outcomes):
            break  # a gap without its midpoint would be split again
    return sorted(outcomes, key=lambda o: o.rpm)


def _run_chains(directory: Path, specs, scene: Scene, *, workers, dask, progress, log):
    """Run the chained steps the folder lacks; the outcomes of all of them."""
    todo, outcomes = [], []
    for spec in chain_plan(directory, specs):
        if step_run_finished(spec.path, scene, spec.to_rpm, spec.step_revolutions):
            outcomes.append(JobOutcome(spec.to_rpm, spec.key, "skipped", spec.path))
        else:
            todo.append(spec)
    if todo:
        log(_chain_cost_line(todo, specs, scene))
        with contextlib.closing(_execute(todo, workers=workers, dask=dask, progress=progress,
                                         log=log, run=run_chain, unit="chain")) as finishing:
            for outcome in finishing:
                outcomes.append(outcome)
                if outcome.status == "failed":
                    _say_failed(outcome, log)
    return sorted(outcomes, key=lambda o: o.key)


def _say_failed(outcome: JobOutcome, log) -> None:
    log(f"{outcome.key} FAILED after {outcome.wall_time:.1f} s: "
        f"{outcome.error.splitlines()[0]} (run the sweep again to retry)")


def _record(outcome: JobOutcome, outcomes: dict, directory: Path, scene: Scene, log) -> None:
    outcomes[outcome.rpm] = outcome
    _write_index(directory, scene, outcomes)
    if outcome.status == "done":
        s = outcome.summary
        log(f"{outcome.rpm:g} rpm done in {outcome.wall_time:.1f} s: CDI {s['cdi']:.3f} "
            f"[{s['cdi_low']:.3f}, {s['cdi_high']:.3f}] from {s['learning_revolutions']:g} "
            f"learning revolutions, regime {s['regime']}")
        for warning in (drift_warning(outcome.rpm, s), cdi_target_warning(outcome.rpm, s)):
            if warning:
                log(warning)
    else:
        log(f"{outcome.rpm:g} rpm FAILED after {outcome.wall_time:.1f} s: "
            f"{outcome.error.splitlines()[0]}")


def _execute(specs: list, *, workers, dask, progress, log=print, run=run_job,
             unit: str = "speed"):
    """Yield outcomes as jobs (``run(spec)`` each) finish, on local processes or Dask."""
    from tqdm.auto import tqdm

    bar = tqdm(total=len(specs), desc="sweep", unit=unit, disable=not progress)
    try:
        if dask is not None:
            yield from _execute_dask(specs, dask, workers, bar, run)
            return
        workers = workers or os.cpu_count() or 1
        if workers == 1 or len(specs) == 1:
            for spec in specs:
                yield run(spec)
                bar.update()
            return
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")  # no forked numba/thread state
        pool = ProcessPoolExecutor(max_workers=min(workers, len(specs)), mp_context=ctx,
                                   initializer=stop_worker_on_signals)
        try:
            futures = [pool.submit(call_in_worker, run, spec) for spec in specs]
            for fut in as_completed(futures):
                try:
                    outcome = fut.result()
                except BrokenProcessPool:
                    raise DrumctlError("a sweep worker process died (killed, out of memory or "
                                       "crashed); finished speeds and segments are kept: run "
                                       "the same sweep again to resume") from None
                yield outcome
                bar.update()
        except BaseException:  # an interrupt (or the consumer stopping): do not wait for jobs
            _stop_workers(pool, log)
            raise
        pool.shutdown()
    finally:
        bar.close()


def _stop_workers(pool: ProcessPoolExecutor, log, grace: float = 10.0) -> None:
    """Cancel the pending jobs and end the running ones (SIGTERM: their temporaries are removed
    and their checkpointed segments resume next time); SIGKILL after ``grace`` seconds."""
    processes = [p for p in getattr(pool, "_processes", {}).values() if p.is_alive()]
    log(f"sweep stopping: {len(processes)} worker processes told to stop (not waited for); "
        "finished speeds and segments are kept and resume on the next run")
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        p.terminate()
    deadline = time.monotonic() + grace
    for p in processes:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join()
    pool.shutdown(wait=True)  # its workers are gone: this only releases the pool's queues


def _execute_dask(specs, address, workers, bar, run=run_job):
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise DrumctlError("the Dask executor needs the [dask] extra: pip install "
                           "'drumctl[dask]'") from None
    if address == "local":
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        if not str(address).startswith(("tcp://", "tls://", "inproc://")):
            raise ValidationError(f"scheduler = {address!r}: use 'local' or an address like "
                                  "tcp://HOST:PORT")
        cluster, client = None, Client(address)
    try:
        futures = [client.submit(run, spec, key=f"drumctl-{spec.key}", pure=False)
                   for spec in specs]
        for fut in dask_completed(futures):
            yield fut.result()
            bar.update()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
