"""Running a drum: fill -> settle -> rotate -> sample, with checkpoints and a blow-up guard.

* :func:`settle` fills the drum at random (seeded by ``scene.run.seed``) and lets the bed settle
  under gravity with the drum at rest; the result is a :class:`Bed` checkpoint, so a speed sweep
  settles once and starts every speed from the same bed.
* :func:`run` turns the drum at a constant speed or along a speed schedule (one rpm per
  revolution, linear ramps of ``ramp_time`` s between them) for warm-up plus learning
  revolutions, and samples ``samples_per_revolution`` times per revolution at equal drum-angle
  steps (the step before a sample is shortened so the sample falls exactly on its angle).
* Between samples the state is checked (NaN, overlap, particle outside the drum); a failure
  raises :class:`~drumctl.errors.SimulationError` carrying the last good :class:`Bed`.

The whole state lives in one :class:`State` of preallocated arrays; the kernels of
:mod:`drumctl.dem.integrate` run thousands of steps per call and Python only acts between
samples. One thread, same scene and seed: the same trajectory, bit for bit.
"""

from __future__ import annotations

import math
import time as _time
from pathlib import Path

import numpy as np

from drumctl.dem.bed import Bed
from drumctl.dem.contact import make_params, new_block
from drumctl.dem.fill import random_fill
from drumctl.dem.integrate import (
    N_STATS,
    S_ANGLE,
    S_NEED,
    S_REBUILDS,
    S_STEPS,
    S_WORST,
    STATUS_CAPACITY,
    STATUS_NAN,
    make_stepper,
)
from drumctl.dem.neighbours import cell_grid
from drumctl.errors import (
    SimulationError,
    ValidationError,
    check_integer,
    check_positive,
    is_integer,
)
from drumctl.scene import GRAVITY, Scene
from drumctl.signals import raise_if_stopped
from drumctl.trajectory import Trajectory, TrajectoryWriter
from drumctl.units import rpm_to_rad_s

SKIN_FRACTION = 0.2
"""Verlet skin as a fraction of the largest particle diameter."""

MAX_OVERLAP_FRACTION = 0.3
"""An overlap above this fraction of the smaller radius stops the run (the bed is blowing up)."""

SETTLE_KE_FRACTION = 1e-5
"""Settled when the mean kinetic energy per particle is below this times m g d."""


SORT_INTERVAL = 1000
"""Steps between re-sorts of the particles into cell order (see :meth:`State.sort`)."""

SETTLE_CHECK_INTERVAL = 0.01
"""Seconds of simulated time between kinetic-energy checks while settling."""


# ---------------------------------------------------------------------- state
def _prefer_openmp() -> None:
    """Try numba's OpenMP threading layer before TBB, unless the user chose a layer.

    A parallel step launches several parallel regions; measured on the 2-core test machine, one
    region costs about 2 us with OpenMP and 20-120 us with TBB (numba's default first choice),
    which is more than a whole step of a 2000-particle bed. The priority only matters before
    numba launches its threads (the first parallel call or ``set_num_threads``); later it is a
    no-op, and a machine without OpenMP falls back to TBB or numba's own workqueue.
    """
    import os

    from numba.core import config

    if os.environ.get("NUMBA_THREADING_LAYER") or os.environ.get(
            "NUMBA_THREADING_LAYER_PRIORITY"):
        return
    if config.THREADING_LAYER == "default":
        config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]


class State:
    """All arrays of a running simulation (structure of arrays, (3, N) float64), preallocated.

    Parameters
    ----------
    scene : Scene
    bed : Bed
        Initial state (its contact history is restored onto the new Verlet list).
    skin : float, optional
        Verlet skin, m (default :data:`SKIN_FRACTION` of the largest diameter).
    prm : ndarray, optional
        Contact parameters (default :func:`drumctl.dem.contact.make_params` of the scene).
    threads : int
        1: the serial kernels (bit-reproducible); more: the numba-parallel kernels on that
        many threads (reproducible for the same thread count, not equal to the serial run).
    sort_interval : int
        Re-sort the particles into cell order every this many steps (0: never); see
        :meth:`sort`.

    The arrays hold the particles in storage order: slot ``s`` is particle ``ids[s]``. Read
    them in particle order with :meth:`positions`, :meth:`velocities`, :meth:`spins` and
    :meth:`radii`.
    """

    def __init__(self, scene, bed: Bed, *, skin: float | None = None, prm=None,
                 threads: int = 1, sort_interval: int = SORT_INTERVAL):
        n = bed.n_particles
        self.scene = scene
        self.n = n
        rmax = float(bed.radii.max())
        self.skin = SKIN_FRACTION * 2.0 * rmax if skin is None else float(skin)
        self.prm = make_params(scene, self.skin) if prm is None else np.asarray(prm, float)
        self.periodic = scene.drum.axial == "periodic"
        self.rolling = scene.material.rolling_friction > 0.0
        if not is_integer(threads) or threads < 1:
            raise ValidationError(f"threads = {threads!r}: a positive integer is required")
        self.threads = int(threads)
        self.stepper = make_stepper(self.rolling, self.periodic, self.threads > 1)
        if self.threads > 1:
            import numba

            _prefer_openmp()
            numba.set_num_threads(min(self.threads, numba.config.NUMBA_NUM_THREADS))
        if not is_integer(sort_interval) or sort_interval < 0:
            raise ValidationError(f"sort_interval = {sort_interval!r}: an integer >= 0 (steps; "
                                  "0: never re-sort) is required")
        self.sort_interval = int(sort_interval)
        self.steps_since_sort = bed.steps_since_sort
        ids = np.arange(n) if bed.storage_order is None else bed.storage_order
        self.ids = np.array(ids, dtype=np.int64)
        slot = np.empty(n, dtype=np.int64)
        slot[self.ids] = np.arange(n)

        def c(a):  # a private C-ordered copy in storage order: the bed must never be changed
            return np.ascontiguousarray(a[self.ids].T if a.ndim == 2 else a[self.ids])

        self.pos = c(bed.positions)
        self.vel = c(bed.velocities)
        self.omg = c(bed.spins)
        self.frc = c(bed.forces)
        self.trq = c(bed.torques)
        self.radius = c(bed.radii)
        self.mass = c(bed.masses)
        self.inv_mass = 1.0 / self.mass
        self.inv_inertia = 1.0 / (0.4 * self.mass * self.radius**2)
        self.hist_c = np.ascontiguousarray(bed.wall_history[0][self.ids])
        self.hist_lo = np.ascontiguousarray(bed.wall_history[1][self.ids])
        self.hist_hi = np.ascontiguousarray(bed.wall_history[2][self.ids])
        self.x_ref = np.empty_like(self.pos)
        self.time = float(bed.time)
        self.angle = float(bed.drum_angle)
        self.rpm = float(bed.rpm)
        cutoff = 2.0 * rmax + self.skin
        self.grid, ncells = cell_grid(scene.drum.radius, scene.drum.length, cutoff)
        self.cell_start = np.zeros(ncells + 1, dtype=np.int64)
        self.pcell = np.zeros(n, dtype=np.int64)
        self.cpos = np.zeros((4, n))
        self.rank = np.zeros(n, dtype=np.int64)
        self.cell_order = np.zeros(n, dtype=np.uint32)
        self.start = np.zeros(n + 1, dtype=np.int64)
        self.tmp_start = np.zeros(n, dtype=np.int64)
        self.tmp_end = np.zeros(n, dtype=np.int64)
        self.stats = np.zeros(N_STATS)
        self.blk = new_block()
        t = self.threads
        self.red = np.zeros(t)
        # per-thread scratch of the parallel kernels (empty for one thread)
        self.blk_t = np.stack([new_block() for _ in range(t)]) if t > 1 else np.zeros((1, 1))
        self.frc_t = np.zeros((t - 1, 3, n) if t > 1 else (1, 3, 1))  # threads 1..t-1
        self.trq_t = np.zeros_like(self.frc_t)
        self.rebuilds = 0
        self.steps = 0
        # the checkpoint's contact pairs, one row per particle, are the list the first build
        # carries the springs over from
        pairs = slot[bed.contact_pairs]
        by_row = np.argsort(pairs[:, 0], kind="stable")
        self._allocate(max(64, 8 * n, 2 * len(pairs)))
        self.nbr[:len(pairs)] = pairs[by_row, 1]
        self.hist[:len(pairs)] = bed.contact_history[by_row]
        np.cumsum(np.bincount(pairs[:, 0], minlength=n), out=self.start[1:])
        at = self.pos if bed.list_positions is None else c(bed.list_positions)
        while self._build(at) < 0:
            self._allocate(2 * self.nbr.shape[0])

    def _allocate(self, cap: int) -> None:
        """(Re)allocate the list arrays with capacity ``cap``, keeping the current list."""
        nbr = np.zeros(cap, dtype=np.uint32)
        hist = np.zeros((cap, 3))
        if hasattr(self, "nbr"):
            used = int(self.start[self.n])
            nbr[:used] = self.nbr[:used]
            hist[:used] = self.hist[:used]
        self.nbr, self.hist = nbr, hist
        self.tmp_nbr = np.zeros(cap, dtype=np.uint32)
        self.tmp_hist = np.zeros((cap, 3))
        # unsigned indices: numba skips its negative-index check on every access (7 % faster)
        self.buf_k = np.zeros(cap, dtype=np.uint32)  # list entries in contact, this step
        self.buf_i = np.zeros(cap, dtype=np.uint32)

    def rebuild(self) -> int:
        """Rebuild the Verlet list at the current positions (springs carried over).

        Returns the number of entries, or -1 if the list arrays are too small (nothing is
        changed then; grow them with :meth:`_allocate`).
        """
        return self._build(self.pos)

    def _build(self, at: np.ndarray) -> int:
        # the list of the particles at positions ``at`` (the current ones, or a checkpoint's
        # list positions), which become the reference of the rebuild criterion
        return self.stepper.initial_build(
            at, self.radius, self.grid, self.cell_start, self.pcell, self.cpos, self.rank,
            self.cell_order, self.start, self.nbr, self.hist, self.tmp_start, self.tmp_end,
            self.tmp_nbr, self.tmp_hist, self.x_ref, self.prm)

    @property
    def list_size(self) -> int:
        return int(self.start[self.n])

    def nbytes(self) -> int:
        """Bytes held by the state's arrays (the memory the simulation needs)."""
        return sum(v.nbytes for v in vars(self).values() if isinstance(v, np.ndarray))

    def advance(self, n_steps: int, dt: float, dt_last: float = 0.0, omega0: float = 0.0,
                alpha: float = 0.0) -> float:
        """Advance ``n_steps`` of ``dt`` plus one of ``dt_last``; returns the worst overlap.

        The drum turns at ``omega0 + alpha t`` (t from the start of this call). The particles
        are first re-sorted into cell order if ``sort_interval`` steps have passed since the
        last sort.

        Parameters
        ----------
        n_steps : int
            Steps of ``dt``.
        dt : float
            Time step, s.
        dt_last : float
            One more step of this length, s (0: none).
        omega0 : float
            Drum angular speed at the start, rad/s.
        alpha : float
            Its angular acceleration, rad/s^2.
        """
        if self.sort_interval and self.steps_since_sort >= self.sort_interval:
            self.sort()
        resume = False
        while True:
            status = self.stepper.advance(
                self.pos, self.vel, self.omg, self.frc, self.trq, self.radius, self.mass,
                self.inv_mass, self.inv_inertia, self.start, self.nbr, self.hist, self.buf_k,
                self.buf_i, self.blk, self.hist_c, self.hist_lo, self.hist_hi, self.x_ref,
                self.grid, self.cell_start, self.pcell, self.cpos, self.rank, self.cell_order,
                self.tmp_start, self.tmp_end, self.tmp_nbr, self.tmp_hist, self.prm,
                int(n_steps), float(dt), float(dt_last), float(omega0), float(alpha), resume,
                self.stats, self.blk_t, self.frc_t, self.trq_t, self.red)
            if status != STATUS_CAPACITY:
                break
            self._allocate(int(self.stats[S_NEED]))
            resume = True
        done = int(self.stats[S_STEPS])
        self.steps += done
        self.steps_since_sort += done
        self.rebuilds += int(self.stats[S_REBUILDS])
        self.time += n_steps * dt + (dt_last if dt_last > 0 else 0.0)
        self.angle += float(self.stats[S_ANGLE])
        if status == STATUS_NAN:
            raise _Blowup("nan", f"positions became NaN/inf after {done} of {n_steps} steps")
        return float(self.stats[S_WORST])

    def sort(self) -> None:
        """Re-sort the particles into the cell order of the last list build (ties by id).

        The drum mixes its bed, so particles that start as neighbours in memory end up far
        apart in it, and the force loop then misses the cache on every partner (measured: a
        bed of 200 000 particles in random order ran 2.2x slower than in cell order). The
        list is renumbered and then rebuilt at the positions of its last build, which is the
        list a run restarted from a checkpoint builds: the sort changes the order in which
        forces are summed, but not when the list is rebuilt.
        """
        n = self.n
        # pcell: the cell of each slot at the last build (positions x_ref)
        perm = np.lexsort((self.ids, self.pcell))  # new slot s holds old slot perm[s]
        self.steps_since_sort = 0
        if np.array_equal(perm, np.arange(n)):
            return
        for name in ("pos", "vel", "omg", "frc", "trq", "x_ref"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[:, perm]))
        for name in ("radius", "mass", "inv_mass", "inv_inertia", "ids", "hist_c", "hist_lo",
                     "hist_hi"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[perm]))
        slot = np.empty(n, dtype=np.int64)
        slot[perm] = np.arange(n)
        used = self.list_size
        rows = slot[np.repeat(np.arange(n), np.diff(self.start))]
        by_row = np.argsort(rows, kind="stable")
        self.nbr[:used] = slot[self.nbr[:used][by_row]]
        self.hist[:used] = self.hist[:used][by_row]
        np.cumsum(np.bincount(rows, minlength=n), out=self.start[1:])
        while self._build(self.x_ref.copy()) < 0:
            self._allocate(2 * self.nbr.shape[0])

    def positions(self) -> np.ndarray:
        """Centres, (N, 3), in particle order."""
        return self._by_particle(self.pos.T)

    def velocities(self) -> np.ndarray:
        """Velocities, (N, 3), in particle order."""
        return self._by_particle(self.vel.T)

    def spins(self) -> np.ndarray:
        """Angular velocities, (N, 3), in particle order."""
        return self._by_particle(self.omg.T)

    def radii(self) -> np.ndarray:
        """Radii, (N,), in particle order."""
        return self._by_particle(self.radius)

    def _by_particle(self, a: np.ndarray) -> np.ndarray:
        # a copy of per-slot rows ``a`` (leading axis: slots) in particle order
        out = np.empty(a.shape, dtype=a.dtype)
        out[self.ids] = a
        return out

    def contact_pairs(self):
        """Pairs (i, j), i < j, of particles with a non-zero tangential history, and their
        springs (of i), sorted by pair."""
        n = self.n
        used = self.list_size
        rows = np.repeat(np.arange(n), np.diff(self.start))
        h = self.hist[:used]
        live = np.any(h != 0.0, axis=1)
        i, j, h = self.ids[rows[live]], self.ids[self.nbr[:used][live]], h[live].copy()
        flip = i > j  # the spring seen from the other particle changes sign
        h[flip] *= -1.0
        pairs = np.stack([np.minimum(i, j), np.maximum(i, j)], axis=1)
        by_pair = np.lexsort((pairs[:, 1], pairs[:, 0]))
        return pairs[by_pair], h[by_pair]

    def to_bed(self, meta: dict | None = None, *, angle_origin: float | None = None,
               turns: int = 0) -> Bed:
        """A checkpoint of the current state (copies); see :class:`Bed` for the grid.

        Parameters
        ----------
        meta : dict, optional
            Scalars stored with the bed.
        angle_origin : float, optional
            Drum angle of the sample grid the bed continues (see :class:`Bed`).
        turns : int
            Whole revolutions of that grid already run.
        """
        pairs, hist = self.contact_pairs()
        by = self._by_particle
        return Bed(by(self.pos.T), by(self.vel.T), by(self.omg.T), by(self.frc.T),
                   by(self.trq.T), by(self.radius), by(self.mass), self.time, self.angle,
                   self.rpm, pairs, hist,
                   np.stack([by(self.hist_c), by(self.hist_lo), by(self.hist_hi)]), self.scene,
                   dict(meta or {}), angle_origin, turns, by(self.x_ref.T),
                   self.ids.copy(), self.steps_since_sort)

    def kinetic_energy(self) -> float:
        inertia = 0.4 * self.mass * self.radius**2
        return 0.5 * float(np.sum(self.mass * np.sum(self.vel**2, axis=0))
                           + np.sum(inertia * np.sum(self.omg**2, axis=0)))

    def check(self, worst_overlap: float) -> None:
        """Raise :class:`_Blowup` if the state is unphysical.

        Parameters
        ----------
        worst_overlap : float
            Largest overlap over the smaller radius, from :meth:`advance`.
        """
        if not np.all(np.isfinite(self.pos)) or not np.all(np.isfinite(self.vel)):
            raise _Blowup("nan", "positions or velocities became NaN/inf")
        R = self.scene.drum.radius
        r = np.sqrt(self.pos[0] ** 2 + self.pos[1] ** 2)
        out = np.nonzero(r > R)[0]
        if out.size == 0 and not self.periodic:
            z = self.pos[2]
            out = np.nonzero((z < 0.0) | (z > self.scene.drum.length))[0]
        if out.size:
            raise _Blowup("escape", f"particle {int(self.ids[out[0]])} left the drum (centre at "
                          f"r = {r[out[0]]:.4g} m, z = {self.pos[2, out[0]]:.4g} m; drum radius "
                          f"{R:.4g} m)")
        if worst_overlap > MAX_OVERLAP_FRACTION:
            raise _Blowup("overlap", f"an overlap reached {worst_overlap:.2f} of the particle "
                          f"radius (limit {MAX_OVERLAP_FRACTION})")


class _Blowup(Exception):  # noqa: N818 - internal signal, re-raised as SimulationError
    def __init__(self, cause: str, message: str):
        super().__init__(message)
        self.cause = cause


def _simulation_error(scene, exc: _Blowup, checkpoint: Bed, when: str) -> SimulationError:
    frac = scene.time_step_fraction
    return SimulationError(
        f"DEM blew up {when}: {exc} ({exc.cause}). The time step is {scene.time_step:.3g} s = "
        f"{frac:.2f} of the Rayleigh time step ({scene.rayleigh_time_step:.3g} s); the likely fix "
        f"is a smaller time step (e.g. run.time_step_fraction = 0.15, i.e. time_step = "
        f"{0.15 * scene.rayleigh_time_step:.3g} s), or stiffer particles / a slower drum if the "
        "overlaps come from violent impacts. The last good state is in .checkpoint.",
        checkpoint=checkpoint)


def _progress_bar(enabled: bool, total: float, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="rev", disable=not enabled, leave=False,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} rev [{elapsed}<{remaining}"
                           "{postfix}]")


# ---------------------------------------------------------------------- settle
def _bed_from_positions(scene, positions: np.ndarray) -> Bed:
    n = positions.shape[0]
    radii = np.full(n, scene.particles.radius)
    masses = np.full(n, scene.particles.mass)
    z = np.zeros((n, 3))
    return Bed(positions, z, z.copy(), z.copy(), z.copy(), radii, masses, scene=scene)


def fill(scene) -> Bed:
    """A bed of non-overlapping particles at random (seed ``scene.run.seed``), at rest.

    Parameters
    ----------
    scene : Scene
        The drum and its particles.
    """
    rng = np.random.default_rng(scene.run.seed)
    radii = np.full(scene.particles.count, scene.particles.radius)
    return _bed_from_positions(scene, random_fill(scene, radii, rng))


def settle(scene, *, progress: bool = True, skin: float | None = None,
           threads: int = 1) -> Bed:
    """Fill the drum at random and let the bed settle under gravity with the drum at rest.

    Settling stops once the mean kinetic energy per particle is below
    :data:`SETTLE_KE_FRACTION` ``* m g d`` (checked every :data:`SETTLE_CHECK_INTERVAL` s, after
    the time a particle needs to fall across the drum) or after ``scene.run.settle_time`` s.

    Parameters
    ----------
    scene : Scene
    progress : bool
        Show a tqdm bar (simulated seconds).
    skin : float, optional
        Verlet skin, m.
    threads : int
        Threads for the numba-parallel kernels (1: serial, bit-reproducible).

    Returns
    -------
    Bed
        The settled bed, at time 0 and drum angle 0 (settling time is not part of the run);
        ``meta`` records ``settle_seconds`` and ``settle_kinetic_energy``.
    """
    if not isinstance(scene, Scene):
        raise ValidationError(f"scene must be a drumctl Scene, got {type(scene).__name__}")
    bed = fill(scene)
    state = State(scene, bed, skin=skin, threads=threads)
    dt = scene.time_step
    m, d = scene.particles.mass, scene.particles.diameter
    threshold = SETTLE_KE_FRACTION * m * GRAVITY * d * scene.particles.count
    t_fall = math.sqrt(2.0 * scene.drum.diameter / GRAVITY)
    chunk = max(1, round(SETTLE_CHECK_INTERVAL / dt))
    t_end = scene.run.settle_time
    last_good = state.to_bed()
    ke = float("inf")
    from tqdm import tqdm

    with tqdm(total=t_end, desc="settle", disable=not progress, leave=False,
              bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s simulated [{elapsed}{postfix}]"
              ) as bar:
        while state.time < t_end - 0.5 * dt:
            n = min(chunk, max(1, round((t_end - state.time) / dt)))
            try:
                worst = state.advance(n, dt)
                state.check(worst)
            except _Blowup as exc:
                raise _simulation_error(scene, exc, last_good, "while settling") from None
            raise_if_stopped()
            bar.update(n * dt)
            ke = state.kinetic_energy()
            bar.set_postfix_str(f"KE {ke:.2e} J")
            last_good = None
            if state.time >= t_fall and ke < threshold:
                break
            last_good = state.to_bed()
    settled_for = state.time
    state.time = 0.0
    state.angle = 0.0
    return state.to_bed(meta={"settle_seconds": settled_for, "settle_kinetic_energy": ke,
                              "settle_threshold": threshold})


# ---------------------------------------------------------------------- rotate
class _SpeedProfile:
    """Drum speed as a function of time within each revolution: ramp, then constant."""

    def __init__(self, rpms: np.ndarray, ramp_time: float):
        self.rpms = np.asarray(rpms, float)
        self.ramp_time = ramp_time

    def revolution(self, k: int):
        """(rpm at the start, rpm after the ramp, ramp duration in s) of revolution k."""
        rb = float(self.rpms[k])
        if k == 0 or self.ramp_time <= 0.0 or self.rpms[k - 1] == rb:
            return rb, rb, 0.0
        return float(self.rpms[k - 1]), rb, self.ramp_time


def _validate_run_args(scene, rpm, schedule, ramp_time, warmup, revolutions, spr):
    run = scene.run
    warmup = run.warmup_revolutions if warmup is None else warmup
    spr = run.samples_per_revolution if spr is None else spr
    check_integer("warmup_revolutions", warmup, 0)
    check_integer("samples_per_revolution", spr, 1)
    ramp_time = check_positive("ramp_time", ramp_time, allow_zero=True, exc=ValidationError)
    if revolutions is not None and not is_integer(revolutions):
        check_integer("revolutions", revolutions, 1)
    if schedule is not None:
        if rpm is not None:
            raise ValidationError("give rpm or schedule, not both (rpm = "
                                  f"{rpm!r}, schedule of {len(schedule)} speeds)")
        sched = np.asarray(schedule, dtype=float).ravel()
        if sched.size == 0 or not np.all(np.isfinite(sched)) or np.any(sched <= 0.0):
            raise ValidationError(f"schedule = {schedule!r} is not allowed: it must be a "
                                  "non-empty sequence of finite rpm > 0, one per revolution")
        if revolutions is None:
            revolutions = sched.size - warmup
        if revolutions < 1 or sched.size != warmup + revolutions:
            raise ValidationError(
                f"schedule has {sched.size} speeds; it needs one per revolution, warm-up "
                f"({warmup}) plus learning ({revolutions}) = {warmup + max(revolutions, 0)}")
    else:
        rpm = run.rpm if rpm is None else check_positive("rpm", rpm, exc=ValidationError)
        revolutions = run.revolutions if revolutions is None else revolutions
    check_integer("revolutions", revolutions, 1)
    if schedule is None:
        sched = np.full(warmup + int(revolutions), float(rpm))
    scene.check_sampling(float(sched.max()), spr,
                         rpm_name="rpm" if schedule is None else "the fastest schedule speed",
                         spr_name="samples_per_revolution", exc=ValidationError)
    # a ramp must finish within its revolution
    w = rpm_to_rad_s(sched)
    if ramp_time > 0.0 and sched.size > 1:
        turn = 0.5 * (w[:-1] + w[1:]) * ramp_time
        bad = np.nonzero((turn >= 2.0 * math.pi) & (w[:-1] != w[1:]))[0]
        if bad.size:
            k = int(bad[0])
            raise ValidationError(
                f"ramp_time = {ramp_time!r} s is too long: the ramp from {sched[k]} to "
                f"{sched[k + 1]} rpm would take more than one revolution; use ramp_time < "
                f"{2.0 * math.pi / (0.5 * (w[k] + w[k + 1])):.3g} s")
    return sched, float(ramp_time), int(warmup), int(revolutions), int(spr)


def run(scene, *, bed: Bed | None = None, rpm: float | None = None, schedule=None,
        ramp_time: float = 0.0, warmup_revolutions: int | None = None,
        revolutions: int | None = None, samples_per_revolution: int | None = None,
        output: str | Path | None = None, velocities: bool = False, spins: bool = False,
        progress: bool = True, return_bed: bool = False, skin: float | None = None,
        threads: int = 1):
    """Turn the drum and sample the particles.

    Parameters
    ----------
    scene : Scene
    bed : Bed, optional
        Starting state (default: :func:`settle` of the scene). Reuse one settled bed for a sweep.
    rpm : float, optional
        Constant drum speed (default ``scene.run.rpm``).
    schedule : sequence of float, optional
        Drum speed (rpm) of each revolution, warm-up first then learning; instead of ``rpm``.
    ramp_time : float
        Seconds to change linearly between the speeds of consecutive revolutions (the ramp
        starts when a revolution starts and must end within it). The first revolution starts at
        its speed at once.
    warmup_revolutions, revolutions, samples_per_revolution : int, optional
        Default from ``scene.run``; with a schedule, ``revolutions`` defaults to
        ``len(schedule) - warmup_revolutions``.
    output : path-like, optional
        Stream the samples to this HDF5 trajectory file (bounded memory); the returned
        trajectory is read back from it.
    velocities, spins : bool
        Also sample velocities / angular velocities.
    progress : bool
        Show a tqdm bar: revolutions, simulated seconds, particle-steps per second.
    return_bed : bool
        Also return the final state as a :class:`Bed` (for checkpoints and restarts).
    skin : float, optional
        Verlet skin, m.
    threads : int
        Threads for the numba-parallel kernels (1: serial, bit-reproducible).

    Returns
    -------
    Trajectory or (Trajectory, Bed)
        ``revolutions * samples_per_revolution + 1`` samples, the first at the start of the
        first learning revolution, with time, cumulative drum angle and the rpm in effect.

    Raises
    ------
    SimulationError
        On NaN, an overlap above :data:`MAX_OVERLAP_FRACTION` of a radius, or a particle outside
        the drum; ``.checkpoint`` holds the last good :class:`Bed`.
    """
    if not isinstance(scene, Scene):
        raise ValidationError(f"scene must be a drumctl Scene, got {type(scene).__name__}")
    sched, ramp_time, warmup, revolutions, spr = _validate_run_args(
        scene, rpm, schedule, ramp_time, warmup_revolutions, revolutions,
        samples_per_revolution)
    if bed is None:
        bed = settle(scene, progress=progress, skin=skin, threads=threads)
    elif not isinstance(bed, Bed):
        raise ValidationError(f"bed must be a Bed, got {type(bed).__name__}")
    elif bed.n_particles != scene.particles.count:
        raise ValidationError(f"bed holds {bed.n_particles} particles but the scene has "
                              f"particles.count = {scene.particles.count}")
    used = scene.updated(run={"rpm": float(sched[0]), "warmup_revolutions": warmup,
                              "revolutions": revolutions, "samples_per_revolution": spr})
    state = State(used, bed, skin=skin, threads=threads)
    profile = _SpeedProfile(sched, ramp_time)
    dt = used.time_step
    n_total = warmup + revolutions
    # start_rpm: the speed the bed was turning at (0 for a settled bed); a run from a steady
    # bed at another speed is a step change, which the surrogate's step responses need to know
    meta = {"warmup_revolutions": warmup, "ramp_time": ramp_time, "time_step": dt,
            "skin": state.skin, "seed": scene.run.seed, "threads": state.threads,
            "start_rpm": float(bed.rpm)}
    if schedule is not None:
        meta["schedule_rpm"] = np.asarray(sched)

    writer = None
    blocks: list = []
    if output is not None:
        writer = TrajectoryWriter(output, state.radii(), spr, scene=used, velocities=velocities,
                                  spins=spins, meta=meta)

    def record():
        rpm_now = state.rpm
        sample = (state.positions(), state.time, state.angle, rpm_now,
                  state.velocities() if velocities else None,
                  state.spins() if spins else None)
        if writer is not None:
            writer.append(*sample)
        else:
            blocks.append(sample)

    # Sample angles continue the bed's grid, computed the same way however a run is split, so
    # that a run continued from its final bed reproduces the whole run bit for bit.
    origin, turns = bed.angle_origin, bed.turns
    last_good = state.to_bed()
    wall_clock = _time.perf_counter()
    steps0 = state.steps
    bar = _progress_bar(progress, n_total, "rotate")
    try:
        for k in range(n_total):
            ra, rb, tr = profile.revolution(k)
            wa, wb = rpm_to_rad_s(ra), rpm_to_rad_s(rb)
            tau = 0.0  # time since the start of this revolution
            state.rpm = ra
            if k == warmup:
                record()
            for s in range(1, spr + 1):
                target = origin + 2.0 * math.pi * ((turns + k) + s / spr)
                tau, worst = _advance_to(state, target, wa, wb, tr, tau, dt)
                state.angle = target  # exact sample angles (the kernel agrees to rounding)
                state.rpm = rb if tau >= tr else ra + (rb - ra) * tau / tr
                try:
                    state.check(worst)
                except _Blowup as exc:
                    raise _simulation_error(used, exc, last_good,
                                            f"in revolution {k + 1} of {n_total}") from None
                if k >= warmup:
                    record()
                raise_if_stopped()
                last_good = state.to_bed()
                bar.update(1.0 / spr)
                elapsed = _time.perf_counter() - wall_clock
                rate = (state.steps - steps0) * state.n / max(elapsed, 1e-9)
                bar.set_postfix_str(f"t={state.time:.3f} s, {rate / 1e6:.2f} M particle-steps/s")
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        bar.close()
    elapsed = _time.perf_counter() - wall_clock
    meta["wall_seconds"] = elapsed
    meta["particle_steps_per_second"] = (state.steps - steps0) * state.n / max(elapsed, 1e-9)
    meta["rebuilds"] = state.rebuilds
    if writer is not None:
        writer.close({key: meta[key] for key in ("wall_seconds", "particle_steps_per_second",
                                                 "rebuilds")})
        traj = Trajectory.read(output)
    else:
        pos, times, angles, rpms, vel, spin = zip(*blocks)
        traj = Trajectory(np.stack(pos), np.array(times), np.array(angles), np.array(rpms), spr,
                          state.radii(), np.stack(vel) if velocities else None,
                          np.stack(spin) if spins else None, used, meta)
    if return_bed:
        return traj, state.to_bed(angle_origin=origin, turns=turns + n_total)
    return traj


def _advance_to(state: State, target: float, wa: float, wb: float, tr: float, tau: float,
                dt: float) -> tuple[float, float]:
    """Advance until the drum angle reaches ``target``.

    The revolution's speed ramps linearly from ``wa`` to ``wb`` (rad/s) during its first ``tr``
    seconds, then stays at ``wb``; ``tau`` is the time since the revolution started. Returns the
    new ``tau`` and the worst overlap seen.
    """
    worst = 0.0
    while True:
        remaining = target - state.angle
        if tau < tr:
            alpha = (wb - wa) / tr
            w0 = wa + alpha * tau
            left = tr - tau
            ramp_angle = w0 * left + 0.5 * alpha * left * left
            if remaining <= ramp_angle:
                # w0 T + alpha T^2 / 2 = remaining, in the cancellation-free form
                T = 2.0 * remaining / (w0 + math.sqrt(max(w0 * w0 + 2.0 * alpha * remaining,
                                                          0.0)))
                final = True
            else:
                T, remaining, final = left, ramp_angle, False
        else:
            alpha, w0 = 0.0, wb
            T = remaining / wb
            final = True
        n = int(T // dt)
        rest = T - n * dt
        if rest < 1e-9 * dt:
            rest = 0.0
        before = state.angle
        worst = max(worst, state.advance(n, dt, rest, w0, alpha))
        # the kernel integrates the angle too; keep the analytic value (no drift)
        state.angle = before + remaining
        if not final:
            tau = tr
            continue
        return tau + T, worst
