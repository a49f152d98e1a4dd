"""drumctl: make a rotating drum of particles steerable.

numba DEM -> trajectories -> Markov operator P per drum speed -> analysis (modes, CDI, SVD of
P - I) -> speed-scheduled surrogate S(k+1) = P(w_k) S(k) -> speed schedules designed with cvxpy.

The main classes and functions are importable from here; the modules behind them (numba,
cvxpy, matplotlib come with them) load only when one of their names is first used, so ``import
drumctl`` stays quick. The layers, bottom up: :mod:`drumctl.errors`, :mod:`drumctl.units`,
:mod:`drumctl.stochastic`, :mod:`drumctl.store`; :mod:`drumctl.scene`; :mod:`drumctl.dem`,
:mod:`drumctl.trajectory`, :mod:`drumctl.cells`; :mod:`drumctl.analysis`,
:mod:`drumctl.regimes`, :mod:`drumctl.kinematics`; :mod:`drumctl.markov`;
:mod:`drumctl.surrogate`, :mod:`drumctl.regions`, :mod:`drumctl.linear`; :mod:`drumctl.schedule`;
:mod:`drumctl.sweep`, :mod:`drumctl.quickstart`; the command line in :mod:`drumctl.cli`.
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
    # data and identification
    "Trajectory": "drumctl.trajectory",
    "read_liggghts_dump": "drumctl.trajectory",
    "CellGrid": "drumctl.cells",
    "TransitionModel": "drumctl.markov",
    "estimate": "drumctl.markov",
    "estimate_from_trajectory": "drumctl.markov",
    "chapman_kolmogorov": "drumctl.markov",
    # the surrogate and what it steers
    "SpeedScheduledModel": "drumctl.surrogate",
    "design_schedule": "drumctl.schedule",
    "regime_target": "drumctl.schedule",
    "distribution_target": "drumctl.schedule",
    "mixing_target": "drumctl.schedule",
    "RegimeClassifier": "drumctl.regimes",
    # many runs (the main job, drumctl.quickstart.quickstart, keeps its module's name free)
    "run_sweep": "drumctl.sweep",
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
