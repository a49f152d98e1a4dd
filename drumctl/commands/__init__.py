"""Command modules of the ``drumctl`` CLI; each has ``register(subparsers)``.

The helpers here give every command that writes the same rules: an existing output file is
replaced only with ``--force``; a missing output folder is created only below a folder that
exists, and the command says so.
"""

from __future__ import annotations

import contextlib
import re
from pathlib import Path

from drumctl.errors import SceneError, StoreError, ValidationError


def add_force(parser) -> None:
    """Add ``--force`` (replace existing output files) to a command's parser."""
    parser.add_argument("--force", action="store_true",
                        help="replace output files that exist (default: refuse)")


def prepare_outputs(outputs, force: bool) -> None:
    """Check the output files of a command before it starts working.

    Parameters
    ----------
    outputs : iterable of (str, Path or None)
        ``(flag, path)`` of every file the command may write; ``None`` paths are skipped.
    force : bool
        The command's ``--force``.

    Raises
    ------
    ValidationError
        If a path is a folder, or exists without ``force``.
    StoreError
        If its folder is missing and cannot be created (see :func:`prepare_folder`).
    """
    outputs = [(flag, Path(path)) for flag, path in outputs if path is not None]
    for flag, path in outputs:
        if path.is_dir():
            raise ValidationError(f"{flag} {path}: a folder exists there; give a file name")
        if path.exists() and not force:
            raise ValidationError(f"{path} exists; pass --force to overwrite it")
    for flag, path in outputs:
        prepare_folder(path.parent, flag)


def prepare_folder(folder: Path, flag: str) -> Path:
    """Make sure an output folder exists, creating it only below an existing folder (and saying
    so on stdout); returns it."""
    from drumctl.store import ensure_folder

    try:
        created = ensure_folder(folder)
    except StoreError as exc:
        raise StoreError(f"{flag}: {exc}") from None
    if created:
        print(f"drumctl: created folder {folder}")
    return folder


@contextlib.contextmanager
def flag_names(**flags: str):
    """Within the block, library errors name the command's flags instead of keywords.

    Library messages begin ``name = value ...`` and refer to other keywords as ``name=value``
    (see :mod:`drumctl.errors`); ``flag_names(horizon="--horizon", clamp="--clamp")`` turns
    ``horizon = 0 is not allowed`` into ``--horizon 0 is not allowed`` and ``pass clamp=True``
    into ``pass --clamp``. Other errors pass unchanged.
    """
    try:
        yield
    except (ValidationError, SceneError) as exc:
        text = str(exc)
        for name, flag in flags.items():
            key = re.escape(name)
            text = re.sub(rf"^{key}( =)? ", f"{flag} ", text)
            text = re.sub(rf"\b{key}=True\b", flag, text)
            text = re.sub(rf"\b{key}=", f"{flag} ", text)
        if text == str(exc):
            raise
        raise type(exc)(text) from None


def check_speeds(scene, speeds, flag: str) -> None:
    """Refuse drum speeds that are not finite and positive, or too fast to sample (see
    :meth:`drumctl.scene.Scene.check_sampling`), naming the command's flag."""
    for rpm in speeds:
        if not 0.0 < rpm < float("inf"):
            raise ValidationError(f"{flag}: {rpm:g} rpm is not allowed: drum speeds must be "
                                  "finite and > 0")
        scene.check_sampling(rpm, rpm_name=flag, exc=ValidationError)
