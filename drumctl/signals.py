"""Stopping on request: SIGTERM and SIGHUP take the path Ctrl-C takes.

Batch systems stop a job with SIGTERM (SLURM's ``scancel``, ``timeout``) and a closed terminal
sends SIGHUP; their default action kills the process at once, leaving temporary files behind and
saying nothing. Inside :func:`stop_on_signals` they raise :class:`Terminated`, a
``KeyboardInterrupt``, so every clean-up written for Ctrl-C (temporary files removed, finished
files kept, sweep workers stopped) runs for them too.

Worker processes of a sweep use :func:`stop_worker_on_signals` and :func:`call_in_worker`: a
signal ends the running job the same way (its temporaries removed).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading

STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP")
                     if hasattr(signal, name))
"""The signals :func:`stop_on_signals` turns into :class:`Terminated`."""


class Terminated(KeyboardInterrupt):
    """The process was asked to stop by a signal.

    Parameters
    ----------
    signum : int
        The signal's number.

    Attributes
    ----------
    signum : int
    name : str
        e.g. ``"SIGTERM"``.
    exit_status : int
        ``128 + signum``, the shell's convention for a process ended by that signal.
    """

    def __init__(self, signum: int):
        self.signum = int(signum)
        self.name = signal.Signals(self.signum).name
        self.exit_status = 128 + self.signum
        super().__init__(self.name)

    def __reduce__(self):  # a worker's interrupt travels back to its parent pickled
        return Terminated, (self.signum,)


_received: int | None = None  # the signal being acted on, until its block ends


def _stop(signum: int):
    global _received
    if _received is None:
        _received = signum
        raise KeyboardInterrupt if signum == signal.SIGINT else Terminated(signum)
    # a second signal while the first one's clean-up runs: let it finish


def _quiet_unraisable(previous):
    """A ``sys.unraisablehook`` that drops the interrupt of a stop signal lost in a
    ``__del__`` method or weakref callback (:func:`raise_if_stopped` raises it again at the
    next safe point; printing it would only show a traceback of the clean-up), and hands
    anything else to ``previous``."""
    def hook(unraisable):
        if _received is not None and isinstance(unraisable.exc_value, KeyboardInterrupt):
            return
        previous(unraisable)
    return hook


def raise_if_stopped() -> None:
    """Raise the interrupt again if a signal arrived but its exception was lost.

    Python swallows an exception raised while a ``__del__`` method or weakref callback runs
    (it prints "Exception ignored in ..."); long loops call this at their safe points (the DEM
    after each sample, a sweep job between segments) so such a signal still stops them.
    """
    if _received is not None:
        raise KeyboardInterrupt if _received == signal.SIGINT else Terminated(_received)


@contextlib.contextmanager
def stop_on_signals(signals=STOP_SIGNALS):
    """Within the block, the given signals raise :class:`Terminated` in the main thread.

    Only the first signal raises; later ones are ignored while its clean-up runs (a batch
    system that loses patience follows up with SIGKILL). The previous handlers come back when
    the block ends. Outside the main thread (where Python cannot set handlers) this does
    nothing.

    Parameters
    ----------
    signals : sequence of int
        The signals (default :data:`STOP_SIGNALS`).
    """
    global _received
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, lambda signum, frame: _stop(signum)) for s in signals}
    unraisable = sys.unraisablehook
    sys.unraisablehook = _quiet_unraisable(unraisable)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        sys.unraisablehook = unraisable
        _received = None


_job_running = False
_parent_pid: int | None = None
_PR_SET_PDEATHSIG = 1  # prctl option: the signal this process gets when its parent dies


def stop_worker_on_signals() -> None:
    """Initializer of a pool's worker process: SIGINT, SIGTERM and SIGHUP end the running job.

    While :func:`call_in_worker` runs a job, the signal raises ``KeyboardInterrupt`` (SIGINT)
    or :class:`Terminated` inside it, so the job's temporaries are removed as for Ctrl-C and
    the interrupt is the job's result. An idle worker ignores the signal: the pool's shutdown
    ends it normally (its parent, which stops the pool, kills what is left after a grace time).
    On Linux the worker also gets SIGTERM when its parent dies (even by SIGKILL), so it never
    computes on as an orphan; without a parent to report to, it exits once the job unwound.
    """
    global _parent_pid
    _parent_pid = os.getppid()
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
        except (OSError, AttributeError):  # no prctl: orphans finish their job, then exit
            pass

    def handler(signum, frame):
        if _job_running:
            _stop(signum)
        elif _orphaned():
            os._exit(128 + signum)

    for s in (signal.SIGINT, *STOP_SIGNALS):
        signal.signal(s, handler)
    sys.unraisablehook = _quiet_unraisable(sys.unraisablehook)
    if _orphaned():  # the parent died before the death signal was set up
        os._exit(128 + signal.SIGTERM)


def _orphaned() -> bool:
    return _parent_pid is not None and os.getppid() != _parent_pid


def call_in_worker(fn, *args):
    """Run ``fn(*args)`` in a worker set up by :func:`stop_worker_on_signals`.

    Parameters
    ----------
    fn : callable
        The job.
    *args
        Its arguments.
    """
    global _job_running
    _job_running = True
    try:
        return fn(*args)
    except KeyboardInterrupt as exc:
        if _orphaned():  # nobody to report to: end here, the job's files cleaned up
            os._exit(getattr(exc, "exit_status", 128 + signal.SIGINT))
        raise
    finally:
        _job_running = False
