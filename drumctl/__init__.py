"""drumctl: make a rotating drum of particles steerable.

numba DEM -> trajectories -> Markov operator P per drum speed -> analysis (modes, CDI, SVD of
P - I) -> speed-scheduled surrogate S(k+1) = P(w_k) S(k) -> speed schedules designed with cvxpy.
"""

__version__ = "0.1.0"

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
]
