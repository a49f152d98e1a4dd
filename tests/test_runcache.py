"""DEM runs cached by their content (drumctl.runcache). The DEM is replaced by a stand-in that
counts its calls, so these tests run no physics."""

import dataclasses

import numpy as np
import pytest

from drumctl import dem
from drumctl.errors import ValidationError
from drumctl.runcache import RunCache, run_key
from drumctl.scene import Scene
from drumctl.trajectory import Trajectory


@pytest.fixture
def fake_dem(monkeypatch):
    """``dem.run`` writing a small random trajectory; ``calls`` lists the options it got."""
    calls = []

    def run(scene, *, bed=None, output=None, progress=True, revolutions=None, **options):
        calls.append(dict(options, revolutions=revolutions))
        spr = scene.run.samples_per_revolution
        revs = revolutions or scene.run.revolutions
        rng = np.random.default_rng(len(calls))
        traj = Trajectory.from_arrays(rng.random((revs * spr + 1, 5, 3)), spr, rpm=60.0,
                                      scene=scene)
        traj.write(output)
        return Trajectory.read(output)

    monkeypatch.setattr(dem, "run", run)
    return calls


@pytest.fixture
def bed():
    n = 5
    z = np.zeros((n, 3))
    return dem.Bed(np.arange(3 * n, dtype=float).reshape(n, 3), z, z, z, z, np.full(n, 1e-3),
                   np.full(n, 1e-5))


def test_the_same_run_is_read_back_and_a_changed_one_runs_anew(tmp_path, fake_dem, bed,
                                                              monkeypatch):
    cache = RunCache(tmp_path / "runs")
    scene = Scene.paper()
    a, cost_a = cache.run(scene, bed, label="steady", rpm=60.0, revolutions=2)
    b, cost_b = cache.run(scene, bed, label="other label", rpm=60.0, revolutions=2)
    assert len(fake_dem) == 1  # read back: the label only names the file
    np.testing.assert_array_equal(a.positions, b.positions)
    assert cost_b == cost_a and cost_a.revolutions == 2 + scene.run.warmup_revolutions
    # every part of the content makes its own run
    cache.run(scene, bed, label="steady", rpm=60.0, revolutions=3)
    assert len(fake_dem) == 2
    cache.run(scene.updated(run={"seed": 1}), bed, rpm=60.0, revolutions=2)
    assert len(fake_dem) == 3
    moved = dataclasses.replace(bed, positions=bed.positions + 1e-9)
    cache.run(scene, moved, rpm=60.0, revolutions=2)
    assert len(fake_dem) == 4
    cache.run(scene, bed, rpm=60.0, revolutions=2, schedule=None, velocities=True)
    assert len(fake_dem) == 5
    monkeypatch.setattr(dem, "SOURCE_HASH", "another DEM")
    cache.run(scene, bed, label="steady", rpm=60.0, revolutions=2)
    assert len(fake_dem) == 6


def test_a_damaged_entry_is_run_again(tmp_path, fake_dem, bed):
    cache = RunCache(tmp_path)
    scene = Scene.paper()
    cache.run(scene, bed, label="x", revolutions=1)
    (json_file,) = tmp_path.glob("x-*.json")
    json_file.write_text("{not json")
    cache.run(scene, bed, label="x", revolutions=1)
    assert len(fake_dem) == 2


def test_the_key_refuses_what_the_cache_sets_and_sees_arrays(bed):
    scene = Scene.paper()
    with pytest.raises(ValidationError, match="output"):
        run_key(scene, bed, {"output": "x.h5"})
    k1 = run_key(scene, bed, {"schedule": np.array([40.0, 60.0])})
    k2 = run_key(scene, bed, {"schedule": np.array([40.0, 60.000001])})
    assert k1 != k2 and k1 == run_key(scene, bed, {"schedule": np.array([40.0, 60.0])})
    # meta says how a bed was made, not what it is
    assert run_key(scene, dataclasses.replace(bed, meta={"settle_seconds": 3.0}), {}) == \
        run_key(scene, bed, {})


def test_a_settled_bed_is_read_back_and_another_scene_settles_anew(tmp_path, bed, monkeypatch):
    settled = []

    def settle(scene, progress=True):
        settled.append(scene.run.seed)
        return dataclasses.replace(bed, positions=bed.positions + scene.run.seed)

    monkeypatch.setattr(dem, "settle", settle)
    cache = RunCache(tmp_path / "runs")
    scene = Scene.paper()
    first = cache.settle(scene, label="seed0")
    again = cache.settle(scene, label="other label")
    assert settled == [scene.run.seed]  # read back: the label only names the file
    for name in ("positions", "velocities", "radii", "masses"):
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name))
    other = cache.settle(scene.updated(run={"seed": 5}))
    assert settled == [scene.run.seed, 5]
    np.testing.assert_array_equal(other.positions, bed.positions + 5)
    # a damaged file settles again
    for path in (tmp_path / "runs").glob("seed0-*.bed.h5"):
        path.write_bytes(b"not a bed")
    cache.settle(scene)
    assert settled == [scene.run.seed, 5, scene.run.seed]
