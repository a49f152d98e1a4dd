"""A first drum: settle a small bed, turn it, look at it, identify P and read its CDI.

Run: ``python examples/first_drum.py [OUT_DIR]`` (a few seconds after the DEM kernels have
compiled once). Writes ``bed.png`` and ``u1.png`` into OUT_DIR (default: example-out/).
"""

import sys
from pathlib import Path

import matplotlib.pyplot as plt

import drumctl
from drumctl import analysis, dem, markov, plots

out = Path(sys.argv[1] if len(sys.argv) > 1 else "example-out")
out.mkdir(parents=True, exist_ok=True)

# a 40 mm drum holding 150 particles of 2 mm; every key left out takes the paper's value
scene = drumctl.Scene.from_dict({
    "drum": {"diameter": 0.04, "length": 0.008},
    "particles": {"count": 150, "diameter": 0.002},
    "material": {"youngs_modulus": 1e6},
    "run": {"rpm": 60.0, "settle_time": 0.3, "warmup_revolutions": 1, "revolutions": 4,
            "samples_per_revolution": 8},
})
print(scene)

bed = dem.settle(scene, progress=False)  # settle once, reuse the bed for every speed
traj = dem.run(scene, bed=bed, velocities=True, progress=False)
print(traj)

ax = plots.bed(traj)  # the last sample, coloured by speed
ax.figure.savefig(out / "bed.png", dpi=90)
plt.close(ax.figure)

model = markov.estimate_from_trajectory(traj)  # P[to, from] over the paper's 88 cells
cdi = model.cdi_estimate()  # finite-data bias removed, particles and revolutions resampled
print(f"CDI {cdi.value:.2f} [{cdi.low:.2f}, {cdi.high:.2f}] (95 %), regime {model.regime}")

ax = plots.cell_map(model.grid, analysis.u1(model.P), title=f"u1 at {scene.run.rpm:g} rpm")
ax.figure.savefig(out / "u1.png", dpi=90, bbox_inches="tight")
plt.close(ax.figure)
