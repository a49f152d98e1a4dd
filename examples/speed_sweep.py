"""From a speed sweep to a speed schedule: identify P at three speeds, join them into the
speed-scheduled surrogate, follow a tagged half of the bed, design a schedule that mixes it.

Run: ``python examples/speed_sweep.py [OUT_DIR]`` (about a minute on a small drum). Writes the
sweep (resumable: run it again and finished speeds are skipped), ``cdi_vs_rpm.png`` and
``schedule.csv`` into OUT_DIR (default: example-out/).
"""

import sys
from pathlib import Path

import drumctl
from drumctl import plots, regions
from drumctl.schedule import design_schedule, mixing_target
from drumctl.surrogate import SpeedScheduledModel

out = Path(sys.argv[1] if len(sys.argv) > 1 else "example-out")

scene = drumctl.Scene.from_dict({
    "drum": {"diameter": 0.02, "length": 0.006},
    "particles": {"count": 60, "diameter": 0.002},
    "material": {"youngs_modulus": 1e6},
    "run": {"settle_time": 0.3, "warmup_revolutions": 1, "revolutions": 4,
            "samples_per_revolution": 4},
})

# settle once, one job per speed (workers=None: one per core), P identified at each
sweep = drumctl.run_sweep(scene, [60.0, 150.0, 250.0], out / "sweep", workers=1,
                          progress=False, step_revolutions=0)
print(sweep.table())
plots.sweep_cdi(sweep, out / "cdi_vs_rpm.png")

model = SpeedScheduledModel.from_models(sweep.models())
print(model)

# the left half of the steady bed at 60 rpm, followed through 5 revolutions at 100 rpm
S0 = regions.tag(model, "left-half", rpm=60.0)
S = model.simulate(S0, [100.0] * 5)
left = regions.region(model, "left-half", rpm=60.0)
print("tagged share still in the left half:", " ".join(f"{s:.2f}" for s in S @ left))

# speeds (one per revolution, at most 60 rpm change per revolution) that mix the tagged half
result = design_schedule(model, mixing_target(model), from_rpm=60.0, horizon=8, max_ramp=60.0,
                         S0=S0)
print("schedule (rpm):", " ".join(f"{w:.0f}" for w in result.rpm),
      f"| mixed to within TV {result.distance[-1]:.3f}")
result.write_csv(out / "schedule.csv")
