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
import signal
import threading

STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP")
                     if hasattr(signal, name))
"""The signals :func:`stop_on_signals` turns into :class:`Terminated`."""


class Terminated(KeyboardInterrupt):
    """The process was asked to stop by a signal.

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
    """
    global _received
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, lambda signum, frame: _stop(signum)) for s in signals}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        _received = None


_job_running = False


def stop_worker_on_signals() -> None:
    """Initializer of a pool's worker process: SIGINT, SIGTERM and SIGHUP end the running job.

    While :func:`call_in_worker` runs a job, the signal raises ``KeyboardInterrupt`` (SIGINT)
    or :class:`Terminated` inside it, so the job's temporaries are removed as for Ctrl-C and
    the interrupt is the job's result. An idle worker ignores the signal: the pool's shutdown
    ends it normally (its parent, which stops the pool, kills what is left after a grace time).
    """
    def handler(signum, frame):
        if _job_running:
            _stop(signum)

    for s in (signal.SIGINT, *STOP_SIGNALS):
        signal.signal(s, handler)


def call_in_worker(fn, *args):
    """Run ``fn(*args)`` in a worker set up by :func:`stop_worker_on_signals`."""
    global _job_running
    _job_running = True
    try:
        return fn(*args)
    finally:
        _job_running = False
