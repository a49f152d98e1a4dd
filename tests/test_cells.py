"""CellGrid: the paper's 88 cells, polar and polygon grids, assignment against slow references."""

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drumctl.cells import CellGrid
from drumctl.errors import ValidationError

D = 0.1
R = D / 2


def _disc_points(n, rng, radius=R):
    r = radius * np.sqrt(rng.random(n))
    t = rng.random(n) * 2 * np.pi
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def _square_reference(grid, xy):
    """Slow reference: test every unclipped square of the grid, in cell order."""
    nx, ny = grid.shape
    hx, hy = D / nx, D / ny
    squares = []
    for j in range(ny):
        for i in range(nx):
            x0, y0 = -R + i * hx, -R + j * hy
            # keep the square if any of many sample points of it lies strictly inside the disc
            u = np.linspace(0, 1, 201)
            gx, gy = np.meshgrid(x0 + u * hx, y0 + u * hy)
            if np.any(gx**2 + gy**2 < R**2 * (1 - 1e-9)):
                squares.append((x0, y0))
    out = np.full(len(xy), -1)
    for k, (x0, y0) in enumerate(squares):
        inside = (xy[:, 0] >= x0) & (xy[:, 0] < x0 + hx) & (xy[:, 1] >= y0) & (xy[:, 1] < y0 + hy)
        out[inside & (out < 0)] = k
    return out, len(squares)


def test_paper_grid_has_88_cells_and_compares_by_value():
    g = CellGrid.paper(D)
    assert g.n_cells == 88
    assert g == CellGrid.paper(D)
    assert hash(g) == hash(CellGrid.paper(D))
    assert g != CellGrid.paper(0.2)
    assert g != CellGrid.square(D, 10, 10)  # other name
    assert "88 cells" in g.description
    assert CellGrid.square(D, 20).n_cells == _square_reference(CellGrid.square(D, 20),
                                                               np.zeros((0, 2)))[1]


@pytest.mark.parametrize("n", [4, 7, 10, 13])
def test_square_assignment_matches_reference(n):
    rng = np.random.default_rng(n)
    g = CellGrid.square(D, n)
    xy = _disc_points(20000, rng)
    ref, n_ref = _square_reference(g, xy)
    assert g.n_cells == n_ref
    assert np.array_equal(g.assign(xy), ref)


def test_polar_assignment_matches_reference():
    rng = np.random.default_rng(1)
    g = CellGrid.polar(D, 3, 8)
    assert g.n_cells == 24
    xy = _disc_points(20000, rng)
    r = np.hypot(xy[:, 0], xy[:, 1])
    a = np.mod(np.arctan2(xy[:, 1], xy[:, 0]), 2 * np.pi)
    ref = np.minimum((r / R * 3).astype(int), 2) * 8 + np.minimum((a / (2 * np.pi) * 8)
                                                                  .astype(int), 7)
    assert np.array_equal(g.assign(xy), ref)


def test_polygon_grid_reproduces_square_grid():
    rng = np.random.default_rng(2)
    paper = CellGrid.paper(D)
    h = D / 10
    squares = []
    for y0 in -R + h * np.arange(10):
        for x0 in -R + h * np.arange(10):
            near_x = 0.0 if x0 < 0 < x0 + h else min(abs(x0), abs(x0 + h))
            near_y = 0.0 if y0 < 0 < y0 + h else min(abs(y0), abs(y0 + h))
            if near_x**2 + near_y**2 < R**2 * (1 - 1e-9):
                squares.append([(x0, y0), (x0 + h, y0), (x0 + h, y0 + h), (x0, y0 + h)])
    poly = CellGrid.from_polygons(D, squares)
    assert poly.n_cells == 88
    xy = _disc_points(20000, rng)
    assert np.array_equal(poly.assign(xy), paper.assign(xy))


def test_assign_keeps_leading_shape_and_accepts_points_on_the_wall():
    g = CellGrid.paper(D)
    xy = _disc_points(60, np.random.default_rng(3)).reshape(3, 4, 5, 2)
    cells = g.assign(xy)
    assert cells.shape == (3, 4, 5) and cells.dtype == np.int64
    # (0.03, 0.04) is on the wall exactly at the corner of a dropped square
    wall = np.array([[0.03, 0.04], [-0.03, -0.04], [R, 0.0], [0.0, -R], [-R, 0.0], [0.0, R]])
    c = g.assign(wall)
    assert np.all((c >= 0) & (c < 88))
    # the corner point goes to a cell whose centre is within one cell diagonal
    assert np.linalg.norm(g.centres[c[0]] - wall[0]) < np.sqrt(2) * 0.01


def test_outside_points_raise_with_distance_or_drop():
    g = CellGrid.paper(D)
    xy = np.array([[0.0, 0.0], [0.06, 0.0], [0.0, -0.053]])
    with pytest.raises(ValidationError, match=r"2 of 3 points lie outside.*0\.01 m outside"):
        g.assign(xy)
    assert list(g.assign(xy, drop_outside=True)[1:]) == [-1, -1]
    with pytest.raises(ValidationError, match="non-finite"):
        g.assign([[np.nan, 0.0]])
    with pytest.raises(ValidationError, match=r"\(\.\.\., 2\)"):
        g.assign(np.zeros((4, 3)))


def test_polygons_not_covering_the_drum_are_reported():
    g = CellGrid.from_polygons(D, [[(-R, -R), (0, -R), (0, R), (-R, R)]])
    with pytest.raises(ValidationError, match="no cell"):
        g.assign([[0.01, 0.0]])
    assert g.assign([[0.01, 0.0], [-0.01, 0.0]], drop_outside=True).tolist() == [-1, 0]


def test_geometry_areas_and_centres():
    for g in (CellGrid.paper(D), CellGrid.polar(D, 4, 6), CellGrid.square(D, 7)):
        assert len(g.outlines) == g.n_cells
        assert g.centres.shape == (g.n_cells, 2)
        # 720-gon approximation of the wall: relative area error ~ 1.3e-5
        assert g.areas.sum() == pytest.approx(np.pi * R**2, rel=5e-5)
        # each (clipped) cell's centroid lies in that cell
        assert np.array_equal(g.assign(g.centres), np.arange(g.n_cells))


def test_h5_round_trip(tmp_path):
    grids = [CellGrid.paper(D), CellGrid.polar(0.3, 2, 5),
             CellGrid.from_polygons(D, [[(-R, -R), (R, -R), (R, R), (-R, R)]], name="one")]
    with h5py.File(tmp_path / "g.h5", "w") as fh:
        for k, g in enumerate(grids):
            g.to_h5(fh.create_group(f"g{k}"))
    with h5py.File(tmp_path / "g.h5", "r") as fh:
        back = [CellGrid.from_h5(fh[f"g{k}"]) for k in range(3)]
    assert back == grids


@pytest.mark.parametrize("bad", [
    lambda: CellGrid.square(D, 0), lambda: CellGrid.polar(D, 2, 0),
    lambda: CellGrid.square(-1.0, 10), lambda: CellGrid.from_polygons(D, [[(0, 0), (1, 1)]]),
    lambda: CellGrid("hexagonal", D), lambda: CellGrid.square(D, 2.5),
])
def test_bad_arguments_raise_validation_errors(bad):
    with pytest.raises(ValidationError):
        bad()


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 15), st.integers(1, 15), st.floats(0.0, 1.0), st.floats(0.0, 2 * np.pi))
def test_every_point_in_the_drum_gets_a_cell(nx, ny, rr, t):
    g = CellGrid.square(D, nx, ny)
    p = np.array([[R * rr * np.cos(t), R * rr * np.sin(t)]])
    c = g.assign(p)
    assert 0 <= c[0] < g.n_cells


def test_grid_from_spec():
    from drumctl.cells import CellGrid
    from drumctl.errors import ValidationError

    assert CellGrid.from_spec("paper", 0.1) == CellGrid.paper(0.1)
    assert CellGrid.from_spec("polar:3x8", 0.1) == CellGrid.polar(0.1, 3, 8)
    assert CellGrid.from_spec("square:6x4", 0.1) == CellGrid.square(0.1, 6, 4)
    with pytest.raises(ValidationError, match="grid = 'hex'"):
        CellGrid.from_spec("hex", 0.1)


def test_descriptions_name_the_grid():
    assert str(CellGrid.paper(D)) == "paper: 10x10 square grid, 88 cells, drum diameter 0.1 m"
    assert CellGrid.polar(D, 3, 8).description == (
        "polar3x8: 3 rings x 8 sectors polar grid, 24 cells, drum diameter 0.1 m")
    one = CellGrid.from_polygons(D, [[(-R, -R), (R, -R), (R, R), (-R, R)]], name="box")
    assert one.description == "box: polygon grid, 1 cells, drum diameter 0.1 m"


def test_polygon_cells_keep_their_outline_area_and_centroid():
    # a 2 cm x 1 cm rectangle off centre, and a triangle: areas and centroids by hand
    rect = [(0.0, 0.0), (0.02, 0.0), (0.02, 0.01), (0.0, 0.01)]
    tri = [(-0.03, 0.0), (0.0, 0.0), (0.0, -0.03)]
    g = CellGrid.from_polygons(D, [rect, tri])
    assert g.areas == pytest.approx([2e-4, 4.5e-4])
    assert g.centres == pytest.approx(np.array([[0.01, 0.005], [-0.01, -0.01]]))


@pytest.mark.parametrize("bad, match", [
    (lambda: CellGrid("square", D, (10,)), "two counts"),
    (lambda: CellGrid("polygons", D), "polygons is empty"),
    (lambda: CellGrid.from_polygons(D, [[(0, 0), (np.nan, 0), (0, 1)]]), "non-finite"),
    (lambda: CellGrid("square", D, (0, 5)), r"shape\[0\] = 0"),
])
def test_bad_grids_are_named(bad, match):
    with pytest.raises(ValidationError, match=match):
        bad()


def test_damaged_grid_in_a_file_is_reported(tmp_path):
    from drumctl.errors import StoreError

    with h5py.File(tmp_path / "g.h5", "w") as fh:
        CellGrid.paper(D).to_h5(fh.create_group("g"))
        del fh["g"].attrs["cell_grid_shape"]
    with h5py.File(tmp_path / "g.h5", "r") as fh, pytest.raises(StoreError, match="damaged"):
        CellGrid.from_h5(fh["g"])


def _grids():
    e = 1.1 * R   # four quadrants reaching past the wall
    quadrants = [[(0.0, 0.0), (e, 0.0), (e, e), (0.0, e)], [(-e, 0.0), (0.0, 0.0), (0.0, e),
                                                            (-e, e)],
                 [(-e, -e), (0.0, -e), (0.0, 0.0), (-e, 0.0)], [(0.0, -e), (e, -e), (e, 0.0),
                                                                (0.0, 0.0)]]
    return [CellGrid.paper(D), CellGrid.polar(D, 3, 8), CellGrid.from_polygons(D, quadrants)]


@pytest.mark.parametrize("grid", _grids(), ids=["square", "polar", "polygons"])
def test_wall_points_get_the_cell_just_inside_and_outside_points_drop_to_minus_one(grid):
    t = np.radians([0.0, 37.0, 90.0, 180.0, 233.0, 270.0, 300.0])
    wall = R * np.column_stack([np.cos(t), np.sin(t)])
    assert np.array_equal(grid.assign(wall), grid.assign(wall * (1.0 - 1e-9)))
    far = np.array([[1.5 * R, 0.0], [0.0, -2.0 * R], [0.9 * R, 0.9 * R], [0.0, 0.0]])
    out = grid.assign(far, drop_outside=True)
    assert out[:3].tolist() == [-1, -1, -1] and out[3] >= 0
    assert grid.assign(np.array([0.2 * R, -0.1 * R])).shape == ()   # one point: a scalar


def test_grid_for_a_trajectory_takes_the_scenes_diameter_or_needs_one():
    from types import SimpleNamespace

    from drumctl.scene import Scene

    with_scene = SimpleNamespace(scene=Scene())
    assert CellGrid.for_trajectory(with_scene) == CellGrid.paper(Scene().drum.diameter)
    bare = SimpleNamespace(scene=None)
    with pytest.raises(ValidationError, match="pass diameter"):
        CellGrid.for_trajectory(bare)
    assert CellGrid.for_trajectory(bare, "polar:2x6", diameter=0.2) == CellGrid.polar(0.2, 2, 6)
