"""Fault injection: damaged files of every kind give a drumctl error, never a traceback.

Each kind of file drumctl writes is made small, then damaged by hypothesis (bytes flipped at
any offset, runs of bytes overwritten, the file cut short) and read back by its reader and by
the command that reads it. HDF5 files carry a check of their content, so every damage must be
caught; text files (scene, sweep index) may stay readable after a change, but never crash.
"""

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drumctl.cells import CellGrid
from drumctl.cli import main
from drumctl.errors import DrumctlError, StoreError
from drumctl.scene import Scene

SCENE = Scene.paper().updated(drum={"diameter": 0.03, "length": 0.01},
                              particles={"count": 40})


def _trajectory(path):
    from drumctl.trajectory import Trajectory

    rng = np.random.default_rng(1)
    traj = Trajectory.from_arrays(rng.uniform(-0.01, 0.01, (9, 40, 3)), 4, rpm=60.0,
                                  radii=np.full(40, 0.0015), scene=SCENE,
                                  velocities=rng.normal(size=(9, 40, 3)))
    traj.write(path)
    return Trajectory.read


def _model(path, rpm=60.0):
    from drumctl import markov

    grid = CellGrid.paper(SCENE.drum.diameter)
    C = np.random.default_rng(int(rpm)).integers(0, 5, (grid.n_cells, grid.n_cells))
    markov.estimate_from_counts(C, lag=4, samples_per_revolution=4, rpm=rpm, grid=grid,
                                scene=SCENE).write(path)
    return markov.TransitionModel.read


def _surrogate(path):
    from drumctl.markov import TransitionModel
    from drumctl.surrogate import SpeedScheduledModel

    models = []
    for rpm in (60.0, 120.0):
        _model(path.with_name(f"m{rpm:g}.h5"), rpm)
        models.append(TransitionModel.read(path.with_name(f"m{rpm:g}.h5")))
    SpeedScheduledModel.from_models(models).write(path)
    return SpeedScheduledModel.read


def _bed(path):
    from drumctl import dem

    dem.fill(SCENE).write(path)
    return dem.Bed.read


def _schedule_like(path):
    """A file laid out as ``drumctl schedule`` writes predicted.h5 (there is no reader class:
    users open it with h5py), read whole through :func:`drumctl.store.open_h5`."""
    from drumctl.store import atomic_h5, open_h5

    with atomic_h5(path, "schedule", scene=SCENE) as fh:
        fh.create_dataset("rpm", data=np.linspace(40, 80, 6))
        fh.create_dataset("states", data=np.full((7, 88, 1), 1 / 88), compression="gzip")
        fh.attrs["target_description"] = "the cataracting regime"
        fh.attrs["bounds"] = np.array([40.0, 200.0])

    def read(p):
        with open_h5(p, "schedule") as fh:
            return {k: fh[k][()] for k in fh}, dict(fh.attrs)
    return read


KINDS = {"trajectory": _trajectory, "transition_model": _model, "surrogate": _surrogate,
         "bed": _bed, "schedule": _schedule_like}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("good")
    made = {}
    for kind, make in KINDS.items():
        path = folder / f"{kind}.h5"
        read = make(path)
        made[kind] = (path.read_bytes(), read, path)
    return made


_FIXTURES = [HealthCheck.function_scoped_fixture]  # tmp_path is only a place to write to

_AT = st.floats(0, 1, exclude_max=True)  # where, as a fraction of the file's length
damage = st.one_of(
    st.tuples(st.just("flip"), _AT, st.integers(1, 255)),
    st.tuples(st.just("overwrite"), _AT, st.binary(min_size=1, max_size=64)),
    st.tuples(st.just("cut"), _AT, st.just(b"")),
)


def _damaged(data: bytes, how) -> bytes:
    kind, where, what = how
    at = int(where * len(data))
    if kind == "flip":
        return data[:at] + bytes([data[at] ^ what]) + data[at + 1:]
    if kind == "overwrite":
        out = (data[:at] + what + data[at + len(what):])[:len(data)]
        return out if out != data else _damaged(data, ("flip", where, 1))
    return data[:at]


@pytest.mark.parametrize("kind", sorted(KINDS))
@settings(max_examples=120, deadline=None, suppress_health_check=_FIXTURES)
@given(how=damage)
def test_every_damage_of_an_h5_file_is_a_store_error(files, tmp_path, kind, how):
    data, read, _ = files[kind]
    bad = _damaged(data, how)
    assert bad != data
    path = tmp_path / f"bad_{kind}.h5"
    path.write_bytes(bad)
    with pytest.raises(StoreError, match="bad_"):
        read(path)


def test_the_good_files_read(files):
    for _, read, path in files.values():
        read(path)


def _one_line_error(capsys, argv, name):
    assert main(argv) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"drumctl {argv[0]}: error: "), captured.err
    assert name in lines[0] and "Traceback" not in captured.err + captured.out


@pytest.mark.parametrize("where", [0.0, 0.2, 0.5, 0.999])
def test_commands_reading_a_damaged_file_say_so_in_one_line(files, tmp_path, capsys, where):
    bad = {}
    for kind, (data, _, _) in files.items():
        bad[kind] = tmp_path / f"bad_{kind}.h5"
        bad[kind].write_bytes(_damaged(data, ("flip", where, 0x5A)))
    scene = SCENE.write_toml(tmp_path / "s.toml")
    for argv, kind in (
        (["analyze", str(bad["transition_model"])], "transition_model"),
        (["surrogate", "info", str(bad["surrogate"])], "surrogate"),
        (["surrogate", "build", str(bad["transition_model"]), "-o", str(tmp_path / "s.h5")],
         "transition_model"),
        (["identify", str(bad["trajectory"]), "-o", str(tmp_path / "m.h5")], "trajectory"),
        (["simulate", str(scene), "--bed", str(bad["bed"]), "-o", str(tmp_path / "r.h5"),
          "--quiet"], "bed"),
        (["schedule", str(bad["surrogate"]), "--from-rpm", "60", "--to-regime", "rolling",
          "--horizon", "3", "-o", str(tmp_path)], "surrogate"),
    ):
        _one_line_error(capsys, argv, f"bad_{kind}.h5")
    assert not any(p.name.endswith(".drumctl.tmp") for p in tmp_path.iterdir())


# -- text files: they may survive a change, but never crash a reader ------------------------

@settings(max_examples=150, deadline=None, suppress_health_check=_FIXTURES)
@given(how=damage)
def test_damaged_scene_files_give_a_scene_error_or_a_valid_scene(tmp_path, how):
    good = Scene.paper().to_toml().encode()
    path = tmp_path / "s.toml"
    path.write_bytes(_damaged(good, how))
    try:
        scene = Scene.from_toml(path)
    except DrumctlError as exc:
        assert "s.toml" in str(exc)
    else:
        assert isinstance(scene, Scene)


@settings(max_examples=150, deadline=None, suppress_health_check=_FIXTURES)
@given(how=damage)
def test_damaged_sweep_indexes_give_a_store_error_or_an_index(tmp_path, how):
    from drumctl.sweep import _earlier_wall_times, read_index

    good = json.dumps({"kind": "sweep", "version": 1, "scene_key": "abc", "jobs": [
        {"rpm": 60.0, "key": "k60", "status": "done", "wall_time": 1.5, "summary": {"cdi": 1.0},
         "error": ""}]}, indent=1).encode()
    (tmp_path / "index.json").write_bytes(_damaged(good, how))
    try:
        data = read_index(tmp_path)
    except StoreError as exc:
        assert "index.json" in str(exc)
    else:
        assert isinstance(data["jobs"], list)
    assert isinstance(_earlier_wall_times(tmp_path), dict)  # a resumed sweep reads it so


def test_scene_show_of_a_damaged_scene_is_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_bytes(b"[drum]\ndiameter = 0.1\xff\xfe\n")
    _one_line_error(capsys, ["scene", "show", str(path)], "bad.toml")
