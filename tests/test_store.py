"""Atomic writes and the checks every drumctl file gets on reading."""

import os
import stat
from pathlib import Path

import h5py
import numpy as np
import pytest

from drumctl.errors import StoreError
from drumctl.scene import Scene, read_scene
from drumctl.store import (
    SCHEMA_VERSION,
    atomic_h5,
    atomic_write_text,
    open_h5,
    remove_temporaries,
)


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


# -- temporaries, permissions, folders -------------------------------------------------------

def _gitignore_patterns():
    lines = (Path(__file__).parents[1] / ".gitignore").read_text().splitlines()
    return [ln.strip() for ln in lines if ln.strip() and not ln.startswith("#")]


def test_temporaries_match_a_gitignore_pattern_and_never_outlive_an_interrupt(tmp_path):
    from fnmatch import fnmatch

    from drumctl.signals import Terminated
    from drumctl.store import save_figure

    seen = []

    class InterruptedFigure:
        """A figure whose saving is interrupted half-way (after noting the folder's files)."""

        def __init__(self, exc):
            self.exc = exc

        def savefig(self, path, **kwargs):
            Path(path).write_bytes(b"half a png")
            seen.extend(p.name for p in tmp_path.iterdir())
            raise self.exc

    for interrupt in (KeyboardInterrupt(), Terminated(15)):
        with pytest.raises(KeyboardInterrupt):
            with atomic_h5(tmp_path / "run.h5", "thing") as fh:
                fh["x"] = np.zeros(100)
                seen.extend(p.name for p in tmp_path.iterdir())
                raise interrupt
        with pytest.raises(KeyboardInterrupt):
            save_figure(InterruptedFigure(interrupt), tmp_path / "fig.png")
    assert len(seen) == 4 and all(name.startswith((".run.h5.", ".fig.png.")) for name in seen)
    # git matches a pattern without a slash against the base name, as fnmatch does
    patterns = [p for p in _gitignore_patterns() if "/" not in p.rstrip("/")]
    for name in seen:
        assert any(fnmatch(name, p) for p in patterns), (name, patterns)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o027, 0o640), (0o077, 0o600)])
def test_files_get_the_umask_like_any_other_program_s_files(tmp_path, umask, mode):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from drumctl.store import save_figure

    old = os.umask(umask)
    try:
        with open(tmp_path / "reference", "w"):  # what open() makes under this umask
            pass
        atomic_write_text(tmp_path / "a.txt", "x")
        with atomic_h5(tmp_path / "a.h5", "thing") as fh:
            fh["x"] = 1
        fig = plt.figure()
        save_figure(fig, tmp_path / "a.png")
        plt.close(fig)
        Scene.paper().write_toml(tmp_path / "a.toml")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "reference").stat().st_mode) == mode
    for name in ("a.txt", "a.h5", "a.png", "a.toml"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == mode, name


def test_a_missing_folder_is_made_only_below_one_that_exists(tmp_path):
    from drumctl.store import ensure_folder

    assert ensure_folder(tmp_path / "new") is True
    assert ensure_folder(tmp_path / "new") is False
    with pytest.raises(StoreError, match="nor does its parent"):
        atomic_write_text(tmp_path / "a" / "b" / "t.txt", "x")
    assert not (tmp_path / "a").exists()
    (tmp_path / "file").write_text("")
    with pytest.raises(StoreError, match="is a file, not a folder"):
        atomic_write_text(tmp_path / "file" / "t.txt", "x")
    (tmp_path / "dir.h5").mkdir()
    with pytest.raises(StoreError, match="cannot be replaced"):
        atomic_write_text(tmp_path / "dir.h5", "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.h5", "file", "new"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads and writes regardless of permissions")
def test_unwritable_folder_and_unreadable_file_are_named(tmp_path):
    good = tmp_path / "good.h5"
    with atomic_h5(good, "thing") as fh:
        fh["x"] = 1
    good.chmod(0)
    with pytest.raises(StoreError, match="cannot be read: Permission denied"):
        with open_h5(good, "thing"):
            pass
    tmp_path.chmod(0o500)
    try:
        with pytest.raises(StoreError, match="cannot write in folder"):
            atomic_write_text(tmp_path / "t.txt", "x")
    finally:
        tmp_path.chmod(0o700)


# -- the file check ---------------------------------------------------------------------------

def test_every_h5_file_carries_a_check_of_its_content(tmp_path):
    import zlib

    path = tmp_path / "a.h5"
    with atomic_h5(path, "thing") as fh:
        fh["x"] = np.arange(1000)
    data = path.read_bytes()
    head = data[:512].rstrip(b"\0")
    assert head == f"drumctl file check: crc32 {zlib.crc32(data[512:]):08x} over " \
                   f"{len(data) - 512} bytes\n".encode()
    assert h5py.File(path, "r")["x"][-1] == 999  # HDF5 itself skips the user block
    for cut, damage in ((len(data) - 1, "truncated"), (600, "truncated")):
        (tmp_path / "cut.h5").write_bytes(data[:cut])
        with pytest.raises(StoreError, match=f"cut.h5: damaged drumctl thing file: {damage}"):
            with open_h5(tmp_path / "cut.h5", "thing"):
                pass
    (tmp_path / "long.h5").write_bytes(data + b"\0")
    with pytest.raises(StoreError, match="longer than written"):
        with open_h5(tmp_path / "long.h5", "thing"):
            pass


def test_files_without_a_check_still_read_and_their_deep_damage_is_a_store_error(tmp_path):
    import re

    # drumctl before the check: a plain HDF5 file with drumctl's attributes
    legacy = tmp_path / "legacy.h5"
    with h5py.File(legacy, "w") as fh:
        fh.attrs["drumctl_kind"] = "thing"
        fh.attrs["drumctl_schema"] = 1
        fh.create_dataset("x", data=np.arange(1000.0), chunks=(10,))  # a B-tree of chunks
    with open_h5(legacy, "thing") as fh:
        assert fh["x"][-1] == 999.0
    data = legacy.read_bytes()
    trees = [m.start() for m in re.finditer(b"TREE", data)]
    assert len(trees) >= 2  # the root group's, then the chunk index's nodes
    for at, raised in ((trees[0], "KeyError"), (trees[-1], "OSError")):
        legacy.write_bytes(data[:at] + b"XXXX" + data[at + 4:])
        with pytest.raises(StoreError, match=rf"legacy.h5: damaged drumctl thing file \(while "
                                             rf"reading it: {raised}: .*B-tree signature"):
            with open_h5(legacy, "thing") as fh:
                fh["x"][()]


def test_a_killed_writers_temporaries_are_removed_and_nothing_else(tmp_path):
    # what a SIGKILL leaves: the temporaries of both naming forms, next to finished files
    stale = [tmp_path / ".seg_000.h5.1ff97e42.drumctl.tmp",
             tmp_path / ".plot.png.0a1b2c3d.drumctl.tmp.png"]
    keep = [tmp_path / "seg_000.h5", tmp_path / ".hidden", tmp_path / "notes.drumctl.tmp.txt"]
    (tmp_path / "sub").mkdir()
    keep.append(tmp_path / "sub" / ".x.h5.00000000.drumctl.tmp")  # subfolders are not touched
    for p in stale + keep:
        p.write_text("x")
    assert remove_temporaries(tmp_path) == 2
    assert not any(p.exists() for p in stale) and all(p.exists() for p in keep)
    # the names the atomic writers give their temporaries, both forms
    from drumctl.store import _temporary_sibling

    made = [_temporary_sibling(tmp_path / "a.h5"),
            _temporary_sibling(tmp_path / "b.png", keep_suffix=True)]
    assert remove_temporaries(tmp_path) == 2 and not any(p.exists() for p in made)


_INTERRUPTED_AS_THE_TEMPORARY_IS_CREATED = """
import os, sys
from drumctl.store import atomic_write_text

real_close = os.close

def close(fd):  # a stop signal handled as the temporary's open returns, before any with block
    os.close = real_close
    real_close(fd)
    raise KeyboardInterrupt

os.close = close
atomic_write_text(sys.argv[1], "text")
"""


def test_an_interrupt_between_creating_a_temporary_and_guarding_it_leaves_nothing(tmp_path):
    import subprocess
    import sys

    foreign = tmp_path / ".other.h5.0a1b2c3d.drumctl.tmp"  # another process's, being written
    foreign.write_text("x")
    proc = subprocess.run([sys.executable, "-c", _INTERRUPTED_AS_THE_TEMPORARY_IS_CREATED,
                           str(tmp_path / "out.txt")], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1])))
    assert "KeyboardInterrupt" in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [foreign.name]


def test_own_unfinished_temporaries_are_removed_and_no_one_else_s(tmp_path, monkeypatch):
    import drumctl.store as store
    from drumctl.store import remove_own_temporaries

    real_close = os.close

    def close(fd):
        monkeypatch.setattr(os, "close", real_close)
        real_close(fd)
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "close", close)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(tmp_path / "out.txt", "text")
    left = list(tmp_path.iterdir())
    assert len(left) == 1 and left[0].name.startswith(".out.txt.")  # the window is real
    inherited = tmp_path / ".parent.h5.00000000.drumctl.tmp"  # a fork's parent's
    inherited.write_text("x")
    monkeypatch.setitem(store._unfinished, inherited, os.getpid() + 1)
    assert remove_own_temporaries() == 1
    assert list(tmp_path.iterdir()) == [inherited]
    assert remove_own_temporaries() == 0
