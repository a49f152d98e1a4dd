"""Atomic writes and the checks every drumctl file gets on reading."""

import h5py
import numpy as np
import pytest

from drumctl.errors import StoreError
from drumctl.scene import Scene, read_scene
from drumctl.store import SCHEMA_VERSION, atomic_h5, atomic_write_text, open_h5


def test_atomic_h5_round_trip_with_scene(tmp_path):
    scene = Scene.paper().updated(run={"rpm": 99.0})
    with atomic_h5(tmp_path / "a.h5", "thing", scene=scene) as fh:
        fh["x"] = np.arange(3)
    with open_h5(tmp_path / "a.h5", "thing") as fh:
        assert list(fh["x"][()]) == [0, 1, 2]
        assert read_scene(fh) == scene


def test_failed_write_leaves_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "a.h5"
    with atomic_h5(target, "thing") as fh:
        fh["x"] = 1
    with pytest.raises(RuntimeError):
        with atomic_h5(target, "thing") as fh:
            fh["x"] = 2
            raise RuntimeError("crash mid-write")
    with open_h5(target, "thing") as fh:
        assert fh["x"][()] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.h5"]


def test_atomic_text(tmp_path):
    p = atomic_write_text(tmp_path / "sub" / "t.txt", "hello")
    assert p.read_text() == "hello"


def test_missing_corrupt_truncated_foreign_future(tmp_path):
    with pytest.raises(StoreError, match="no such file"):
        with open_h5(tmp_path / "none.h5", "thing"):
            pass
    (tmp_path / "junk.h5").write_bytes(b"not hdf5 at all" * 10)
    with pytest.raises(StoreError, match="truncated or corrupt"):
        with open_h5(tmp_path / "junk.h5", "thing"):
            pass
    good = tmp_path / "good.h5"
    with atomic_h5(good, "thing") as fh:
        fh["x"] = np.zeros(10000)
    data = good.read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 3])
    with pytest.raises(StoreError):
        with open_h5(tmp_path / "cut.h5", "thing") as fh:
            fh["x"][()]
    with h5py.File(tmp_path / "plain.h5", "w") as fh:
        fh["x"] = 1
    with pytest.raises(StoreError, match="not a drumctl file"):
        with open_h5(tmp_path / "plain.h5", "thing"):
            pass
    with pytest.raises(StoreError, match="holds a drumctl 'thing'"):
        with open_h5(good, "other"):
            pass
    with atomic_h5(tmp_path / "future.h5", "thing") as fh:
        fh.attrs["drumctl_schema"] = SCHEMA_VERSION + 1
    with pytest.raises(StoreError, match="newer"):
        with open_h5(tmp_path / "future.h5", "thing"):
            pass
