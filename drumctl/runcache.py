"""DEM runs for studies: timed, and cached by their content.

A study runs the DEM many times and is re-run while it is being written; :class:`RunCache`
keeps every run as a trajectory file and gives it back when the same run is asked for again.
The same run means the same *content*: the cache key hashes the scene (its TOML), the starting
bed (every array of it), the run options and the DEM's source files
(:data:`drumctl.dem.SOURCE_HASH`). Changing the number of revolutions, the seed of the bed, a
schedule or the DEM itself therefore runs afresh, never silently reuses an old run. A label
only names the file.

Costs are those of the run that made the file: CPU seconds of this process (the kernels run on
one thread, and on a shared machine wall time mostly measures the other jobs) and wall seconds.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drumctl import dem
from drumctl.errors import StoreError, ValidationError
from drumctl.store import atomic_write_text
from drumctl.trajectory import Trajectory

_NOT_OPTIONS = ("bed", "output", "progress", "return_bed")
"""Arguments of :func:`drumctl.dem.run` that are not run options (the cache sets them)."""


@dataclass(frozen=True)
class RunCost:
    """What a DEM run cost.

    Attributes
    ----------
    cpu_seconds : float
        CPU time of the process that ran it.
    wall_seconds : float
    revolutions : int
        Revolutions simulated (warm-up and learning alike).
    """

    cpu_seconds: float
    wall_seconds: float
    revolutions: int

    @property
    def cpu_per_rev(self) -> float:
        """CPU seconds per simulated revolution."""
        return self.cpu_seconds / max(self.revolutions, 1)

    @property
    def wall_per_rev(self) -> float:
        """Wall seconds per simulated revolution."""
        return self.wall_seconds / max(self.revolutions, 1)


def timed_settle(scene):
    """Settle a bed (:func:`drumctl.dem.settle`); returns it and the CPU seconds it took.

    Parameters
    ----------
    scene : Scene
        The drum.
    """
    t0 = time.process_time()
    bed = dem.settle(scene, progress=False)
    return bed, time.process_time() - t0


def timed_run(scene, bed=None, **options):
    """Run the DEM (:func:`drumctl.dem.run`, no progress bar); returns ``(Trajectory, RunCost)``.

    Parameters
    ----------
    scene : Scene
        The drum.
    bed : Bed, optional
        The starting bed (default: a settled one).
    **options
        Run options of :func:`drumctl.dem.run` (``rpm``, ``schedule``, ``revolutions``,
        ``warmup_revolutions``, ``velocities``, ``output``, ...).
    """
    c0, t0 = time.process_time(), time.perf_counter()
    traj = dem.run(scene, bed=bed, progress=False, **options)
    revolutions = traj.n_revolutions + _warmup(scene, options)
    return traj, RunCost(time.process_time() - c0, time.perf_counter() - t0,
                         int(round(revolutions)))


def _warmup(scene, options) -> int:
    w = options.get("warmup_revolutions")
    return scene.run.warmup_revolutions if w is None else int(w)


def run_key(scene, bed, options: dict) -> str:
    """The content hash of a DEM run (see the module docstring).

    Parameters
    ----------
    scene : Scene
        The drum.
    bed : Bed or None
        The starting bed.
    options : dict
        Run options of :func:`drumctl.dem.run`.
    """
    bad = sorted(set(options) & set(_NOT_OPTIONS))
    if bad:
        raise ValidationError(f"options {bad} are not run options: the cache sets them")
    h = hashlib.sha256()
    h.update(dem.SOURCE_HASH.encode())
    h.update(scene.to_toml().encode())
    h.update(json.dumps({k: _plain(v) for k, v in sorted(options.items())}).encode())
    h.update(b"no bed" if bed is None else _bed_digest(bed))
    return h.hexdigest()[:20]


def _plain(value):
    if isinstance(value, np.ndarray):
        return {"dtype": str(value.dtype), "shape": value.shape, "data": value.tolist()}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _bed_digest(bed) -> bytes:
    # meta says how the bed was made (wall times included), not what it is.
    h = hashlib.sha256()
    for f in dataclasses.fields(bed):
        value = getattr(bed, f.name)
        if f.name == "meta":
            continue
        h.update(f.name.encode())
        if isinstance(value, np.ndarray):
            h.update(str(value.dtype).encode() + str(value.shape).encode())
            h.update(np.ascontiguousarray(value).tobytes())
        elif f.name == "scene":
            h.update(b"" if value is None else value.to_toml().encode())
        else:
            h.update(repr(value).encode())
    return h.digest()


class RunCache:
    """DEM runs kept as trajectory files in ``directory``, found again by their content.

    Parameters
    ----------
    directory : path-like
        The cache folder (created). Delete a file (or the folder) to run it again.
    **defaults
        Run options of every run (``warmup_revolutions=0``, say); a run's own options win.
    """

    def __init__(self, directory, **defaults):
        self.directory = Path(directory)
        self.defaults = defaults

    def run(self, scene, bed=None, *, label: str = "run", **options):
        """The trajectory of a run and its cost, computed now or read from the cache.

        Parameters
        ----------
        scene : Scene
            The drum.
        bed : Bed, optional
            The starting bed (default: a settled one, settled anew).
        label : str
            Names the file (not part of the key).
        **options
            Run options of :func:`drumctl.dem.run`, over the cache's defaults.

        Returns
        -------
        (Trajectory, RunCost)
        """
        options = {**self.defaults, **options}
        key = run_key(scene, bed, options)
        stem = self.directory / f"{label}-{key}"
        found = self._read(key)
        if found is not None:
            return found
        self.directory.mkdir(parents=True, exist_ok=True)
        traj, cost = timed_run(scene, bed, output=stem.with_suffix(".h5"), **options)
        record = {"label": label, "key": key, "cost": dataclasses.asdict(cost),
                  "options": {k: _plain(v) for k, v in options.items()}}
        atomic_write_text(stem.with_suffix(".json"), json.dumps(record, indent=1))
        return traj, cost

    def settle(self, scene, *, label: str = "bed"):
        """A settled bed of ``scene`` (:func:`drumctl.dem.settle`), settled now or read from
        the cache.

        The key hashes the scene (its TOML) and the DEM's source files, as a run's does: another
        seed, drum or DEM settles anew.

        Parameters
        ----------
        scene : Scene
            The drum.
        label : str
            Names the file (not part of the key).

        Returns
        -------
        Bed
        """
        h = hashlib.sha256()
        h.update(dem.SOURCE_HASH.encode())
        h.update(scene.to_toml().encode())
        h.update(b"settled bed")
        key = h.hexdigest()[:20]
        for path in sorted(self.directory.glob(f"*-{key}.bed.h5")):
            try:
                return dem.Bed.read(path)
            except StoreError:
                continue  # a damaged entry: settle again
        self.directory.mkdir(parents=True, exist_ok=True)
        bed = dem.settle(scene, progress=False)
        bed.write(self.directory / f"{label}-{key}.bed.h5")
        return bed

    def _read(self, key: str):
        for meta in sorted(self.directory.glob(f"*-{key}.json")):
            path = meta.with_suffix(".h5")
            try:
                record = json.loads(meta.read_text())
                return Trajectory.read(path), RunCost(**record["cost"])
            except (OSError, StoreError, KeyError, TypeError, json.JSONDecodeError):
                continue  # a damaged entry: run it again
        return None
