"""Enter with your own particle data: P, modes, CDI and u1 from positions alone, no DEM.

The "data" here are made up: particles turning with the drum as a rigid body, each with a small
random kick per sample. Replace ``positions`` by those of your own code, shape (samples,
particles, 3), drum axis along z through the origin (or read a LIGGGHTS dump with
``drumctl.trajectory.read_liggghts_dump``).

With one step of P = one sample = a tenth of a revolution, the bed turns 36 degrees per step,
and the slowest-decaying rotating mode of P turns by about that much: its frequency omega is
close to 2 pi / 10 rad per step.

Run: ``python examples/own_data.py [OUT_DIR]``; writes ``u1.png`` and ``eigenvalues.png``.
"""

import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from drumctl import analysis, markov, plots
from drumctl.cells import CellGrid
from drumctl.trajectory import Trajectory

out = Path(sys.argv[1] if len(sys.argv) > 1 else "example-out")
out.mkdir(parents=True, exist_ok=True)

R, n, spr, revolutions = 0.05, 2000, 10, 10
rng = np.random.default_rng(1)
r = R * np.sqrt(rng.uniform(0.0, 0.9, n))
theta = rng.uniform(0.0, 2.0 * np.pi, n)
steps = np.arange(spr * revolutions + 1)
angle = theta + 2.0 * np.pi * steps[:, None] / spr + rng.normal(0.0, 0.05, (steps.size, n))
positions = np.stack([r * np.cos(angle), r * np.sin(angle), np.full(angle.shape, 0.008)],
                     axis=2)

traj = Trajectory.from_arrays(positions, spr, rpm=30.0)
grid = CellGrid.paper(2 * R)
model = markov.estimate_from_trajectory(traj, grid=grid, lag=1)  # one step = one sample
print(f"P: {model.P.shape[0]} cells, {int(model.visited.sum())} visited, "
      f"{int(model.counts.sum())} transitions counted")

r_i, omega = analysis.modes(model.P)
rotating = np.flatnonzero(np.abs(omega) > 1e-9)[0]  # the slowest-decaying rotating mode
print(f"CDI {analysis.cdi(model.P):.1f}; slowest rotating mode r = {r_i[rotating]:.3f}, "
      f"|omega| = {abs(omega[rotating]):.3f} rad per step (rotation per step: "
      f"{2 * np.pi / spr:.3f})")

ax = plots.cell_map(grid, analysis.u1(model.P), title="u1 of a turning bed, one sample")
ax.figure.savefig(out / "u1.png", dpi=90, bbox_inches="tight")
plt.close(ax.figure)
ax = plots.eigenvalues(model, annotate=3)
ax.figure.savefig(out / "eigenvalues.png", dpi=90)
plt.close(ax.figure)
