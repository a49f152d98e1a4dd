"""drumctl: make a rotating drum of particles steerable.

numba DEM -> trajectories -> Markov operator P per drum speed -> analysis (modes, CDI, SVD of
P - I) -> speed-scheduled surrogate S(k+1) = P(w_k) S(k) -> speed schedules designed with cvxpy.

The main classes are importable from here; heavy modules (numba, cvxpy, matplotlib) load only
when one of their names is first used, so ``import drumctl`` stays quick.
"""

__version__ = "0.1.0"

import importlib

from drumctl.errors import (  # noqa: E402
    DrumctlError,
    SceneError,
    SceneTypeError,
    ScheduleInfeasibleError,
    SimulationError,
    StoreError,
    ValidationError,
)
from drumctl.scene import Scene  # noqa: E402

_LAZY = {
    "Trajectory": "drumctl.trajectory",
    "read_liggghts_dump": "drumctl.trajectory",
    "CellGrid": "drumctl.cells",
    "TransitionModel": "drumctl.markov",
    "estimate": "drumctl.markov",
    "estimate_from_trajectory": "drumctl.markov",
    "SpeedScheduledModel": "drumctl.surrogate",
    "run_sweep": "drumctl.sweep",
    "design_schedule": "drumctl.schedule",
}


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'drumctl' has no attribute {name!r}")


__all__ = [
    "__version__",
    "DrumctlError",
    "ScheduleInfeasibleError",
    "SceneError",
    "SceneTypeError",
    "SimulationError",
    "StoreError",
    "ValidationError",
    "Scene",
    *_LAZY,
]
