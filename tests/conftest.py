"""Fixtures every test folder shares: small DEM scenes (a few hundred particles, so the default
suite stays quick) and the paper's cell grid. This folder is also put on the path, so that test
modules import the shared factories (``tests/factories.py``)."""

import pytest

from drumctl.cells import CellGrid
from drumctl.scene import Scene


def tiny_scene(**run) -> Scene:
    """A 40 mm x 12 mm periodic drum with 224 particles of 3 mm (the paper's fill, 35 %)."""
    values = {"time_step_fraction": 0.3, "rpm": 60.0, "revolutions": 1, "warmup_revolutions": 0,
              "settle_time": 0.6, "samples_per_revolution": 4}
    values.update(run)
    return Scene().updated(drum={"diameter": 0.04, "length": 0.012, "axial": "periodic"},
                           particles={"count": 224}, run=values)


@pytest.fixture(scope="session")
def make_tiny():
    """The :func:`tiny_scene` factory, for tests that change its run section."""
    return tiny_scene


@pytest.fixture(scope="session")
def tiny():
    return tiny_scene()


@pytest.fixture(scope="session")
def tiny_bed(tiny):
    from drumctl.dem import settle

    return settle(tiny, progress=False)


@pytest.fixture
def grid88():
    """The paper's 88-cell grid on its 100 mm drum."""
    return CellGrid.paper(0.1)
