"""drumctl export liggghts, in-process."""

from drumctl.cli import main


def test_cli_writes_case(tmp_path, capsys):
    assert main(["export", "liggghts", "-o", str(tmp_path), "--rpm", "60"]) == 0
    assert (tmp_path / "in.drum").exists() and (tmp_path / "drum.stl").exists()
    assert (tmp_path / "caps.stl").exists()
    assert "liggghts -in in.drum" in capsys.readouterr().out
