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
