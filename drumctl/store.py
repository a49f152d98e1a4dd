"""Files: atomic writes and the versioned HDF5 layout shared by every drumctl file.

Every drumctl HDF5 file carries two root attributes: ``drumctl_kind`` (what the file holds:
``"trajectory"``, ``"transition_model"``, ``"surrogate"``, ...) and ``drumctl_schema`` (an
integer, :data:`SCHEMA_VERSION`). A scene used to make the data is stored beside it as TOML text
in the root attribute ``scene_toml``.

Files are always written to a temporary file in the target folder and moved into place with
:func:`os.replace`, so a crash at any moment leaves either the old file or the complete new one,
never a half-written file that reads as complete. Temporaries are named
``.NAME.<random>.drumctl.tmp``, or ``.NAME.<random>.drumctl.tmp.EXT`` for writers that choose
the format by the suffix (one ``.gitignore`` pattern: ``*.drumctl.tmp*``); they are created
with the process umask applied, so finished files get the permissions any other program's
files get (``0644`` under umask ``022``).

A stop signal can land between the moment a temporary is created and the moment the block that
removes it on failure is entered; every temporary this process created and has neither moved nor
removed is therefore also removed when the process exits (:func:`remove_own_temporaries`).

HDF5 files begin with a 512-byte user block (ignored by HDF5 and h5py) holding a CRC-32 of the
rest of the file. Readers check it before HDF5 parses anything: HDF5 itself can crash or loop
on a damaged file, and cannot tell a flipped byte of data from a real value.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import re
import secrets
import zlib
from pathlib import Path

import numpy as np

from drumctl.errors import DrumctlError, StoreError

SCHEMA_VERSION = 1
"""The HDF5 layout version this drumctl writes; it reads this version and older ones."""

TEMPORARY_SUFFIX = ".drumctl.tmp"
"""Every temporary file drumctl writes ends so, or so plus the final file's suffix
(``.gitignore``: ``*.drumctl.tmp*``)."""

USERBLOCK_SIZE = 512
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_CHECK = re.compile(rb"drumctl file check: crc32 ([0-9a-f]{8}) over ([0-9]+) bytes\n")


def ensure_folder(folder: str | Path) -> bool:
    """Make sure ``folder`` exists, creating it only below a folder that exists.

    Parameters
    ----------
    folder : path-like
        The folder.

    Returns
    -------
    bool
        True when the folder was created (callers on the command line say so).

    Raises
    ------
    StoreError
        If the folder is missing and so is its parent (a typo should not make a tree of
        folders), if it is a file, or if it cannot be created.
    """
    folder = Path(folder)
    if folder.is_dir():
        return False
    if folder.exists():
        raise StoreError(f"{folder} is a file, not a folder")
    parent = folder.parent
    if not parent.is_dir():
        raise StoreError(f"folder {folder} does not exist, nor does its parent {parent}; "
                         "create it first")
    try:
        folder.mkdir()
    except FileExistsError:
        return False  # made by someone else meanwhile
    except OSError as exc:
        raise StoreError(f"cannot create folder {folder}: {exc.strerror}") from None
    return True


_unfinished: dict[Path, int] = {}
"""Temporaries created and not yet moved into place or removed, each with the id of the
process that created it (a forked child inherits the dict but must not touch its parent's)."""


def _temporary_sibling(path: Path, keep_suffix: bool = False) -> Path:
    ensure_folder(path.parent)
    ending = TEMPORARY_SUFFIX + (path.suffix if keep_suffix else "")
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}{ending}")
        # registered before it exists: an interrupt right after the open still finds it
        _unfinished[tmp] = os.getpid()
        try:
            # mode 0o666: the kernel applies the umask, which no thread can change under us
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            del _unfinished[tmp]
            continue
        except OSError as exc:
            del _unfinished[tmp]
            raise StoreError(f"{path}: cannot write in folder {path.parent}: "
                             f"{exc.strerror}") from None
        os.close(fd)
        return tmp


@contextlib.contextmanager
def _atomic_path(path: Path, keep_suffix: bool = False):
    """Yield a temporary sibling of ``path``; on success flush it to disk and move it into
    place, on any failure (an interrupt included) remove it."""
    tmp = _temporary_sibling(path, keep_suffix)
    try:
        yield tmp
        with open(tmp, "rb+") as raw:
            os.fsync(raw.fileno())
        try:
            os.replace(tmp, path)
        except OSError as exc:
            raise StoreError(f"{path}: cannot be replaced: {exc.strerror}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        _unfinished.pop(tmp, None)


def remove_own_temporaries() -> int:
    """Remove the temporaries this process created and has neither moved into place nor
    removed.

    Runs when the process exits; a worker process that outlives an interrupted job calls it
    once the job has unwound. Without it a stop signal that arrives between a temporary's
    creation and the ``with`` block that removes it on failure would leave it behind.

    Returns
    -------
    int
        How many were removed.
    """
    pid, removed = os.getpid(), 0
    for tmp, owner in list(_unfinished.items()):
        if owner == pid:
            with contextlib.suppress(OSError):
                tmp.unlink()
                removed += 1
            _unfinished.pop(tmp, None)
    return removed


atexit.register(remove_own_temporaries)


def remove_temporaries(folder: str | Path) -> int:
    """Remove the temporaries that killed writers left in ``folder`` (not in its subfolders).

    Only for a folder that one process writes at a time, such as a sweep job's own folder: a
    temporary there belongs to a run that was killed before it could clean up (SIGKILL, a
    crash), since a live writer removes its own.

    Parameters
    ----------
    folder : path-like
        The folder.

    Returns
    -------
    int
        How many were removed.
    """
    removed = 0
    for tmp in Path(folder).glob(f".*{TEMPORARY_SUFFIX}*"):
        if tmp.is_file():
            tmp.unlink(missing_ok=True)
            removed += 1
    return removed


def atomic_path(path: str | Path):
    """A context manager yielding a temporary file name beside ``path`` that ends like ``path``.

    For writers that take a file name and choose the format by its suffix (Pillow, ffmpeg):
    what they write there moves to ``path`` when the block succeeds and is removed when it
    fails, like every other drumctl file.

    Parameters
    ----------
    path : path-like
        The file.
    """
    return _atomic_path(Path(path), keep_suffix=True)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns the path.

    Parameters
    ----------
    path : path-like
        The file.
    text : str
        Its content (UTF-8).
    """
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
        Stored beside the data as TOML text (anything with a ``to_toml()``: this module
        imports no domain object; :func:`drumctl.scene.read_scene` reads it back).

    Yields
    ------
    h5py.File
        The open temporary file.
    """
    import h5py

    path = Path(path)
    with _atomic_path(path) as tmp:
        with h5py.File(tmp, "w", userblock_size=USERBLOCK_SIZE) as fh:
            fh.attrs["drumctl_kind"] = kind
            fh.attrs["drumctl_schema"] = SCHEMA_VERSION
            if scene is not None:
                fh.attrs["scene_toml"] = scene.to_toml()
            yield fh
        _write_check(tmp)


def _crc_after_userblock(raw) -> tuple[int, int]:
    """CRC-32 and length of what follows the user block of an open binary file."""
    raw.seek(USERBLOCK_SIZE)
    crc, size = 0, 0
    while chunk := raw.read(1 << 20):
        crc = zlib.crc32(chunk, crc)
        size += len(chunk)
    return crc, size


def _check_block(crc: int, size: int) -> bytes:
    line = f"drumctl file check: crc32 {crc:08x} over {size} bytes\n".encode()
    return line.ljust(USERBLOCK_SIZE, b"\0")


def _write_check(path: Path) -> None:
    with open(path, "rb+") as raw:
        block = _check_block(*_crc_after_userblock(raw))
        raw.seek(0)
        raw.write(block)


def _verify_check(path: Path, what: str) -> None:
    """Raise StoreError unless the file's check block matches its content.

    Files written before drumctl kept a check (HDF5 signature at byte 0) pass unchecked.
    """
    try:
        with open(path, "rb") as raw:
            block = raw.read(USERBLOCK_SIZE)
            if block.startswith(_HDF5_SIGNATURE):
                return
            match = _CHECK.match(block)
            if match is None or block != _check_block(int(match[1], 16), int(match[2])):
                raise StoreError(f"{path}: not a readable HDF5 file ({path.stat().st_size} "
                                 "bytes; truncated or corrupt): it starts with neither a "
                                 f"drumctl file check nor HDF5's signature (a {what} was "
                                 "expected)")
            crc, size = _crc_after_userblock(raw)
    except OSError as exc:
        if isinstance(exc, StoreError):
            raise
        raise StoreError(f"{path}: cannot be read: {exc.strerror}") from None
    want = int(match[2])
    if size != want:
        state = "truncated" if size < want else "longer than written"
        raise StoreError(f"{path}: damaged drumctl {what} file: {state} ({size + USERBLOCK_SIZE}"
                         f" bytes; {want + USERBLOCK_SIZE} were written)")
    if crc != int(match[1], 16):
        raise StoreError(f"{path}: damaged drumctl {what} file: its content does not match "
                         "the check written with it (corrupted on disk or in transfer)")


@contextlib.contextmanager
def open_h5(path: str | Path, kind: str | tuple[str, ...]):
    """Open a drumctl HDF5 file for reading after checking what it is.

    Every error that reading the file raises inside the block (h5py's ``OSError``, a missing
    dataset's ``KeyError``, a ``ValueError`` from malformed content) becomes a
    :class:`StoreError` naming the file and the kind being read.

    Parameters
    ----------
    path : path-like
        The file.
    kind : str or tuple of str
        The ``drumctl_kind`` (or kinds) accepted.

    Raises
    ------
    StoreError
        If the file is missing or unreadable, damaged (its check fails: truncated or
        corrupted), not HDF5, not a drumctl file, holds another kind of data, or was written by
        a newer schema than this drumctl reads.
    """
    import h5py

    path = Path(path)
    kinds = (kind,) if isinstance(kind, str) else tuple(kind)
    what = " or ".join(kinds)
    if not path.exists():
        raise StoreError(f"{path}: no such file")
    _verify_check(path, what)
    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        size = path.stat().st_size
        raise StoreError(f"{path}: not a readable HDF5 file ({size} bytes; truncated or "
                         f"corrupt): {exc}") from None
    try:
        found_kind = read_attr_text(fh, "drumctl_kind")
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
    except DrumctlError:
        raise  # the reader's own message (or a bad argument of the caller) stands
    except (OSError, KeyError, ValueError) as exc:
        raise StoreError(f"{path}: damaged drumctl {what} file (while reading it: "
                         f"{type(exc).__name__}: {exc})") from None
    finally:
        fh.close()


def read_attr_text(fh, name: str) -> str | None:
    """The text of the root attribute ``name`` of an open drumctl file, or None.

    Parameters
    ----------
    fh : h5py.File
        An open file.
    name : str
        The attribute.
    """
    value = fh.attrs.get(name)
    return None if value is None else attr_text(value)


def attr_text(value) -> str:
    """An HDF5 attribute as text (h5py returns bytes or str depending on how it was written).

    Parameters
    ----------
    value : bytes or str
        An attribute value.
    """
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def attr_value(value):
    """An HDF5 attribute as a plain Python value: numpy scalars unwrapped, bytes decoded.

    Parameters
    ----------
    value : object
        An attribute value.
    """
    if isinstance(value, np.generic):
        return value.item()
    return attr_text(value) if isinstance(value, bytes) else value


def read_meta(fh) -> dict:
    """The ``meta_<key>`` attributes of an open drumctl file, as ``{key: value}``.

    Parameters
    ----------
    fh : h5py.File
        An open drumctl file.
    """
    return {k[5:]: attr_value(v) for k, v in fh.attrs.items() if k.startswith("meta_")}


def save_figure(fig, path: str | Path, **kwargs) -> Path:
    """Save a matplotlib figure atomically (the format follows the suffix of ``path``).

    Parameters
    ----------
    fig : Figure
        The figure.
    path : path-like
        The image file.
    **kwargs
        Passed to ``fig.savefig``.
    """
    path = Path(path)
    with _atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **kwargs)
    return path
