"""SIGTERM and SIGHUP take the path of Ctrl-C; the command says so in one line."""

import os
import signal
import warnings

import pytest

from drumctl.cli import main
from drumctl.signals import Terminated, raise_if_stopped, stop_on_signals


@pytest.mark.parametrize("sig, status", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_a_stop_signal_raises_terminated_once_and_the_old_handler_returns(sig, status):
    before = signal.getsignal(sig)
    with pytest.raises(Terminated) as info:
        with stop_on_signals():
            os.kill(os.getpid(), sig)
            for _ in range(10**6):  # the handler runs between bytecodes
                pass
    assert isinstance(info.value, KeyboardInterrupt)
    assert (info.value.signum, info.value.exit_status, info.value.name) == (
        sig, status, signal.Signals(sig).name)
    assert signal.getsignal(sig) is before
    raise_if_stopped()  # outside the block nothing is pending


def test_a_second_signal_during_clean_up_is_ignored():
    cleaned = []
    with pytest.raises(Terminated):
        with stop_on_signals():
            try:
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(10**6):
                    pass
            finally:
                os.kill(os.getpid(), signal.SIGTERM)  # a second one while cleaning up
                for _ in range(10**5):
                    pass
                cleaned.append(True)
    assert cleaned == [True]


def test_a_signal_whose_exception_python_swallowed_stops_at_the_next_safe_point(monkeypatch):
    import sys

    reached = []
    recorder = lambda u: reached.append(u.exc_type)  # noqa: E731
    monkeypatch.setattr(sys, "unraisablehook", recorder)

    class Collected:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)  # handled inside __del__: swallowed
            for _ in range(10**5):
                pass

    class Broken:
        def __del__(self):
            raise ValueError("not a stop")

    with stop_on_signals():
        Collected()  # deleted at once; its Terminated is dropped, not printed as a traceback
        assert reached == []
        Broken()  # any other lost exception still reaches the previous hook
        assert reached == [ValueError]
        with pytest.raises(Terminated):
            raise_if_stopped()
    assert sys.unraisablehook is recorder


def test_the_command_exits_with_128_plus_the_signal_and_one_line(monkeypatch, capsys):
    import drumctl.commands.scene as scene_command

    def stopped(args):
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(10**7):
            pass
        raise AssertionError("not stopped")

    monkeypatch.setattr(scene_command, "_show", stopped)
    assert main(["scene", "show"]) == 143
    assert capsys.readouterr().err.splitlines() == [
        "drumctl scene: stopped by SIGTERM; finished files are kept, temporary files removed"]
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_warnings_print_as_one_drumctl_line_and_only_inside_the_command(tmp_path, capsys):
    from drumctl.scene import Scene

    risky = tmp_path / "risky.toml"
    Scene.paper().updated(run={"time_step_fraction": 0.7}).write_toml(risky)
    before = warnings.showwarning
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert main(["scene", "show", str(risky)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("drumctl: warning: [run] time_step = "), err
    assert "Rayleigh" in err[0] and ".py" not in err[0]
    assert warnings.showwarning is before
