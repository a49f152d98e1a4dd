"""Files: atomic writes and the versioned HDF5 layout shared by every drumctl file.

Every drumctl HDF5 file carries two root attributes: ``drumctl_kind`` (what the file holds:
``"trajectory"``, ``"transition_model"``, ``"surrogate"``, ...) and ``drumctl_schema`` (an
integer, :data:`SCHEMA_VERSION`). A scene used to make the data is stored beside it as TOML text
in the root attribute ``scene_toml``.

Files are always written to a temporary file in the target folder and moved into place with
:func:`os.replace`, so a crash at any moment leaves either the old file or the complete new one,
never a half-written file that reads as complete.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import numpy as np

from drumctl.errors import StoreError

SCHEMA_VERSION = 1
"""The HDF5 layout version this drumctl writes; it reads this version and older ones."""


def _temporary_sibling(path: Path, keep_suffix: bool = False) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = ".tmp" + (path.suffix if keep_suffix else "")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    return Path(tmp)


@contextlib.contextmanager
def _atomic_path(path: Path, keep_suffix: bool = False):
    """Yield a temporary sibling of ``path``; on success flush it to disk and move it into
    place, on any failure remove it."""
    tmp = _temporary_sibling(path, keep_suffix)
    try:
        yield tmp
        with open(tmp, "rb+") as raw:
            os.fsync(raw.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_path(path: str | Path):
    """A context manager yielding a temporary file name beside ``path`` that ends like ``path``.

    For writers that take a file name and choose the format by its suffix (Pillow, ffmpeg):
    what they write there moves to ``path`` when the block succeeds and is removed when it
    fails, like every other drumctl file.
    """
    return _atomic_path(Path(path), keep_suffix=True)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    path = Path(path)
    with _atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


@contextlib.contextmanager
def atomic_h5(path: str | Path, kind: str, *, scene=None):
    """Open a new HDF5 file for writing that appears at ``path`` only when the block succeeds.

    Parameters
    ----------
    path : path-like
        Final location. An existing file there is replaced only on success.
    kind : str
        Value of the ``drumctl_kind`` root attribute.
    scene : Scene, optional
        Stored beside the data as TOML text.

    Yields
    ------
    h5py.File
        The open temporary file.
    """
    import h5py

    path = Path(path)
    with _atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as fh:
            fh.attrs["drumctl_kind"] = kind
            fh.attrs["drumctl_schema"] = SCHEMA_VERSION
            if scene is not None:
                fh.attrs["scene_toml"] = scene.to_toml()
            yield fh


@contextlib.contextmanager
def open_h5(path: str | Path, kind: str | tuple[str, ...]):
    """Open a drumctl HDF5 file for reading after checking what it is.

    Raises
    ------
    StoreError
        If the file is missing, is not HDF5 (corrupt or truncated), is not a drumctl file, holds
        another kind of data, or was written by a newer schema than this drumctl reads.
    """
    import h5py

    path = Path(path)
    kinds = (kind,) if isinstance(kind, str) else tuple(kind)
    if not path.exists():
        raise StoreError(f"{path}: no such file")
    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        size = path.stat().st_size
        raise StoreError(f"{path}: not a readable HDF5 file ({size} bytes; truncated or "
                         f"corrupt): {exc}") from None
    try:
        found_kind = _attr_str(fh, "drumctl_kind")
        if found_kind is None:
            raise StoreError(f"{path}: an HDF5 file but not a drumctl file (no 'drumctl_kind' "
                             "attribute)")
        if found_kind not in kinds:
            raise StoreError(f"{path}: holds a drumctl {found_kind!r}, but a "
                             f"{' or '.join(map(repr, kinds))} is required here")
        schema = int(fh.attrs.get("drumctl_schema", -1))
        if schema > SCHEMA_VERSION:
            raise StoreError(f"{path}: written with drumctl file schema {schema}, newer than "
                             f"this drumctl reads (schema {SCHEMA_VERSION}); upgrade drumctl")
        if schema < 1:
            raise StoreError(f"{path}: invalid drumctl_schema attribute {schema}")
        yield fh
    except (KeyError, ValueError) as exc:
        raise StoreError(f"{path}: damaged drumctl {kinds[0]} file: {exc}") from None
    finally:
        fh.close()


def read_scene(fh):
    """The Scene stored in an open drumctl file, or None."""
    text = _attr_str(fh, "scene_toml")
    if text is None:
        return None
    from drumctl.scene import Scene

    return Scene.from_toml_string(text, source=f"{fh.filename}:scene_toml")


def _attr_str(fh, name: str) -> str | None:
    value = fh.attrs.get(name)
    return None if value is None else attr_text(value)


def attr_text(value) -> str:
    """An HDF5 attribute as text (h5py returns bytes or str depending on how it was written)."""
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def attr_value(value):
    """An HDF5 attribute as a plain Python value: numpy scalars unwrapped, bytes decoded."""
    if isinstance(value, np.generic):
        return value.item()
    return attr_text(value) if isinstance(value, bytes) else value


def read_meta(fh) -> dict:
    """The ``meta_<key>`` attributes of an open drumctl file, as ``{key: value}``."""
    return {k[5:]: attr_value(v) for k, v in fh.attrs.items() if k.startswith("meta_")}


def save_figure(fig, path: str | Path, **kwargs) -> Path:
    """Save a matplotlib figure atomically (the format follows the suffix of ``path``)."""
    path = Path(path)
    with _atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **kwargs)
    return path
