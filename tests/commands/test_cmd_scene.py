"""drumctl scene new|show, in-process."""

from drumctl.cli import main
from drumctl.scene import Scene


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


def test_scene_new_makes_a_folder_only_below_one_that_exists(tmp_path, capsys):
    assert main(["scene", "new", str(tmp_path / "new" / "d.toml")]) == 0
    assert capsys.readouterr().out.splitlines()[0] == f"drumctl: created folder {tmp_path / 'new'}"
    assert main(["scene", "new", str(tmp_path / "a" / "b" / "d.toml")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nor does its parent" in err and str(tmp_path / "a") in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new"]
    assert main(["scene", "new", str(tmp_path / "new" / "d.toml"), "--force"]) == 0
