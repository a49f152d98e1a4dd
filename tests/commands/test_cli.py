"""The drumctl command, run in-process."""

import pytest

from drumctl.cli import main


def test_help_and_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    assert "scene" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--version"])
    assert "drumctl 0." in capsys.readouterr().out
