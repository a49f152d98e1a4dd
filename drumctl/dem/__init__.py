"""The numba DEM of the rotating drum.

Public API: :func:`settle` (fill and settle a bed), :func:`run` (turn the drum, sample a
:class:`~drumctl.trajectory.Trajectory`), :class:`Bed` (checkpoint), :func:`impact` (two-body
verification runs on the same kernels). Kernels are private; nothing outside ``dem/`` imports
numba code.
"""

from drumctl.dem.engine import Bed, State, fill, run, settle
from drumctl.dem.impact import ImpactResult, impact

__all__ = ["Bed", "ImpactResult", "State", "fill", "impact", "run", "settle"]
