"""Trajectories: sampled particle positions (and optionally velocities, spins) of a drum run.

Frame convention: the drum axis is the z axis through the origin, gravity acts along -y, the drum
turns counter-clockwise seen from +z for positive rpm. The cross-section the cells cut is (x, y).

A :class:`Trajectory` is what the DEM produces and what identification consumes; users with
another DEM code enter here through :func:`read_liggghts_dump` or :meth:`Trajectory.from_arrays`.
Long runs stream to disk through :class:`TrajectoryWriter`, so memory stays bounded.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drumctl.errors import StoreError, ValidationError, check_integer
from drumctl.scene import read_scene
from drumctl.store import atomic_h5, open_h5, read_meta
from drumctl.units import rpm_to_rad_s

KIND = "trajectory"

# the option of ``drumctl simulate`` that records each optional per-particle field
_RECORD_FLAGS = {"velocities": "--velocities", "spins": "--spins"}


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Sampled particle states of one drum run.

    Attributes
    ----------
    meta : dict
        Scalars stored with the data (how it was made).
    positions : ndarray, shape (n_samples, n_particles, 3)
        Particle centres, m, in the drum frame convention of this module.
    times : ndarray, shape (n_samples,)
        Simulated time of each sample, s.
    drum_angle : ndarray, shape (n_samples,)
        Drum rotation angle at each sample, rad (cumulative, not wrapped).
    rpm : ndarray, shape (n_samples,)
        Drum speed in effect at each sample (constant for a constant-speed run).
    samples_per_revolution : int
        Samples per drum revolution; a lag of one revolution is this many samples.
    radii : ndarray, shape (n_particles,)
        Particle radii, m.
    velocities, spins : ndarray or None, shape (n_samples, n_particles, 3)
        Only when the run asked for them.
    scene : Scene or None
        The scene that made the data.
    """

    positions: np.ndarray
    times: np.ndarray
    drum_angle: np.ndarray
    rpm: np.ndarray
    samples_per_revolution: int
    radii: np.ndarray
    velocities: np.ndarray | None = None
    spins: np.ndarray | None = None
    scene: object | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        pos = np.asarray(self.positions, dtype=float)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise ValidationError(f"positions has shape {pos.shape}; (n_samples, n_particles, 3) "
                                  "is required")
        n_s, n_p, _ = pos.shape
        object.__setattr__(self, "positions", pos)
        for name in ("times", "drum_angle", "rpm"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (n_s,):
                raise ValidationError(f"{name} has shape {arr.shape}; ({n_s},) is required "
                                      "(one value per sample)")
            object.__setattr__(self, name, arr)
        radii = np.asarray(self.radii, dtype=float)
        if radii.shape != (n_p,):
            raise ValidationError(f"radii has shape {radii.shape}; ({n_p},) is required")
        object.__setattr__(self, "radii", radii)
        for name in ("velocities", "spins"):
            arr = getattr(self, name)
            if arr is not None:
                arr = np.asarray(arr, dtype=float)
                if arr.shape != pos.shape:
                    raise ValidationError(f"{name} has shape {arr.shape}; {pos.shape} is "
                                          "required (same as positions)")
                object.__setattr__(self, name, arr)
        object.__setattr__(self, "samples_per_revolution",
                           _check_samples_per_revolution(self.samples_per_revolution))

    def __repr__(self) -> str:
        rpm = self.rpm[np.isfinite(self.rpm)]
        if rpm.size == 0:
            speed = "rpm unknown"
        elif rpm.min() == rpm.max():
            speed = f"{rpm[0]:g} rpm"
        else:
            speed = f"{rpm.min():g}-{rpm.max():g} rpm"
        # without a speed, from_arrays counts time in revolutions, not seconds
        span = (f", t = {self.times[0]:.4g}-{self.times[-1]:.4g} s" if rpm.size else "")
        fields = [n for n in ("velocities", "spins") if getattr(self, n) is not None]
        drum = ("" if self.scene is None
                else f"; drum {1000 * self.scene.drum.diameter:.4g} mm")
        return (f"Trajectory({self.n_samples} samples x {self.n_particles} particles over "
                f"{self.n_revolutions:g} rev at {speed} ({self.samples_per_revolution} "
                f"samples/rev){span}; {', '.join(fields) or 'positions only'}{drum})")

    # ------------------------------------------------------------------ shape
    @property
    def n_samples(self) -> int:
        return self.positions.shape[0]

    @property
    def n_particles(self) -> int:
        return self.positions.shape[1]

    @property
    def n_revolutions(self) -> float:
        """Revolutions spanned by the samples (n_samples - 1 intervals)."""
        return (self.n_samples - 1) / self.samples_per_revolution

    @property
    def cross_section(self) -> np.ndarray:
        """The (x, y) coordinates the cells cut, shape (n_samples, n_particles, 2) (a view)."""
        return self.positions[:, :, :2]

    def require(self, name: str, purpose: str) -> np.ndarray:
        """The stored ``velocities`` or ``spins``, or a clear error saying how to record them.

        Parameters
        ----------
        name : {"velocities", "spins"}
        purpose : str
            What needs them, for the message (e.g. ``"colouring by speed"``).

        Raises
        ------
        ValidationError
            If the run did not store them.
        """
        if name not in _RECORD_FLAGS:
            raise ValidationError(f"name = {name!r}; use one of {', '.join(_RECORD_FLAGS)}")
        values = getattr(self, name)
        if values is None:
            flag = _RECORD_FLAGS[name]
            raise ValidationError(
                f"this trajectory holds no {name}, which {purpose} needs: record them with "
                f"'drumctl simulate {flag}' (in Python: drumctl.dem.run(..., {name}=True))"
                + ("; sweeps record velocities unless --no-velocities is given"
                   if name == "velocities" else ""))
        return values

    def sample_indices(self, samples: slice) -> np.ndarray:
        """The indices of the samples ``samples`` picks, at least one.

        Parameters
        ----------
        samples : slice
            Samples of this trajectory.

        Raises
        ------
        ValidationError
            If ``samples`` is not a slice or picks no sample.
        """
        if not isinstance(samples, slice):
            raise ValidationError(f"samples = {samples!r}; a slice is required")
        index = np.arange(self.n_samples)[samples]
        if index.size == 0:
            raise ValidationError(f"samples = {samples!r} selects none of the trajectory's "
                                  f"{self.n_samples} samples")
        return index

    def select(self, samples: slice = slice(None)) -> Trajectory:
        """A trajectory holding a slice of the samples.

        A step thins the sampling: it must divide ``samples_per_revolution``, which becomes
        ``samples_per_revolution // step``, so a lag of one revolution stays one revolution.

        Parameters
        ----------
        samples : slice
            The samples kept.
        """
        samples, spr = _check_sample_slice(samples, self.samples_per_revolution)

        def pick(a):
            return None if a is None else a[samples]
        return Trajectory(self.positions[samples], self.times[samples],
                          self.drum_angle[samples], self.rpm[samples], spr, self.radii,
                          pick(self.velocities), pick(self.spins), self.scene, dict(self.meta))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_arrays(cls, positions, samples_per_revolution: int, *, times=None, rpm=None,
                    radii=None, drum_angle=None, **kwargs) -> Trajectory:
        """Wrap plain arrays. ``positions`` may be (S, N, 2) (cross-section only) or (S, N, 3).

        Missing times are sample indices / samples_per_revolution revolutions at ``rpm``
        (or unit spacing without rpm); missing radii are zeros.

        Parameters
        ----------
        positions : array_like, shape (S, N, 2) or (S, N, 3)
            Centres, m.
        samples_per_revolution : int
            Samples per drum revolution.
        times : array_like, shape (S,), optional
            s.
        rpm : float or array_like, optional
            Drum speed (per sample).
        radii : array_like, shape (N,), optional
            m.
        drum_angle : array_like, shape (S,), optional
            rad.
        **kwargs
            Further :class:`Trajectory` fields (``velocities``, ``spins``, ``scene``, ``meta``).
        """
        _check_samples_per_revolution(samples_per_revolution)
        pos = np.asarray(positions, dtype=float)
        if pos.ndim == 3 and pos.shape[2] == 2:
            pos = np.concatenate([pos, np.zeros(pos.shape[:2] + (1,))], axis=2)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise ValidationError(f"positions has shape {pos.shape}; (n_samples, n_particles, 2 "
                                  "or 3) is required")
        n_s, n_p = pos.shape[:2]
        if rpm is None:
            rpm_arr = np.full(n_s, np.nan)
        else:
            rpm_arr = np.broadcast_to(np.asarray(rpm, dtype=float), (n_s,)).copy()
        if times is None:
            # Without an rpm, time is measured in revolutions; with a varying one it accumulates.
            period = 60.0 / rpm_arr[:-1] if rpm is not None else np.ones(n_s - 1)
            times = np.concatenate([[0.0], np.cumsum(period / samples_per_revolution)])
        if drum_angle is None:
            drum_angle = 2.0 * np.pi * np.arange(n_s) / samples_per_revolution
        if radii is None:
            radii = np.zeros(n_p)
        return cls(pos, times, drum_angle, rpm_arr, samples_per_revolution, radii, **kwargs)

    # ------------------------------------------------------------------ files
    def write(self, path: str | Path) -> Path:
        """Write to HDF5 atomically, with the scene beside the data.

        Parameters
        ----------
        path : path-like
            The file.
        """
        with TrajectoryWriter(path, self.radii, self.samples_per_revolution, scene=self.scene,
                              velocities=self.velocities is not None,
                              spins=self.spins is not None, meta=self.meta) as writer:
            writer.append_block(self.positions, self.times, self.drum_angle, self.rpm,
                                self.velocities, self.spins)
        return Path(path)

    @classmethod
    def read(cls, path: str | Path, samples: slice = slice(None)) -> Trajectory:
        """Read a trajectory written by drumctl (optionally a slice of the samples, as in
        :meth:`select`).

        Parameters
        ----------
        path : path-like
            A file of kind ``"trajectory"``.
        samples : slice
            The samples to read.
        """
        with open_h5(path, KIND) as fh:
            try:
                spr = int(fh.attrs["samples_per_revolution"])
                samples, spr = _check_sample_slice(samples, spr)
                g = fh["samples"]
                positions = g["positions"][samples]
                times = g["times"][samples]
                angle = g["drum_angle"][samples]
                rpm = g["rpm"][samples]
                vel = g["velocities"][samples] if "velocities" in g else None
                spin = g["spins"][samples] if "spins" in g else None
                radii = fh["radii"][()]
                complete = bool(fh.attrs.get("complete", True))
            except KeyError as exc:
                raise StoreError(f"{path}: damaged trajectory file, missing {exc}") from None
            meta = read_meta(fh)
            scene = read_scene(fh)
        if not complete:
            raise StoreError(f"{path}: trajectory was not closed properly (run interrupted)")
        return cls(positions, times, angle, rpm, spr, radii, vel, spin, scene, meta)


def join(pieces, scene=None) -> Trajectory:
    """Consecutive runs as one trajectory: each starts where the one before ended, so the
    repeated first sample of every later piece is dropped.

    Parameters
    ----------
    pieces : sequence of Trajectory
        In order; the first one's metadata is kept.
    scene : Scene, optional
        The scene the result carries (default: the first piece's).
    """
    first = pieces[0]
    parts = [first] + [p.select(slice(1, None)) for p in pieces[1:]]

    def cat(name):
        arrays = [getattr(p, name) for p in parts]
        return None if arrays[0] is None else np.concatenate(arrays)

    return Trajectory(cat("positions"), cat("times"), cat("drum_angle"), cat("rpm"),
                      first.samples_per_revolution, first.radii, cat("velocities"),
                      cat("spins"), first.scene if scene is None else scene, dict(first.meta))


def parse_sample_slice(text: str, flag: str = "--samples") -> slice:
    """A slice of samples from ``START:STOP[:STEP]`` text (Python slice rules; any part may be
    empty, ``-1`` is the last sample), as the command line takes it.

    Parameters
    ----------
    text : str
        The slice.
    flag : str
        The command line's flag, for the error message.

    Raises
    ------
    ValidationError
        Naming ``flag`` when the text is not such a slice or the step is not positive.
    """
    parts = str(text).strip().split(":")
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        start, stop, *step = (int(p) if p.strip() else None for p in parts)
    except ValueError:
        raise ValidationError(f"{flag} {text!r} is not understood: use START:STOP or "
                              "START:STOP:STEP with integers, any part may be empty (e.g. "
                              "'-20:' for the last 20 samples, '::2' for every other one)"
                              ) from None
    step = step[0] if step else None
    if step is not None and step < 1:
        raise ValidationError(f"{flag} {text!r}: the step must be a positive integer")
    return slice(start, stop, step)


def _check_meta(key, value) -> None:
    ok = isinstance(value, (str, bool, int, float, np.generic)) or (
        isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype.kind in "biuf")
    if not ok:
        raise ValidationError(f"meta[{key!r}] = {value!r}: a number, string, bool or 1-D "
                              "numeric array is required (it is stored as an HDF5 attribute)")


def _check_sample_slice(samples, spr: int) -> tuple[slice, int]:
    """The slice and the samples per revolution it leaves (the step must divide ``spr``)."""
    if not isinstance(samples, slice):
        raise ValidationError(f"samples = {samples!r}; a slice is required (e.g. slice(10, None) "
                              "or slice(None, None, 2)), so that revolutions stay countable")
    step = 1 if samples.step is None else samples.step
    if step < 1 or spr % step:
        raise ValidationError(f"samples = {samples!r}: the step {step} must be a positive "
                              f"divisor of samples_per_revolution = {spr}")
    return samples, spr // step


def _check_samples_per_revolution(spr) -> int:
    return check_integer("samples_per_revolution", spr, 1)


class TrajectoryWriter:
    """Stream samples to an HDF5 trajectory file; the file appears only on :meth:`close`.

    Parameters
    ----------
    chunk_samples : int
        Samples per HDF5 chunk.
    path : path-like
        Final file. While writing, data go to a temporary file beside it.
    radii : array_like, shape (n_particles,)
    samples_per_revolution : int
    scene : Scene, optional
    velocities, spins : bool
        Whether :meth:`append` receives (and stores) them.
    meta : dict, optional
        Scalars stored as attributes ``meta_<key>``.
    """

    def __init__(self, path, radii, samples_per_revolution: int, *, scene=None,
                 velocities: bool = False, spins: bool = False, meta: dict | None = None,
                 chunk_samples: int = 16):
        self.path = Path(path)
        self.radii = np.asarray(radii, dtype=float)
        self.n_particles = self.radii.shape[0]
        for key, value in (meta or {}).items():
            _check_meta(key, value)
        self._ctx = atomic_h5(self.path, KIND, scene=scene)
        self._fh = self._ctx.__enter__()
        try:
            g = self._create(samples_per_revolution, velocities, spins, meta, chunk_samples)
        except BaseException:
            self._ctx.__exit__(RuntimeError, RuntimeError("writer setup failed"), None)
            raise
        self._group = g
        self.n_samples = 0
        self._closed = False

    def _create(self, samples_per_revolution, velocities, spins, meta, chunk_samples):
        fh = self._fh
        fh.attrs["samples_per_revolution"] = int(samples_per_revolution)
        fh.attrs["complete"] = False
        for key, value in (meta or {}).items():
            fh.attrs[f"meta_{key}"] = value
        fh.create_dataset("radii", data=self.radii)
        g = fh.create_group("samples")
        n = self.n_particles
        chunk = (max(1, chunk_samples), n, 3)
        self._vectors = ["positions"] + (["velocities"] if velocities else []) + (
            ["spins"] if spins else [])
        for name in self._vectors:
            g.create_dataset(name, shape=(0, n, 3), maxshape=(None, n, 3), dtype="f8",
                             chunks=chunk)
        for name in ("times", "drum_angle", "rpm"):
            g.create_dataset(name, shape=(0,), maxshape=(None,), dtype="f8", chunks=(1024,))
        return g

    def append(self, position, time, angle, rpm, velocity=None, spin=None) -> None:
        """Append one sample (position of shape (n_particles, 3)).

        Parameters
        ----------
        position : array_like, shape (n_particles, 3)
            Centres, m.
        time : float
            s.
        angle : float
            Drum angle, rad.
        rpm : float
            Drum speed.
        velocity, spin : array_like, shape (n_particles, 3), optional
            When the writer stores them.
        """
        def one(a):
            return None if a is None else np.asarray(a)[None]
        self.append_block(np.asarray(position)[None], [time], [angle], [rpm], one(velocity),
                          one(spin))

    def append_block(self, positions, times, angles, rpms, velocities=None, spins=None) -> None:
        """Append several samples at once.

        Parameters
        ----------
        positions : array_like, shape (k, n_particles, 3)
            Centres, m.
        times, angles, rpms : array_like, shape (k,)
            Per sample.
        velocities, spins : array_like, shape (k, n_particles, 3), optional
            When the writer stores them.
        """
        data = {"positions": positions, "velocities": velocities, "spins": spins}
        k = np.asarray(positions).shape[0]
        start = self.n_samples
        for name in self._vectors:
            if data[name] is None:
                raise ValidationError(f"this writer stores {name}; pass them to append")
            ds = self._group[name]
            ds.resize(start + k, axis=0)
            ds[start:] = data[name]
        for name, values in (("times", times), ("drum_angle", angles), ("rpm", rpms)):
            ds = self._group[name]
            ds.resize(start + k, axis=0)
            ds[start:] = np.asarray(values, dtype=float)
        self.n_samples = start + k

    def close(self, meta: dict | None = None) -> Path:
        """Mark the file complete and move it into place.

        Parameters
        ----------
        meta : dict, optional
            Further scalars stored as attributes ``meta_<key>`` (numbers known only at the end,
            such as the wall time).
        """
        if not self._closed:
            for key, value in (meta or {}).items():
                _check_meta(key, value)
                self._fh.attrs[f"meta_{key}"] = value
            self._fh.attrs["complete"] = True
            self._closed = True
            self._ctx.__exit__(None, None, None)
        return self.path

    def abort(self) -> None:
        """Drop the temporary file; nothing appears at ``path``."""
        if not self._closed:
            self._closed = True
            try:
                self._ctx.__exit__(RuntimeError, RuntimeError("aborted"), None)
            except RuntimeError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


# ---------------------------------------------------------------------- LIGGGHTS / LAMMPS dumps
_AXES = {"x": 0, "y": 1, "z": 2}


def read_liggghts_dump(paths, samples_per_revolution: int, *, rpm: float | None = None,
                       time_step: float | None = None, axis: str = "z",
                       center=(0.0, 0.0), scene=None) -> Trajectory:
    """Read LIGGGHTS/LAMMPS ``dump custom`` text files into a Trajectory.

    Parameters
    ----------
    paths : path-like or sequence of path-likes
        One file with many frames, or one file per frame (e.g. ``dump.*``; ordered by timestep).
        Columns must include ``id`` and ``x y z`` (or ``xs ys zs`` are refused: unscale first);
        ``radius`` and the velocities ``vx vy vz`` are read when present.
    samples_per_revolution : int
        Frames per drum revolution in the dump.
    rpm : float, optional
        Drum speed, for the drum angle and the rpm column.
    time_step : float, optional
        DEM time step of the run, turning dumped timesteps into seconds.
    axis : {"x", "y", "z"}
        The drum axis in the dump. The two other coordinates, in cyclic order, become the
        cross-section (x, y) of drumctl's frame; the axis becomes z.
    center : (float, float)
        Position of the drum axis in those cross-section coordinates.
    scene : Scene, optional
        The drum the dump simulates, carried by the trajectory (regime labels need it).

    Notes
    -----
    Particles are matched across frames by ``id``; every frame must hold the same ids.
    """
    if axis not in _AXES:
        raise ValidationError(f"axis = {axis!r}; use 'x', 'y' or 'z'")
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValidationError("paths is empty; give at least one dump file")
    frames = []
    for p in paths:
        if not p.exists():
            raise StoreError(f"{p}: no such dump file")
        frames.extend(_parse_dump(p))
    if not frames:
        raise StoreError(f"{paths[0]}: no 'ITEM: TIMESTEP' frames found")
    frames.sort(key=lambda f: f[0])
    ids0 = frames[0][1]
    a = _AXES[axis]
    order = [(a + 1) % 3, (a + 2) % 3, a]
    positions = np.empty((len(frames), ids0.size, 3))
    velocities = None if frames[0][4] is None else np.empty_like(positions)
    radii = None
    for k, (step, ids, xyz, rad, vel) in enumerate(frames):
        if ids.size != ids0.size or not np.array_equal(ids, ids0):
            missing = np.setdiff1d(ids0, ids)
            extra = np.setdiff1d(ids, ids0)
            raise StoreError(f"dump frame at timestep {step} holds other particles than the "
                             f"first frame ({missing.size} missing, {extra.size} new): particles "
                             "must persist across frames")
        positions[k] = xyz[:, order]
        if velocities is not None:
            if vel is None:
                raise StoreError(f"dump frame at timestep {step} has no velocities but the "
                                 "first frame has: dump the same columns in every frame")
            velocities[k] = vel[:, order]
        if rad is not None and radii is None:
            radii = rad
    positions[:, :, 0] -= center[0]
    positions[:, :, 1] -= center[1]
    steps = np.array([f[0] for f in frames], dtype=float)
    times = steps * time_step if time_step is not None else None
    angle = None
    if rpm is not None and times is not None:
        angle = rpm_to_rad_s(rpm) * (times - times[0])
    return Trajectory.from_arrays(positions, samples_per_revolution, times=times, rpm=rpm,
                                  radii=radii, drum_angle=angle, velocities=velocities,
                                  scene=scene, meta={"source": "liggghts_dump"})


def _parse_dump(path: Path):
    """Yield (timestep, ids sorted, xyz sorted by id, radius or None, velocity or None) per
    frame."""
    with open(path, encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    i, n_lines, out = 0, len(lines), []
    while i < n_lines:
        if not lines[i].startswith("ITEM: TIMESTEP"):
            i += 1
            continue
        try:
            step = int(lines[i + 1].split()[0])
            if not lines[i + 2].startswith("ITEM: NUMBER OF ATOMS"):
                raise ValueError("expected 'ITEM: NUMBER OF ATOMS'")
            n = int(lines[i + 3].split()[0])
            j = i + 4
            while not lines[j].startswith("ITEM: ATOMS"):
                j += 1
            cols = lines[j].split()[2:]
            body = lines[j + 1:j + 1 + n]
            if len(body) < n:
                raise ValueError(f"frame announces {n} atoms but holds {len(body)} (truncated)")
        except (IndexError, ValueError) as exc:
            raise StoreError(f"{path}: malformed dump frame near line {i + 1}: {exc}") from None
        for need in ("id", "x", "y", "z"):
            if need not in cols:
                hint = " (scaled coordinates: dump x y z instead)" if "xs" in cols else ""
                raise StoreError(f"{path}: dump columns {cols} lack {need!r}{hint}")
        try:
            data = np.loadtxt(body, ndmin=2) if n else np.empty((0, len(cols)))
        except ValueError as exc:
            raise StoreError(f"{path}: frame at timestep {step}: unreadable atom line ({exc})"
                             ) from None
        if data.shape[1] != len(cols):
            raise StoreError(f"{path}: frame at timestep {step} has {data.shape[1]} columns, "
                             f"header names {len(cols)}")
        ids = data[:, cols.index("id")].astype(np.int64)
        srt = np.argsort(ids, kind="stable")
        xyz = data[srt][:, [cols.index(c) for c in ("x", "y", "z")]]
        rad = data[srt, cols.index("radius")] if "radius" in cols else None
        vel = (data[srt][:, [cols.index(c) for c in ("vx", "vy", "vz")]]
               if all(c in cols for c in ("vx", "vy", "vz")) else None)
        out.append((step, ids[srt], xyz, rad, vel))
        i = j + 1 + n
    return out

