"""The ``drumctl`` command.

Each command group lives in its own module under :mod:`drumctl.commands` with a
``register(subparsers)`` function; this module only assembles them, so ``main(argv)`` can be
called in-process (tests) and ``drumctl --help`` imports nothing heavy (no numba compile).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import sys
import warnings

from drumctl import __version__
from drumctl.errors import DrumctlError
from drumctl.signals import Terminated, stop_on_signals

# Command modules, in the order --help lists them.
COMMAND_MODULES = (
    "drumctl.commands.quickstart",
    "drumctl.commands.scene",
    "drumctl.commands.simulate",
    "drumctl.commands.sweep",
    "drumctl.commands.export",
    "drumctl.commands.movie",
    "drumctl.commands.surrogate",
    "drumctl.commands.identify",
    "drumctl.commands.schedule",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="drumctl",
        description="Make a rotating drum steerable: DEM -> Markov operator P per speed -> "
                    "analysis -> speed-scheduled surrogate -> speed schedules.",
        epilog="Run 'drumctl COMMAND --help' for the options of one command.",
    )
    parser.add_argument("--version", action="version", version=f"drumctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0 ok, 1 drumctl error, 2 usage, 130 Ctrl-C, 128 + N when stopped by signal N (143 for
    SIGTERM, 129 for SIGHUP). SIGTERM and SIGHUP stop a command as Ctrl-C does: at a safe point,
    finished files kept, temporaries removed.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        with stop_on_signals(), _one_line_warnings():
            return int(args.func(args) or 0)
    except DrumctlError as exc:
        print(f"drumctl {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except Terminated as exc:
        print(f"drumctl {args.command}: stopped by {exc.name}; finished files are kept, "
              "temporary files removed", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print(f"drumctl {args.command}: interrupted; finished files are kept, temporary files "
              "removed", file=sys.stderr)
        return 130


@contextlib.contextmanager
def _one_line_warnings():
    """Within the block, warnings print as ``drumctl: warning: MESSAGE`` (no source line)."""
    previous = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"drumctl: warning: {' '.join(str(message).split())}",
              file=sys.stderr if file is None else file)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = previous


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
