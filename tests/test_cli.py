"""The drumctl command, run in-process."""

import pytest

from drumctl.cli import main
from drumctl.scene import Scene


def test_help_and_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    assert "scene" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--version"])
    assert "drumctl 0." in capsys.readouterr().out


def test_scene_new_and_show(tmp_path, capsys):
    path = tmp_path / "d.toml"
    assert main(["scene", "new", str(path)]) == 0
    assert Scene.from_toml(path) == Scene.paper()
    assert main(["scene", "new", str(path)]) == 1
    assert "--force" in capsys.readouterr().err
    assert main(["scene", "show", str(path)]) == 0
    out = capsys.readouterr().out
    assert "derived.rayleigh_time_step" in out and "28888" in out


def test_scene_show_bad_file_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[material]\npoisson_ratio = 0.7\n")
    assert main(["scene", "show", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "poisson_ratio" in err and "0.7" in err


def test_package_exports_load_lazily():
    import subprocess
    import sys

    code = ("import sys, drumctl; assert 'numba' not in sys.modules; "
            "drumctl.TransitionModel; drumctl.SpeedScheduledModel; drumctl.CellGrid")
    subprocess.run([sys.executable, "-c", code], check=True)
