"""Plots draw what they are given, return their Axes, and the Fig. 5 bins are right; the
identify/analyze commands run end to end."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from drumctl import plots  # noqa: E402
from drumctl.analysis import spatial_modes  # noqa: E402
from drumctl.cells import CellGrid  # noqa: E402
from drumctl.cli import main  # noqa: E402
from drumctl.errors import ValidationError  # noqa: E402
from drumctl.markov import TransitionModel, chapman_kolmogorov, estimate  # noqa: E402
from drumctl.scene import Scene  # noqa: E402
from drumctl.trajectory import Trajectory  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def test_u1_bins_follow_the_fig5_table():
    u = np.array([0.2, 0.1, 0.07, 0.05, 0.03, 0.015, 0.01, 0.004, 0.0, 1e-15,
                  -0.004, -0.01, -0.015, -0.03, -0.07, -0.1, -0.2])
    assert plots.u1_bins(u).tolist() == [0, 1, 1, 2, 2, 3, 4, 4, 5, 5, 6, 6, 7, 8, 9, 9, 10]
    labels = plots.u1_bin_labels()
    assert len(labels) == len(plots.U1_COLOURS) == 11
    assert labels[0] == "0.1 < u" and labels[5] == "u = 0" and labels[-1] == "u < -0.1"
    with pytest.raises(ValidationError):
        plots.u1_bins([np.nan])


def test_cell_map_colours_each_cell_by_its_bin():
    grid = CellGrid.paper(0.1)
    rng = np.random.default_rng(0)
    u = rng.normal(scale=0.08, size=88)
    u[:5] = 0.0
    ax = plots.cell_map(grid, u)
    coll = ax.collections[0]
    faces = coll.get_facecolors()
    assert len(faces) == 88
    expect = [mcolors.to_rgba(plots.U1_COLOURS[b]) for b in plots.u1_bins(u)]
    assert np.allclose(faces, expect)
    assert len(ax.get_legend().get_texts()) == 11
    # an axes passed in is used
    fig, axes = plt.subplots(1, 2)
    assert plots.cell_map(grid, np.arange(88.0), ax=axes[1], scheme="continuous") is axes[1]
    with pytest.raises(ValidationError, match=r"\(88,\)"):
        plots.cell_map(grid, np.zeros(10))


def test_matrix_plots_and_cdi_vs_rpm(tmp_path):
    rng = np.random.default_rng(1)
    A = rng.random((6, 6))
    P = A / A.sum(axis=0)
    ax = plots.eigenvalues(P, annotate=2)
    pts = ax.collections[0].get_offsets()
    assert pts.shape == (6, 2)
    lam = np.linalg.eigvals(P)
    assert np.allclose(np.sort_complex(pts[:, 0] + 1j * pts[:, 1]), np.sort_complex(lam))
    ax = plots.transition_matrix(P)
    assert np.allclose(ax.images[0].get_array(), np.maximum(P, 1e-4))
    rpm = np.array([40.0, 150.0, 210.0, 240.0])
    cdi = np.array([1.0, 2.0, 3.0, 0.1])
    labels = ["rolling", "rolling", "centrifuging", "centrifuging"]
    ax = plots.cdi_vs_rpm(rpm, cdi, cdi - 0.2, cdi + 0.3, labels=labels)
    names = [t.get_text() for t in ax.texts]
    # shaded by what the bed did; the paper's table only as a labelled strip
    assert names == ["rolling", "centrifuging", "paper's regime bands"]
    ax.figure.savefig(tmp_path / "cdi.png")
    assert (tmp_path / "cdi.png").stat().st_size > 1000
    with pytest.raises(ValidationError):
        plots.cdi_vs_rpm(rpm, cdi[:2])
    with pytest.raises(ValidationError, match="labels"):
        plots.cdi_vs_rpm(rpm, cdi, labels=labels[:2])
    ax = plots.cdi_vs_rpm(rpm, cdi, paper_bands=False)
    assert len(ax.texts) == 0


def test_observed_bands_split_midway_between_speeds():
    bands = plots.observed_bands([150.0, 40.0, 210.0, 100.0],
                                 ["cascading", "rolling", "centrifuging", "rolling"])
    # rolling runs 40-100 and extends to midway (125) to cascading, which meets
    # centrifuging at 180; the ends extend by half a gap
    assert bands == [("rolling", 10.0, 125.0), ("cascading", 125.0, 180.0),
                     ("centrifuging", 180.0, 240.0)]
    assert plots.observed_bands([40.0, 100.0], ["unknown", "rolling"]) == [
        ("rolling", 70.0, 130.0)]


def test_chapman_kolmogorov_plot():
    rng = np.random.default_rng(2)
    traj = rng.integers(0, 4, size=(40, 50))
    res = chapman_kolmogorov(traj, 1, 3, rng=0)
    ax = plots.chapman_kolmogorov(res)
    assert np.allclose(ax.lines[0].get_ydata(), res.error)


# ---------------------------------------------------------------------- CLI
def _solid_body_run(path, spr=4, n_rev=6, n_p=200, rpm=250.0):
    rng = np.random.default_rng(3)
    r = 0.045 * np.sqrt(rng.random(n_p))
    a = rng.random(n_p) * 2 * np.pi + 2 * np.pi * np.arange(n_rev * spr + 1)[:, None] / spr
    pos = np.stack([r * np.cos(a), r * np.sin(a)], axis=2)
    w = rpm * 2 * np.pi / 60
    vel = np.stack([-w * pos[..., 1], w * pos[..., 0], np.zeros(pos.shape[:2])], axis=2)
    scene = Scene.paper().updated(run={"rpm": rpm})
    return Trajectory.from_arrays(pos, spr, rpm=rpm, scene=scene, velocities=vel,
                                  radii=np.full(n_p, 0.0015)).write(path)


def test_identify_and_analyze_commands(tmp_path, capsys):
    run = _solid_body_run(tmp_path / "run.h5")
    assert main(["identify", str(run), "-o", str(tmp_path / "m.h5"), "--ck", "2"]) == 0
    out = capsys.readouterr().out
    assert "88 cells" in out and "Chapman-Kolmogorov" in out
    model = TransitionModel.read(tmp_path / "m.h5")
    assert np.allclose(model.P, np.eye(88)) and model.rpm == 250.0  # solid body: identity
    assert main(["analyze", str(tmp_path / "m.h5"), "--samples", "50",
                 "--plots", str(tmp_path / "figs")]) == 0
    out = capsys.readouterr().out
    # the bed turns as a solid body with the drum: observed centrifuging, every particle
    assert "CDI = 0.0000" in out and "regime: centrifuging (observed" in out
    assert "co-rotating share 1.00" in out
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == [
        "eigenvalues.png", "transition_matrix.png", "u1.png"]
    # half-revolution lag and a polar grid
    assert main(["identify", str(run), "-o", str(tmp_path / "h.h5"), "--lag", "0.5rev",
                 "--grid", "polar:2x4"]) == 0
    half = TransitionModel.read(tmp_path / "h.h5")
    assert half.lag == 2 and half.n_cells == 8


def test_commands_report_errors(tmp_path, capsys):
    run = _solid_body_run(tmp_path / "run.h5")
    assert main(["identify", str(run), "-o", str(tmp_path / "m.h5"), "--grid", "hex"]) == 1
    assert "--grid 'hex' is not understood" in capsys.readouterr().err
    assert main(["identify", str(run), "-o", str(tmp_path / "m.h5"), "--lag", "0.3rev"]) == 1
    assert "whole number" in capsys.readouterr().err
    assert main(["identify", str(run), "-o", str(tmp_path / "m.h5"), "--at-rpm", "99"]) == 1
    assert "never turns" in capsys.readouterr().err
    assert main(["analyze", str(run)]) == 1
    assert "transition_model" in capsys.readouterr().err
    # outputs are replaced only with --force
    assert main(["identify", str(run), "-o", str(tmp_path / "m.h5")]) == 0
    assert main(["identify", str(run), "-o", str(tmp_path / "m.h5")]) == 1
    assert f"{tmp_path / 'm.h5'} exists; pass --force" in capsys.readouterr().err
    assert main(["identify", str(run), "-o", str(tmp_path / "m.h5"), "--force"]) == 0
    figs = ["analyze", str(tmp_path / "m.h5"), "--samples", "20", "--plots", str(tmp_path / "f")]
    assert main(figs) == 0 and main(figs) == 1
    assert f"{tmp_path / 'f' / 'u1.png'} exists; pass --force" in capsys.readouterr().err
    assert main(figs + ["--force"]) == 0
    assert main(["analyze", str(tmp_path / "m.h5"), "--seed", "-1"]) == 1
    assert "--seed -1" in capsys.readouterr().err


def test_analyze_prints_a_nonzero_cdi_with_bias(tmp_path, capsys):
    rng = np.random.default_rng(4)
    traj = rng.integers(0, 88, size=(20, 300))
    m = estimate(traj, 1, rpm=150.0, grid=CellGrid.paper(0.1))
    m.write(tmp_path / "m.h5")
    assert main(["analyze", str(tmp_path / "m.h5"), "--samples", "40"]) == 0
    out = capsys.readouterr().out
    assert "finite-data bias" in out and "regime: unknown (no velocities" in out
    assert f"sigma1 = {spatial_modes(m.P)[0][0]:.4f}" in out


def test_identify_reads_liggghts_dumps(tmp_path, capsys):
    rng = np.random.default_rng(5)
    n_p, spr = 30, 4
    lines = []
    for k in range(13):
        xy = rng.uniform(-0.03, 0.03, size=(n_p, 2))
        lines += ["ITEM: TIMESTEP", str(100 * k), "ITEM: NUMBER OF ATOMS", str(n_p),
                  "ITEM: BOX BOUNDS pp pp pp", "-0.05 0.05", "-0.05 0.05", "0 0.01",
                  "ITEM: ATOMS id type x y z"]
        lines += [f"{p + 1} 1 {float(x)!r} {float(y)!r} 0.001" for p, (x, y) in enumerate(xy)]
    dump = tmp_path / "dump.drum"
    dump.write_text("\n".join(lines) + "\n")
    out = tmp_path / "m.h5"
    assert main(["identify", str(dump), "--dump", "-o", str(out), "--diameter", "0.1"]) == 1
    assert "--samples-per-revolution" in capsys.readouterr().err
    assert main(["identify", str(dump), "--dump", "--samples-per-revolution", str(spr),
                 "--diameter", "0.1", "--rpm", "60", "-o", str(out)]) == 0
    m = TransitionModel.read(out)
    assert m.lag == spr and m.rpm == 60.0 and m.n_transitions == n_p * (13 - spr)


def test_eigenvalue_plot_of_a_model_leaves_out_cells_without_transitions():
    traj = np.array([[0, 1], [1, 0], [0, 1], [1, 0]])
    m = estimate(traj, 1, n_cells=10)  # a two-cell flip inside ten cells
    pts = plots.eigenvalues(m).collections[0].get_offsets()
    assert sorted(np.round(pts[:, 0], 12).tolist()) == [-1.0, 1.0]
    assert len(plots.eigenvalues(m.P).collections[0].get_offsets()) == 10
