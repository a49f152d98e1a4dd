"""The particle bed on screen: a trajectory's cross-section as one frame or as an animation.

Particles are drawn as circles to scale (their radius in the drum's metres), seen along the drum
axis from +z, nearer particles on top, over the faint cell grid and the drum wall; a tick on the
wall turns with the drum. Three colourings:

* ``"speed"``: the particle speed ``|v|`` (needs a run that stored velocities), on a scale up to the
  drum wall speed;
* ``"tag"``: a set of particles tagged at the first frame (a half of the bed about its centre of
  mass, or the particles in given cells) against the rest, to watch them mix;
* ``"cell"``: the cell each particle is in at that frame.

:func:`movie` writes a GIF (Pillow, which matplotlib depends on) or an MP4 (only where ffmpeg
is installed); :func:`drumctl.plots.bed` draws one frame on an Axes. matplotlib is imported only
when they are called.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drumctl.errors import ValidationError
from drumctl.store import atomic_path
from drumctl.units import rpm_to_rad_s

COLOURINGS = ("speed", "tag", "cell")
"""What the particles can be coloured by."""

TAG_REGIONS = ("left-half", "right-half", "top", "bottom")
"""Named tagged sets: halves of the bed about its centre of mass at the first frame."""

FORMATS = {".gif": "pillow", ".mp4": "ffmpeg"}
"""Movie file suffixes and the matplotlib writer each needs."""

_TAGGED, _UNTAGGED = "#d62728", "#c7c7c7"


def default_colouring(traj) -> str:
    """``"speed"`` when the trajectory stores velocities, else ``"cell"``.

    Parameters
    ----------
    traj : Trajectory
        The run.
    """
    return "speed" if traj.velocities is not None else "cell"


def tagged_particles(traj, tag, sample: int = 0, grid=None) -> np.ndarray:
    """Boolean mask of the particles tagged at ``sample``.

    Parameters
    ----------
    traj : Trajectory
    tag : str or sequence of int
        A name from :data:`TAG_REGIONS` (the half of the bed left of / right of / above / below
        the centre of mass of the particles at ``sample``), or cell indices of ``grid`` (the
        particles in those cells at ``sample``).
    sample : int
        The sample at which the set is tagged.
    grid : CellGrid, optional
        Needed for cell indices (default: the paper's cells over the trajectory's drum).

    Raises
    ------
    ValidationError
        For an unknown name, an index outside the grid, or a set that holds no particle.
    """
    xy = traj.cross_section[sample]
    if isinstance(tag, str):
        if tag not in TAG_REGIONS:
            raise ValidationError(f"tag = {tag!r} is not known: use one of "
                                  f"{', '.join(TAG_REGIONS)} or a list of cell indices")
        cx, cy = xy.mean(axis=0)
        mask = {"left-half": xy[:, 0] < cx, "right-half": xy[:, 0] >= cx,
                "top": xy[:, 1] >= cy, "bottom": xy[:, 1] < cy}[tag]
    else:
        from drumctl.cells import CellGrid

        grid = CellGrid.for_trajectory(traj) if grid is None else grid
        cells = np.asarray(tag)
        if cells.ndim != 1 or cells.size == 0 or cells.dtype.kind not in "iu":
            raise ValidationError(f"tag = {tag!r}: a region name or a non-empty list of cell "
                                  "indices is required")
        if cells.min() < 0 or cells.max() >= grid.n_cells:
            raise ValidationError(f"tag = {tag!r}: cell indices must lie in "
                                  f"[0, {grid.n_cells - 1}]")
        mask = np.isin(grid.assign(xy, drop_outside=True), cells)
    if not mask.any():
        raise ValidationError(f"tag = {tag!r} holds no particle at sample {sample}")
    return mask


def wall_speed(traj, grid) -> float:
    """Speed of the drum wall at the fastest rpm of the trajectory, m/s.

    Parameters
    ----------
    traj : Trajectory
        The run.
    grid : CellGrid
        Its cells (their radius is the drum's).
    """
    return grid.radius * rpm_to_rad_s(float(np.abs(traj.rpm).max(initial=0.0)))


class BedView:
    """The artists of one cross-section frame, redrawn in place for each sample.

    Parameters
    ----------
    traj : Trajectory
    ax : matplotlib Axes
    colour : {"speed", "tag", "cell"}, optional
        Default: :func:`default_colouring`.
    grid : CellGrid, optional
        Drawn faintly and used for ``"cell"`` colouring (default: the paper's 88 cells over the
        trajectory's drum).
    tag : str or sequence of int
        The tagged set for ``"tag"`` (see :func:`tagged_particles`).
    tag_sample : int
        The sample at which it is tagged.
    vmax : float, optional
        Top of the speed scale, m/s (default: :func:`wall_speed`, else the fastest particle).

    Raises
    ------
    ValidationError
        For an unknown colouring, or ``"speed"`` on a trajectory without velocities (the message
        says how to record them).
    """

    def __init__(self, traj, ax, *, colour: str | None = None, grid=None,
                 tag="left-half", tag_sample: int = 0, vmax: float | None = None):
        from matplotlib.collections import EllipseCollection, PolyCollection
        from matplotlib.patches import Circle

        from drumctl.cells import CellGrid

        colour = default_colouring(traj) if colour is None else colour
        if colour not in COLOURINGS:
            raise ValidationError(f"colour = {colour!r} is not known: use one of "
                                  f"{', '.join(COLOURINGS)}")
        if colour == "speed":
            traj.require("velocities", "colouring the bed by speed")
        self.traj, self.ax, self.colour = traj, ax, colour
        self.grid = CellGrid.for_trajectory(traj) if grid is None else grid
        if colour == "tag":
            self.tagged = tagged_particles(traj, tag, tag_sample, self.grid)
        R = self.grid.radius
        ax.add_collection(PolyCollection(self.grid.outlines, facecolors="none",
                                         edgecolors="0.82", linewidths=0.4, zorder=0))
        ax.add_patch(Circle((0, 0), R, fill=False, edgecolor="k", linewidth=1.2, zorder=3))
        (self._tick,) = ax.plot([], [], color="k", linewidth=2.5, zorder=3)
        d = 2.0 * traj.radii
        self.particles = EllipseCollection(d, d, np.zeros_like(d), units="xy",
                                           offsets=np.zeros((traj.n_particles, 2)),
                                           offset_transform=ax.transData,
                                           edgecolors="0.25", linewidths=0.2, zorder=2)
        if vmax is not None and not (math.isfinite(vmax) and vmax > 0):
            raise ValidationError(f"vmax = {vmax!r}; a positive speed in m/s is required")
        if colour == "speed":
            if vmax is None:
                vmax = wall_speed(traj, self.grid) or float(
                    np.linalg.norm(traj.velocities, axis=2).max(initial=0.0)) or 1.0
            self.particles.set_cmap("viridis")
            self.particles.set_clim(0.0, vmax)
        ax.add_collection(self.particles)
        ax.set_xlim(-1.04 * R, 1.04 * R)
        ax.set_ylim(-1.04 * R, 1.04 * R)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])

    def decorate(self, colorbar: bool = True, legend: bool = True) -> None:
        """Add the colour bar (speed) or the legend (tag) of the colouring.

        Parameters
        ----------
        colorbar : bool
            The speed colour bar.
        legend : bool
            The tag legend.
        """
        from matplotlib.patches import Patch

        if self.colour == "speed" and colorbar:
            self.ax.figure.colorbar(self.particles, ax=self.ax, extend="max", shrink=0.8,
                                    label="speed (m/s)")
        elif self.colour == "tag" and legend:
            n = int(self.tagged.sum())
            self.ax.legend(handles=[Patch(color=_TAGGED, label=f"tagged ({n})"),
                                    Patch(color=_UNTAGGED, label="others")],
                           fontsize=6, loc="upper right", framealpha=0.8)

    def show(self, k: int, title: str | None = None) -> None:
        """Draw sample ``k``.

        Parameters
        ----------
        k : int
            The sample.
        title : str, optional
            Replaces the default title (time, drum angle, rpm).
        """
        traj = self.traj
        pos = traj.positions[k]
        # seen from +z: the particle nearest the viewer is drawn last
        order = np.argsort(pos[:, 2], kind="stable")
        d = 2.0 * traj.radii[order]
        self.particles.set_offsets(pos[order, :2])
        self.particles.set_widths(d)
        self.particles.set_heights(d)
        if self.colour == "speed":
            self.particles.set_array(np.linalg.norm(traj.velocities[k][order], axis=1))
        elif self.colour == "tag":
            self.particles.set_facecolor(np.where(self.tagged[order], _TAGGED, _UNTAGGED))
        else:
            cell = self.grid.assign(pos[order, :2], drop_outside=True)
            self.particles.set_facecolor(_cell_colours(cell))
        # the tick marks the point of the wall that was at the bottom at angle 0
        a = traj.drum_angle[k] - 0.5 * math.pi
        R = self.grid.radius
        self._tick.set_data([0.9 * R * math.cos(a), R * math.cos(a)],
                            [0.9 * R * math.sin(a), R * math.sin(a)])
        self.ax.set_title(frame_title(traj, k) if title is None else title, fontsize=8)


def frame_title(traj, k: int) -> str:
    """Time, drum angle (with revolutions turned) and rpm of sample ``k``.

    Parameters
    ----------
    traj : Trajectory
        The run.
    k : int
        The sample.
    """
    angle = float(traj.drum_angle[k])
    return (f"t = {traj.times[k]:.3f} s   drum {math.degrees(angle) % 360:3.0f}\N{DEGREE SIGN} "
            f"({angle / (2 * math.pi):.2f} rev)   {traj.rpm[k]:g} rpm")


def _cell_colours(cell) -> np.ndarray:
    import matplotlib

    table = matplotlib.colormaps["tab20"].colors
    rgb = np.array(table)[np.asarray(cell) % len(table)]
    rgb[np.asarray(cell) < 0] = 0.5  # outside every cell
    return rgb


@dataclass(frozen=True)
class Movie:
    """What :func:`movie` wrote.

    Attributes
    ----------
    path : Path
        The file.
    frames : int
        Its frame count.
    colour : str
        The colouring used.
    samples : ndarray of int
        The samples shown, one per frame.
    """

    path: Path
    frames: int
    colour: str
    samples: np.ndarray

    def __repr__(self) -> str:
        return f"Movie({self.path}, {self.frames} frames, coloured by {self.colour})"


def movie(traj, path, *, samples: slice = slice(None), colour: str | None = None, grid=None,
          tag="left-half", fps: float = 10.0, dpi: float = 80, size: float = 4.0,
          vmax: float | None = None, progress: bool = False) -> Movie:
    """Animate the cross-section of a trajectory into a GIF or MP4, one frame per sample.

    Parameters
    ----------
    traj : Trajectory
    path : path-like
        ``.gif`` (Pillow) or ``.mp4`` (needs ffmpeg on the PATH); written atomically.
    samples : slice
        Which samples become frames.
    colour, grid, tag, vmax
        As for :class:`BedView`; a tag is taken at the first frame.
    fps : float
        Frames per second.
    dpi, size : float
        Resolution and figure width (inches) of a frame.
    progress : bool
        A progress bar over the frames.

    Returns
    -------
    Movie

    Raises
    ------
    ValidationError
        For an unknown suffix, ``.mp4`` without ffmpeg, a selection of no samples, a bad
        ``fps``, ``dpi`` or ``size``, and the errors of :class:`BedView`.
    """
    from matplotlib import animation
    from matplotlib.figure import Figure
    from tqdm.auto import tqdm

    path = Path(path)
    writer = _writer_for(path)
    for name, value in (("fps", fps), ("dpi", dpi), ("size", size)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValidationError(f"{name} = {value!r}; a positive number is required")
    index = traj.sample_indices(samples)
    colour = default_colouring(traj) if colour is None else colour
    # a bare Figure (no pyplot): nothing is left open and no GUI backend is touched; a speed
    # colour bar takes width
    fig = Figure(figsize=(size, size * (0.8 if colour == "speed" else 0.9)), dpi=dpi)
    ax = fig.add_subplot()
    view = BedView(traj, ax, colour=colour, grid=grid, tag=tag, tag_sample=int(index[0]),
                   vmax=vmax)
    view.decorate()
    view.show(int(index[0]))
    fig.tight_layout()
    anim = animation.FuncAnimation(fig, lambda j: view.show(int(index[j])), frames=index.size,
                                   init_func=lambda: None, repeat=False, cache_frame_data=False)
    with tqdm(total=index.size, desc="movie", unit="frame", disable=not progress) as bar, \
            atomic_path(path) as tmp:
        anim.save(tmp, writer=animation.writers[writer](fps=fps), dpi=dpi,
                  progress_callback=lambda i, n: bar.update(1))
    return Movie(path, int(index.size), view.colour, index)


def _writer_for(path: Path) -> str:
    from matplotlib import animation

    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValidationError(f"path (CLI: -o) = {str(path)!r}: a movie is written as "
                              f"{' or '.join(FORMATS)}, chosen by the suffix")
    writer = FORMATS[suffix]
    if not animation.writers.is_available(writer):
        raise ValidationError(f"path (CLI: -o) = {str(path)!r}: an MP4 needs ffmpeg, which "
                              "matplotlib does not find here; install it (e.g. apt-get install "
                              "ffmpeg) or write a .gif")
    return writer
