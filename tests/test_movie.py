"""The bed on screen: the movie file has one frame per chosen sample, particles are drawn to
scale, the tagged set and the title are right, and bad requests are clear errors."""

import math

import numpy as np
import pytest
from PIL import Image

from drumctl import plots
from drumctl.cli import main
from drumctl.errors import ValidationError
from drumctl.movie import frame_title, movie, tagged_particles
from drumctl.scene import Scene
from drumctl.trajectory import Trajectory

SCENE = Scene.paper()  # drum radius 0.05 m


def _trajectory(n_samples=5, velocities=True):
    """Twelve particles on a ring of radius 0.03 m at 15 + 30 k degrees, turning 0.2 rad per
    sample."""
    n = 12
    a = np.radians(15 + 30 * np.arange(n)) + 0.2 * np.arange(n_samples)[:, None]
    pos = np.stack([0.03 * np.cos(a), 0.03 * np.sin(a), np.full(a.shape, 0.008)], axis=2)
    vel = np.ones_like(pos) if velocities else None
    return Trajectory(pos, 0.05 * np.arange(n_samples), 0.2 * np.arange(n_samples),
                      np.full(n_samples, 40.0), 4, np.full(n, 0.003), vel, None, SCENE)


@pytest.mark.parametrize("colour", ["speed", "tag", "cell"])
def test_gif_has_one_frame_per_sample(tmp_path, colour):
    out = movie(_trajectory(7), tmp_path / "bed.gif", samples=slice(1, None, 2), colour=colour,
                dpi=30, size=2.5)
    # samples 1, 3, 5 of 7
    assert out.frames == 3 and out.samples.tolist() == [1, 3, 5] and out.colour == colour
    with Image.open(tmp_path / "bed.gif") as im:
        assert im.format == "GIF" and im.n_frames == 3
    assert [p.name for p in tmp_path.iterdir()] == ["bed.gif"]  # no temporary file left


def test_particles_are_drawn_to_scale(tmp_path):
    """A lone tagged particle of radius 5 mm covers pi (5 mm in pixels)^2 pixels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos = np.array([[[-0.02, 0.0, 0.005], [0.02, 0.0, 0.005]]])  # tag the left one
    traj = Trajectory(pos, [0.0], [0.0], [40.0], 4, [0.005, 0.002], None, None, SCENE)
    fig, ax = plt.subplots(figsize=(4, 4), dpi=100)
    plots.bed(traj, ax=ax, colour="tag", colorbar=False)
    fig.canvas.draw()
    x0, _ = ax.transData.transform((0.0, 0.0))
    x1, _ = ax.transData.transform((0.005, 0.0))
    r_px = x1 - x0
    rgb = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].astype(int)
    red = np.all(np.abs(rgb - [0xD6, 0x27, 0x28]) < 40, axis=2)
    plt.close(fig)
    assert red.sum() == pytest.approx(math.pi * r_px**2, rel=0.1)


def test_tagged_sets():
    traj = _trajectory()
    # at sample 0 the centre of mass is the origin: left are the particles at 105 ... 255
    # degrees (k = 3 ... 8), on top those at 15 ... 165 degrees (k = 0 ... 5)
    k = np.arange(12)
    np.testing.assert_array_equal(tagged_particles(traj, "left-half"), (k >= 3) & (k <= 8))
    np.testing.assert_array_equal(tagged_particles(traj, "top"), k <= 5)
    # particle 0 at (0.029, 0.0078) lies in the paper cell x in [0.02, 0.03), y in [0, 0.01);
    # find that cell by its centre
    from drumctl.cells import CellGrid

    grid = CellGrid.paper(0.1)
    c = int(np.flatnonzero(np.all(np.abs(grid.centres - [0.025, 0.005]) < 1e-9, axis=1))[0])
    np.testing.assert_array_equal(tagged_particles(traj, [c], grid=grid),
                                  np.arange(12) == 0)
    with pytest.raises(ValidationError, match="left-half"):
        tagged_particles(traj, "middle")
    with pytest.raises(ValidationError, match="holds no particle"):
        tagged_particles(traj, [0], grid=grid)


def test_title_carries_time_angle_and_rpm():
    traj = Trajectory(np.zeros((1, 1, 3)), [1.5], [2 * np.pi * 1.25], [55.0], 4, [0.001],
                      None, None, SCENE)
    title = frame_title(traj, 0)
    assert "t = 1.500 s" in title and " 90\N{DEGREE SIGN}" in title and "1.25 rev" in title
    assert "55 rpm" in title


def test_speed_without_velocities_says_what_to_record(tmp_path):
    with pytest.raises(ValidationError, match="--velocities"):
        movie(_trajectory(velocities=False), tmp_path / "bed.gif", colour="speed")
    assert not any(tmp_path.iterdir())


def test_bad_requests(tmp_path, monkeypatch):
    traj = _trajectory()
    with pytest.raises(ValidationError, match=r"-o.*\.gif or \.mp4"):
        movie(traj, tmp_path / "bed.avi")
    with pytest.raises(ValidationError, match="selects none"):
        movie(traj, tmp_path / "bed.gif", samples=slice(9, None))
    with pytest.raises(ValidationError, match="fps"):
        movie(traj, tmp_path / "bed.gif", fps=0)
    from matplotlib import animation

    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    with pytest.raises(ValidationError, match="ffmpeg"):
        movie(traj, tmp_path / "bed.mp4")


def test_mp4_where_ffmpeg_is_installed(tmp_path):
    from matplotlib import animation

    if not animation.writers.is_available("ffmpeg"):
        pytest.skip("ffmpeg is not installed")
    out = movie(_trajectory(), tmp_path / "bed.mp4", dpi=30, size=2.5)
    assert out.frames == 5 and (tmp_path / "bed.mp4").stat().st_size > 0


def test_cli_movie(tmp_path, capsys):
    run = _trajectory(velocities=False).write(tmp_path / "run.h5")
    assert main(["movie", str(run), "-o", str(tmp_path / "bed.gif"), "--samples=-2:",
                 "--dpi", "30", "--size", "2.5", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "2 frames" in out and "coloured by cell (the run stored no velocities)" in out
    with Image.open(tmp_path / "bed.gif") as im:
        assert im.n_frames == 2
    assert main(["movie", str(run), "-o", str(tmp_path / "b2.gif"), "--colour", "speed",
                 "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "run.h5" in err and "drumctl simulate --velocities" in err
    assert "Traceback" not in err and not (tmp_path / "b2.gif").exists()
    assert main(["movie", str(run), "-o", str(tmp_path / "b3.gif"), "--tag", "x1"]) == 1
    assert "--tag" in capsys.readouterr().err
