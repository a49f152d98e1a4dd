"""The numba DEM of the rotating drum.

Public API: :func:`settle` (fill and settle a bed), :func:`run` (turn the drum, sample a
:class:`~drumctl.trajectory.Trajectory`), :class:`Bed` (checkpoint), :func:`impact` (two-body
verification runs on the same kernels). Kernels are private; nothing outside ``dem/`` imports
numba code.
"""

from drumctl.dem.bed import Bed
from drumctl.dem.contact import SOURCE_HASH
from drumctl.dem.engine import State, fill, run, settle
from drumctl.dem.impact import ImpactResult, impact

__all__ = ["SOURCE_HASH", "Bed", "ImpactResult", "State", "fill", "impact", "run", "settle"]
