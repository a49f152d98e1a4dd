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


def test_scene_new_makes_a_folder_only_below_one_that_exists(tmp_path, capsys):
    assert main(["scene", "new", str(tmp_path / "new" / "d.toml")]) == 0
    assert capsys.readouterr().out.splitlines()[0] == f"drumctl: created folder {tmp_path / 'new'}"
    assert main(["scene", "new", str(tmp_path / "a" / "b" / "d.toml")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nor does its parent" in err and str(tmp_path / "a") in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new"]
    assert main(["scene", "new", str(tmp_path / "new" / "d.toml"), "--force"]) == 0


def test_surrogate_build_help_names_commands_that_exist(capsys):
    with pytest.raises(SystemExit):
        main(["surrogate", "build", "--help"])
    text = capsys.readouterr().out
    assert "drumctl markov" not in text and "drumctl identify" in text


def test_every_command_that_writes_has_force():
    from drumctl.cli import build_parser

    parser = build_parser()
    for argv in (["scene", "new"], ["simulate"], ["export", "liggghts"], ["surrogate", "build"],
                 ["surrogate", "simulate"], ["identify"], ["analyze"], ["schedule"]):
        sub = parser
        for word in argv:
            sub = next(a for a in sub._actions if a.dest in ("command", "scene_command",
                                                             "export_target",
                                                             "surrogate_command")
                       and word in a.choices).choices[word]
        assert "--force" in sub._option_string_actions, argv
