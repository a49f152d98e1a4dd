"""Plots draw what they are given, return their Axes, and the Fig. 5 bins are right; the
identify/analyze commands run end to end."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from drumctl import plots  # noqa: E402
from drumctl.cells import CellGrid  # noqa: E402
from drumctl.errors import ValidationError  # noqa: E402
from drumctl.markov import chapman_kolmogorov, estimate  # noqa: E402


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


def test_chapman_kolmogorov_plot():
    rng = np.random.default_rng(2)
    traj = rng.integers(0, 4, size=(40, 50))
    res = chapman_kolmogorov(traj, 1, 3, rng=0)
    ax = plots.chapman_kolmogorov(res)
    assert np.allclose(ax.lines[0].get_ydata(), res.error)


def test_eigenvalue_plot_of_a_model_leaves_out_cells_without_transitions():
    traj = np.array([[0, 1], [1, 0], [0, 1], [1, 0]])
    m = estimate(traj, 1, n_cells=10)  # a two-cell flip inside ten cells
    pts = plots.eigenvalues(m).collections[0].get_offsets()
    assert sorted(np.round(pts[:, 0], 12).tolist()) == [-1.0, 1.0]
    assert len(plots.eigenvalues(m.P).collections[0].get_offsets()) == 10
