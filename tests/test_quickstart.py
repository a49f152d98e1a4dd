"""The main job end to end on a tiny drum: every stage runs and the report links its figures."""

import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from test_sweep import tiny_scene  # noqa: E402

from drumctl.quickstart import quickstart  # noqa: E402


def test_quickstart_pipeline_on_a_tiny_drum(tmp_path):
    report = quickstart(tmp_path, scene=tiny_scene(), speeds=(60.0, 150.0, 250.0), workers=1,
                        progress=False, log=lambda line: None)
    text = report.read_text()
    for section in ("Identified operators", "Surrogate", "designed speed schedule", "Run time"):
        assert section in text
    for image in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (tmp_path / image).stat().st_size > 1000, image
    assert (tmp_path / "surrogate.h5").exists()
    # the sweep's start-up revolutions give the surrogate its start-up operator
    from drumctl.surrogate import SpeedScheduledModel

    model = SpeedScheduledModel.read(tmp_path / "surrogate.h5")
    assert model.startup is not None and model.startup.rpms.tolist() == [60.0, 150.0, 250.0]
    assert "start-up operator" in text and "--from-rest" in text
    assert "SHORT RUNS" in text or "full quality" in text
