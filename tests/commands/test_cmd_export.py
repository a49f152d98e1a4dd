"""drumctl export liggghts, in-process."""

from drumctl.cli import main
from drumctl.scene import Scene


def test_cli_writes_case(tmp_path, capsys):
    assert main(["export", "liggghts", "-o", str(tmp_path), "--rpm", "60"]) == 0
    assert (tmp_path / "in.drum").exists() and (tmp_path / "drum.stl").exists()
    assert (tmp_path / "caps.stl").exists()
    assert "liggghts -in in.drum" in capsys.readouterr().out
    assert main(["export", "liggghts", "-o", str(tmp_path), "--rpm", "60"]) == 1
    assert f"{tmp_path / 'in.drum'} exists; pass --force" in capsys.readouterr().err
    assert main(["export", "liggghts", "-o", str(tmp_path), "--rpm", "60", "--force"]) == 0
    assert main(["export", "liggghts", "-o", str(tmp_path / "x"), "--rpm", "1e7"]) == 1
    err = capsys.readouterr().err
    assert "--rpm = 1e+07" in err and not (tmp_path / "x").exists()
    top = 60.0 / (10 * Scene.paper().time_step * 10)  # 10 steps between 10 samples per rev
    named = float(err.split("use --rpm <= ")[1].split(",")[0])
    assert 0.999 * top <= named <= top  # the largest allowed speed, rounded down
