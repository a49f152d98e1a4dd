"""The DEM's checkpoint: a :class:`Bed` holds a complete state, enough to continue a run exactly
where it stopped, and its file (HDF5, kind ``"bed"``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drumctl.errors import StoreError, ValidationError
from drumctl.scene import read_scene
from drumctl.store import atomic_h5, open_h5, read_meta

BED_KIND = "bed"
"""The ``drumctl_kind`` of a bed file."""


@dataclass(eq=False)
class Bed:
    """A complete DEM state: enough to continue a run exactly where it stopped.

    Attributes
    ----------
    contact_history : ndarray, shape (K, 3)
        The tangential springs of ``contact_pairs``, m.
    positions, velocities, spins, forces, torques : ndarray, shape (N, 3)
        Centres (m), velocities (m/s), angular velocities (rad/s), and the contact forces and
        torques last evaluated at these positions (needed by the first half-kick).
    radii, masses : ndarray, shape (N,)
    time : float
        Simulated time, s.
    drum_angle : float
        Cumulative drum angle, rad.
    rpm : float
        Drum speed at ``time``.
    angle_origin : float
        Drum angle of the sample grid this bed continues: a run from it samples at
        ``angle_origin + 2 pi (turns + k + s / samples_per_revolution)``. The final bed of
        :func:`run` keeps the grid of the run (so a run split at a revolution boundary computes
        exactly what the whole run computes); any other bed starts a grid at its own angle.
    turns : int
        Whole revolutions of that grid already run.
    contact_pairs : ndarray, shape (K, 2), int
        Particle pairs ``i < j`` in contact, and ``contact_history`` (K, 3) their tangential
        springs, m.
    wall_history : ndarray, shape (3, N, 3)
        Tangential springs against the cylinder, the end wall z = 0 and the end wall z = L.
    list_positions : ndarray, shape (N, 3), or None
        Centres at the last build of the neighbour list. A run from the bed builds its list
        there, so that it sums the contact forces in the order the interrupted run did (which
        particle of a pair holds it, and the order of a row, follow the cell order at the
        build) and rebuilds when it would have;
        None: the list is built at ``positions``.
    storage_order : ndarray, shape (N,), int, or None
        The order the simulation kept the particles in (it re-sorts them into cell order now
        and then, for memory locality): ``storage_order[s]`` is the particle in slot ``s``.
        A run from the bed starts in that order, so that it computes what the interrupted run
        did. None: the particles' own order. All arrays of the bed are in particle order.
    steps_since_sort : int
        Steps run since that order was last sorted.
    scene : Scene or None
    meta : dict
        Scalars (e.g. how the bed was settled).
    """

    positions: np.ndarray
    velocities: np.ndarray
    spins: np.ndarray
    forces: np.ndarray
    torques: np.ndarray
    radii: np.ndarray
    masses: np.ndarray
    time: float = 0.0
    drum_angle: float = 0.0
    rpm: float = 0.0
    contact_pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    contact_history: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    wall_history: np.ndarray | None = None
    scene: object | None = None
    meta: dict = field(default_factory=dict)
    angle_origin: float | None = None
    turns: int = 0
    list_positions: np.ndarray | None = None
    storage_order: np.ndarray | None = None
    steps_since_sort: int = 0

    _VECTORS = ("positions", "velocities", "spins", "forces", "torques")

    def __post_init__(self):
        pos = np.asarray(self.positions, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValidationError(f"Bed.positions has shape {pos.shape}; (N, 3) is required")
        n = pos.shape[0]
        for name in self._VECTORS:
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (n, 3):
                raise ValidationError(f"Bed.{name} has shape {arr.shape}; ({n}, 3) is required")
            setattr(self, name, arr)
        for name in ("radii", "masses"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (n,):
                raise ValidationError(f"Bed.{name} has shape {arr.shape}; ({n},) is required")
            setattr(self, name, arr)
        self.contact_pairs = np.asarray(self.contact_pairs, dtype=np.int64).reshape(-1, 2)
        self.contact_history = np.asarray(self.contact_history, dtype=float).reshape(-1, 3)
        if self.contact_history.shape[0] != self.contact_pairs.shape[0]:
            raise ValidationError("Bed.contact_history must have one row per contact pair")
        if self.angle_origin is None:
            self.angle_origin = float(self.drum_angle)
        self.turns = int(self.turns)
        if self.wall_history is None:
            self.wall_history = np.zeros((3, n, 3))
        self.wall_history = np.asarray(self.wall_history, dtype=float)
        if self.wall_history.shape != (3, n, 3):
            raise ValidationError(f"Bed.wall_history has shape {self.wall_history.shape}; "
                                  f"(3, {n}, 3) is required")
        if self.storage_order is not None:
            order = np.asarray(self.storage_order, dtype=np.int64)
            if order.shape != (n,) or not np.array_equal(np.sort(order), np.arange(n)):
                raise ValidationError(f"Bed.storage_order must be a permutation of 0..{n - 1}")
            self.storage_order = order
        self.steps_since_sort = int(self.steps_since_sort)
        if self.list_positions is not None:
            self.list_positions = np.asarray(self.list_positions, dtype=float)
            if self.list_positions.shape != (n, 3):
                raise ValidationError(f"Bed.list_positions has shape "
                                      f"{self.list_positions.shape}; ({n}, 3) is required")

    @property
    def n_particles(self) -> int:
        return self.positions.shape[0]

    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy, J."""
        m = self.masses
        inertia = 0.4 * m * self.radii**2
        return 0.5 * float(np.sum(m * np.sum(self.velocities**2, axis=1))
                           + np.sum(inertia * np.sum(self.spins**2, axis=1)))

    def write(self, path: str | Path) -> Path:
        """Write the bed to HDF5 (kind ``"bed"``), atomically, with its scene.

        Parameters
        ----------
        path : path-like
            The file.
        """
        with atomic_h5(path, BED_KIND, scene=self.scene) as fh:
            for name in self._VECTORS + ("radii", "masses", "contact_pairs", "contact_history",
                                         "wall_history"):
                fh.create_dataset(name, data=getattr(self, name))
            for name in ("list_positions", "storage_order"):
                if getattr(self, name) is not None:
                    fh.create_dataset(name, data=getattr(self, name))
            fh.attrs["steps_since_sort"] = int(self.steps_since_sort)
            for name in ("time", "drum_angle", "rpm", "angle_origin"):
                fh.attrs[name] = float(getattr(self, name))
            fh.attrs["turns"] = int(self.turns)
            for key, value in self.meta.items():
                fh.attrs[f"meta_{key}"] = value
        return Path(path)

    @classmethod
    def read(cls, path: str | Path) -> Bed:
        """Read a bed written by :meth:`write`.

        Parameters
        ----------
        path : path-like
            A file of kind ``"bed"``.
        """
        with open_h5(path, BED_KIND) as fh:
            try:
                data = {name: fh[name][()] for name in cls._VECTORS + (
                    "radii", "masses", "contact_pairs", "contact_history", "wall_history")}
                scalars = {name: float(fh.attrs[name]) for name in ("time", "drum_angle", "rpm")}
                for name in ("list_positions", "storage_order"):
                    if name in fh:
                        data[name] = fh[name][()]
                scalars["steps_since_sort"] = int(fh.attrs.get("steps_since_sort", 0))
                # beds written before the sample grid was kept start a grid at their angle
                if "angle_origin" in fh.attrs:
                    scalars["angle_origin"] = float(fh.attrs["angle_origin"])
                    scalars["turns"] = int(fh.attrs["turns"])
            except KeyError as exc:
                raise StoreError(f"{path}: damaged bed file, missing {exc}") from None
            meta = read_meta(fh)
            scene = read_scene(fh)
        return cls(**data, **scalars, scene=scene, meta=meta)
