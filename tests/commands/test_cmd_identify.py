"""drumctl identify and drumctl analyze, in-process."""

import re

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from drumctl.analysis import spatial_modes  # noqa: E402
from drumctl.cells import CellGrid  # noqa: E402
from drumctl.cli import main  # noqa: E402
from drumctl.markov import TransitionModel, estimate  # noqa: E402
from drumctl.scene import Scene  # noqa: E402
from drumctl.trajectory import Trajectory  # noqa: E402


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
    # every printed interval holds its estimate
    sigma, lo, hi = map(float, re.search(r"sigma1 = (\S+) .* about it (\S+) \.\. (\S+)\)",
                                         out).groups())
    assert lo <= sigma <= hi and lo < hi
    cdi, lo, hi = map(float, re.search(r"CDI = (\S+) \+- \S+ +\(95% interval (\S+) \.\. "
                                       r"(\S+):", out).groups())
    assert lo <= cdi <= hi
    med, lo, hi = map(float, re.search(r"posterior median (\S+) \(95% (\S+) \.\. (\S+)\)",
                                       out).groups())
    assert lo <= med <= hi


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
