"""Cells: divide the drum cross-section into the states of the Markov chain.

The cross-section is the (x, y) plane of drumctl's frame (drum axis = z through the origin). A
:class:`CellGrid` maps particle positions to cell indices. Three layouts exist:

* ``CellGrid.paper(D)`` / ``CellGrid.square(D, nx, ny)`` -- a square grid over the drum's bounding
  square keeping every cell whose interior meets the drum disc (10 x 10 gives the paper's 88 cells);
* ``CellGrid.polar(D, rings, sectors)`` -- equal-width rings cut into equal-angle sectors;
* ``CellGrid.from_polygons(D, polygons)`` -- any cells given as polygons.

Cell numbering of square grids: row by row from the bottom (lowest y) to the top, left to right
(increasing x) within a row, counting only kept cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from drumctl.errors import StoreError, ValidationError, check_integer, check_positive
from drumctl.store import attr_text

KINDS = ("square", "polar", "polygons")

# Points this far (relative to the drum radius) beyond the wall still count as inside: rounding
# in a DEM's wall contact must not make a particle centre "escape".
_WALL_TOLERANCE = 1e-9

# Vertices used to draw one full circle of the drum wall in outlines.
_CIRCLE_VERTICES = 720


@dataclass(frozen=True)
class CellGrid:
    """A division of the drum cross-section into cells.

    Build one with :meth:`paper`, :meth:`square`, :meth:`polar` or :meth:`from_polygons`; two grids
    compare equal when they describe the same cells.

    Attributes
    ----------
    kind : {"square", "polar", "polygons"}
    diameter : float
        Drum diameter, m.
    shape : tuple of int
        ``(nx, ny)`` for square grids, ``(rings, sectors)`` for polar grids, ``()`` otherwise.
    polygons : tuple
        Only for ``kind="polygons"``: one tuple of (x, y) vertex pairs per cell.
    name : str
        Short label (e.g. ``"paper"``).
    """

    kind: str
    diameter: float
    shape: tuple = ()
    polygons: tuple = ()
    name: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValidationError(f"kind = {self.kind!r} is not allowed: use one of "
                                  f"{', '.join(map(repr, KINDS))}")
        object.__setattr__(self, "diameter", check_positive("diameter", self.diameter,
                                                            exc=ValidationError))
        shape = tuple(int(s) for s in self.shape)
        object.__setattr__(self, "shape", shape)
        if self.kind in ("square", "polar") and len(shape) != 2:
            raise ValidationError(f"shape = {self.shape!r}; a {self.kind} grid needs two counts")
        for i, count in enumerate(shape):
            check_integer(f"shape[{i}]", count, 1)  # a zero count would divide by zero below
        if self.kind == "polygons" and not self.polygons:
            raise ValidationError("polygons is empty; a polygon grid needs at least one cell")
        if self.n_cells < 1:
            raise ValidationError(f"the {self.kind} grid {shape} keeps no cell inside the drum")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_spec(cls, spec: str, diameter: float) -> CellGrid:
        """A grid from its short name, as the command line takes it.

        ``paper`` (the paper's 88 cells), ``square:NX`` or ``square:NXxNY``, and
        ``polar:RINGSxSECTORS``.

        Parameters
        ----------
        spec : str
            The name (case-insensitive).
        diameter : float
            Drum diameter, m.
        """
        import re

        s = str(spec).strip().lower()
        if s == "paper":
            return cls.paper(diameter)
        m = re.fullmatch(r"square:(\d+)(?:x(\d+))?", s)
        if m:
            return cls.square(diameter, int(m.group(1)), int(m.group(2) or m.group(1)))
        m = re.fullmatch(r"polar:(\d+)x(\d+)", s)
        if m:
            return cls.polar(diameter, int(m.group(1)), int(m.group(2)))
        raise ValidationError(f"grid = {spec!r} is not understood: use paper, square:NX, "
                              "square:NXxNY or polar:RINGSxSECTORS")

    @classmethod
    def for_trajectory(cls, traj, spec: str = "paper", diameter: float | None = None,
                       ) -> CellGrid:
        """The grid ``spec`` (see :meth:`from_spec`) over the drum of a trajectory.

        Parameters
        ----------
        traj : Trajectory
            The run.
        spec : str
            The grid's name.
        diameter : float, optional
            Drum diameter, m (default: that of the trajectory's scene).

        Raises
        ------
        ValidationError
            If neither is known.
        """
        if diameter is None:
            if traj.scene is None:
                raise ValidationError("the trajectory carries no scene, so the drum diameter "
                                      "of its cell grid is unknown: pass diameter (CLI: "
                                      "--diameter)")
            diameter = traj.scene.drum.diameter
        return cls.from_spec(spec, diameter)

    @classmethod
    def paper(cls, diameter: float) -> CellGrid:
        """The paper's 88 cells: a 10 x 10 square grid keeping cells that meet the drum disc.

        Parameters
        ----------
        diameter : float
            Drum diameter, m.
        """
        return cls.square(diameter, 10, 10, name="paper")

    @classmethod
    def square(cls, diameter: float, nx: int, ny: int | None = None, *,
               name: str = "") -> CellGrid:
        """An ``nx`` x ``ny`` square grid over the drum's bounding square.

        Cells whose interior meets the drum disc are kept (a cell touching the wall only at a
        corner is dropped).

        Parameters
        ----------
        diameter : float
            Drum diameter, m.
        nx, ny : int
            Cells along x and y (``ny`` defaults to ``nx``).
        name : str
            A label (default ``squareNXxNY``).
        """
        nx = check_integer("nx", nx, 1)
        ny = nx if ny is None else check_integer("ny", ny, 1)
        return cls("square", diameter, (nx, ny), name=name or f"square{nx}x{ny}")

    @classmethod
    def polar(cls, diameter: float, rings: int, sectors: int, *, name: str = "") -> CellGrid:
        """Rings of equal width, each cut into ``sectors`` equal angles.

        Sector 0 starts at the +x axis and sectors run counter-clockwise; cell index =
        ``ring * sectors + sector`` with ring 0 at the centre.

        Parameters
        ----------
        diameter : float
            Drum diameter, m.
        rings : int
            Rings from the centre to the wall.
        sectors : int
            Sectors per ring.
        name : str
            A label (default ``polarRINGSxSECTORS``).
        """
        rings = check_integer("rings", rings, 1)
        sectors = check_integer("sectors", sectors, 1)
        return cls("polar", diameter, (rings, sectors), name=name or f"polar{rings}x{sectors}")

    @classmethod
    def from_polygons(cls, diameter: float, polygons, *, name: str = "polygons") -> CellGrid:
        """Cells given as polygons (a sequence of (k, 2) vertex arrays, k >= 3).

        A point belongs to the first polygon containing it (even-odd rule), so shared edges are
        assigned consistently. Points inside the drum that no polygon covers count as outside.

        Parameters
        ----------
        diameter : float
            Drum diameter, m.
        polygons : sequence of array_like, shape (k, 2)
            Vertices of each cell, m.
        name : str
            A label.
        """
        polys = []
        for i, poly in enumerate(polygons):
            arr = np.asarray(poly, dtype=float)
            if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
                raise ValidationError(f"polygons[{i}] has shape {arr.shape}; (k, 2) with k >= 3 "
                                      "is required")
            if not np.all(np.isfinite(arr)):
                raise ValidationError(f"polygons[{i}] holds non-finite vertices")
            polys.append(tuple((float(x), float(y)) for x, y in arr))
        return cls("polygons", diameter, (), tuple(polys), name=name)

    # ------------------------------------------------------------------ description
    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    @property
    def n_cells(self) -> int:
        return int(self._lookup_count)

    @property
    def description(self) -> str:
        if self.kind == "square":
            what = f"{self.shape[0]}x{self.shape[1]} square grid"
        elif self.kind == "polar":
            what = f"{self.shape[0]} rings x {self.shape[1]} sectors polar grid"
        else:
            what = "polygon grid"
        return f"{self.name}: {what}, {self.n_cells} cells, drum diameter {self.diameter:g} m"

    def __str__(self) -> str:
        return self.description

    # ------------------------------------------------------------------ square-grid tables
    @cached_property
    def _square_table(self) -> np.ndarray:
        """(ny, nx) int table: cell index of each grid square, -1 where dropped."""
        nx, ny = self.shape
        hx, hy = self.diameter / nx, self.diameter / ny
        table = -np.ones((ny, nx), dtype=np.int64)
        k = 0
        for j in range(ny):
            for i in range(nx):
                # nearest point of the square to the centre, in metres
                x0, x1 = -self.radius + i * hx, -self.radius + (i + 1) * hx
                y0, y1 = -self.radius + j * hy, -self.radius + (j + 1) * hy
                dx = 0.0 if x0 <= 0.0 <= x1 else min(abs(x0), abs(x1))
                dy = 0.0 if y0 <= 0.0 <= y1 else min(abs(y0), abs(y1))
                # Relative margin: a square touching the wall only at a corner (the 10 x 10
                # grid's (3, 4) h corners) is dropped however the corner coordinates round.
                if dx * dx + dy * dy < self.radius**2 * (1.0 - 1e-12):
                    table[j, i] = k
                    k += 1
        return table

    @cached_property
    def _lookup_count(self) -> int:
        if self.kind == "square":
            return int(self._square_table.max() + 1)
        if self.kind == "polar":
            return self.shape[0] * self.shape[1]
        return len(self.polygons)

    @cached_property
    def _polygon_arrays(self):
        verts = np.concatenate([np.asarray(p, dtype=float) for p in self.polygons])
        offsets = np.zeros(len(self.polygons) + 1, dtype=np.int64)
        offsets[1:] = np.cumsum([len(p) for p in self.polygons])
        bbox = np.array([[v[:, 0].min(), v[:, 0].max(), v[:, 1].min(), v[:, 1].max()]
                         for v in map(np.asarray, self.polygons)])
        return verts, offsets, bbox

    # ------------------------------------------------------------------ assignment
    def assign(self, xy, drop_outside: bool = False) -> np.ndarray:
        """Cell index of each point.

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            Cross-section coordinates, m (drum axis at the origin).
        drop_outside : bool
            If True, points outside the drum (or in no cell) get -1 instead of raising.

        Returns
        -------
        ndarray of int64, shape (...)

        Raises
        ------
        ValidationError
            If ``xy`` has the wrong shape or non-finite values, or (unless ``drop_outside``) a
            point lies outside the drum; the message says how far outside the farthest one is.
        """
        pts = np.asarray(xy, dtype=float)
        if pts.ndim < 1 or pts.shape[-1] != 2:
            raise ValidationError(f"xy has shape {pts.shape}; (..., 2) is required (x, y "
                                  "cross-section coordinates)")
        lead = pts.shape[:-1]
        flat = np.ascontiguousarray(pts.reshape(-1, 2))
        out = np.empty(flat.shape[0], dtype=np.int64)
        r_max = self.radius * (1.0 + _WALL_TOLERANCE)
        if self.kind == "square":
            nx, ny = self.shape
            _assign_square(flat, self.radius, r_max, self.diameter / nx, self.diameter / ny,
                           self._square_table, out)
        elif self.kind == "polar":
            _assign_polar(flat, self.radius, r_max, self.shape[0], self.shape[1], out)
        else:
            verts, offsets, bbox = self._polygon_arrays
            _assign_polygons(flat, r_max, verts, offsets, bbox, out)
        bad = out < 0
        if bad.any():
            if not np.all(np.isfinite(flat)):
                idx = int(np.flatnonzero(~np.isfinite(flat).all(axis=1))[0])
                raise ValidationError(f"xy holds non-finite coordinates (first at flat index "
                                      f"{idx}: {tuple(flat[idx])})")
            if self.kind == "square":
                # A point exactly on the wall at a dropped corner: give it the nearest kept cell.
                self._fix_wall_corners(flat, out, r_max)
                bad = out < 0
        if bad.any() and not drop_outside:
            r = np.hypot(flat[bad, 0], flat[bad, 1])
            worst = int(np.argmax(r))
            idx = int(np.flatnonzero(bad)[worst])
            if r[worst] > r_max:
                raise ValidationError(
                    f"{int(bad.sum())} of {flat.shape[0]} points lie outside the drum (radius "
                    f"{self.radius:g} m); the farthest, at flat index {idx} "
                    f"(x, y) = ({flat[idx, 0]:.6g}, {flat[idx, 1]:.6g}), is "
                    f"{r[worst] - self.radius:.3g} m outside. Pass drop_outside=True to mark "
                    "such points -1.")
            raise ValidationError(
                f"{int(bad.sum())} of {flat.shape[0]} points inside the drum lie in no cell of "
                f"{self.name!r} (first at flat index {idx}: ({flat[idx, 0]:.6g}, "
                f"{flat[idx, 1]:.6g})); the polygons do not cover the drum. Pass "
                "drop_outside=True to mark such points -1.")
        return out.reshape(lead)

    def _fix_wall_corners(self, flat, out, r_max):
        idx = np.flatnonzero(out < 0)
        r = np.hypot(flat[idx, 0], flat[idx, 1])
        idx = idx[r <= r_max]
        if idx.size:
            d = np.linalg.norm(flat[idx, None, :] - self.centres[None], axis=2)
            out[idx] = np.argmin(d, axis=1)

    # ------------------------------------------------------------------ geometry
    @cached_property
    def outlines(self) -> list[np.ndarray]:
        """One (k, 2) polygon per cell, clipped to the drum wall (for plots)."""
        R = self.radius
        t = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_VERTICES, endpoint=False)
        circle = np.column_stack([R * np.cos(t), R * np.sin(t)])
        out: list[np.ndarray] = []
        if self.kind == "square":
            nx, ny = self.shape
            hx, hy = self.diameter / nx, self.diameter / ny
            cells = np.argwhere(self._square_table >= 0)  # rows in cell order (j, i)
            for j, i in cells:
                x0, y0 = -R + i * hx, -R + j * hy
                out.append(_clip_box(circle, x0, x0 + hx, y0, y0 + hy))
        elif self.kind == "polar":
            rings, sectors = self.shape
            for ring in range(rings):
                r0, r1 = R * ring / rings, R * (ring + 1) / rings
                for s in range(sectors):
                    a0, a1 = 2 * np.pi * s / sectors, 2 * np.pi * (s + 1) / sectors
                    m = max(2, int(np.ceil(_CIRCLE_VERTICES * (a1 - a0) / (2 * np.pi))) + 1)
                    a = np.linspace(a0, a1, m)
                    outer = np.column_stack([r1 * np.cos(a), r1 * np.sin(a)])
                    if r0 == 0.0:
                        poly = np.vstack([[0.0, 0.0], outer]) if sectors > 1 else outer
                    else:
                        inner = np.column_stack([r0 * np.cos(a[::-1]), r0 * np.sin(a[::-1])])
                        poly = np.vstack([outer, inner])
                    out.append(poly)
        else:
            out = [np.asarray(p, dtype=float) for p in self.polygons]
        return out

    @cached_property
    def areas(self) -> np.ndarray:
        """Area of each cell inside the drum, m^2 (from :attr:`outlines`)."""
        return np.array([abs(_shoelace(p)[0]) for p in self.outlines])

    @cached_property
    def centres(self) -> np.ndarray:
        """(n_cells, 2) area centroid of each cell's part inside the drum, m."""
        cs = []
        for p in self.outlines:
            a, cx, cy = _shoelace(p)
            cs.append((cx, cy) if a != 0.0 else tuple(p.mean(axis=0)))
        return np.array(cs, dtype=float)

    # ------------------------------------------------------------------ files
    def to_h5(self, group) -> None:
        """Store the grid in an open h5py group (attributes plus polygon vertices).

        Parameters
        ----------
        group : h5py.Group
            Where the grid goes.
        """
        group.attrs["cell_grid_kind"] = self.kind
        group.attrs["cell_grid_diameter"] = self.diameter
        group.attrs["cell_grid_shape"] = np.asarray(self.shape, dtype=np.int64)
        group.attrs["cell_grid_name"] = self.name
        if self.kind == "polygons":
            verts, offsets, _ = self._polygon_arrays
            group.create_dataset("cell_polygon_vertices", data=verts)
            group.create_dataset("cell_polygon_offsets", data=offsets)

    @classmethod
    def from_h5(cls, group) -> CellGrid:
        """Read a grid written by :meth:`to_h5`.

        Parameters
        ----------
        group : h5py.Group
            Written by :meth:`to_h5`.
        """
        try:
            kind = attr_text(group.attrs["cell_grid_kind"])
            diameter = float(group.attrs["cell_grid_diameter"])
            shape = tuple(int(s) for s in np.atleast_1d(group.attrs["cell_grid_shape"]))
            name = attr_text(group.attrs["cell_grid_name"])
            polygons = ()
            if kind == "polygons":
                verts = group["cell_polygon_vertices"][()]
                offsets = group["cell_polygon_offsets"][()]
                polygons = tuple(tuple(map(tuple, verts[a:b]))
                                 for a, b in zip(offsets[:-1], offsets[1:]))
        except KeyError as exc:
            raise StoreError(f"damaged cell grid in {group.name!r}: missing {exc}") from None
        return cls(kind, diameter, shape, polygons, name)


def _shoelace(p: np.ndarray):
    """Signed area and centroid of a polygon."""
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = 0.5 * cross.sum()
    if a == 0.0:
        return 0.0, float(x.mean()), float(y.mean())
    return float(a), float(((x + xn) * cross).sum() / (6 * a)), float(((y + yn) * cross).sum()
                                                                     / (6 * a))


def _clip_box(poly: np.ndarray, x0, x1, y0, y1) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex polygon by an axis-aligned box."""
    for axis, bound, keep_below in ((0, x0, False), (0, x1, True), (1, y0, False),
                                    (1, y1, True)):
        if len(poly) == 0:
            break
        res = []
        n = len(poly)
        for k in range(n):
            cur, nxt = poly[k], poly[(k + 1) % n]
            cin = cur[axis] <= bound if keep_below else cur[axis] >= bound
            nin = nxt[axis] <= bound if keep_below else nxt[axis] >= bound
            if cin:
                res.append(cur)
            if cin != nin:
                t = (bound - cur[axis]) / (nxt[axis] - cur[axis])
                res.append(cur + t * (nxt - cur))
        poly = np.array(res)
    return poly


# ---------------------------------------------------------------------- kernels
@njit(cache=True)
def _assign_square(xy, radius, r_max, hx, hy, table, out):
    ny, nx = table.shape
    r2 = r_max * r_max
    for k in range(xy.shape[0]):
        x = xy[k, 0]
        y = xy[k, 1]
        # NaN fails this test too, so non-finite points end as -1
        if not (x * x + y * y <= r2):
            out[k] = -1
            continue
        i = int(math.floor((x + radius) / hx))
        j = int(math.floor((y + radius) / hy))
        i = min(max(i, 0), nx - 1)
        j = min(max(j, 0), ny - 1)
        out[k] = table[j, i]


@njit(cache=True)
def _assign_polar(xy, radius, r_max, rings, sectors, out):
    two_pi = 2.0 * math.pi
    for k in range(xy.shape[0]):
        x = xy[k, 0]
        y = xy[k, 1]
        r = math.sqrt(x * x + y * y)
        if not (r <= r_max):
            out[k] = -1
            continue
        ring = min(int(r / radius * rings), rings - 1)
        a = math.atan2(y, x)
        if a < 0.0:
            a += two_pi
        s = min(int(a / two_pi * sectors), sectors - 1)
        out[k] = ring * sectors + s


@njit(cache=True)
def _assign_polygons(xy, r_max, verts, offsets, bbox, out):
    r2 = r_max * r_max
    n_poly = offsets.shape[0] - 1
    for k in range(xy.shape[0]):
        x = xy[k, 0]
        y = xy[k, 1]
        out[k] = -1
        if not (x * x + y * y <= r2):
            continue
        for c in range(n_poly):
            if x < bbox[c, 0] or x > bbox[c, 1] or y < bbox[c, 2] or y > bbox[c, 3]:
                continue
            inside = False
            a = offsets[c]
            b = offsets[c + 1]
            m = b - a
            for v in range(m):
                xi = verts[a + v, 0]
                yi = verts[a + v, 1]
                xj = verts[a + (v + m - 1) % m, 0]
                yj = verts[a + (v + m - 1) % m, 1]
                # crossing-number rule, half-open in y so shared edges count once
                if (yi > y) != (yj > y):
                    xc = (xj - xi) * (y - yi) / (yj - yi) + xi
                    if x < xc:
                        inside = not inside
            if inside:
                out[k] = c
                break
