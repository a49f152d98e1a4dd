"""The drum regimes: a rolling, avalanching bed at low speed; co-rotation far above critical.

The dynamic angle of repose is measured from the bed's centre of mass: for a bed whose cross
section is a circular segment, the centroid lies on the normal of the free surface through the
drum axis, so its angle from the downward vertical is the surface's inclination.
"""

import numpy as np
import pytest

from drumctl.dem import run, settle
from drumctl.scene import Scene


def repose_angles(traj):
    """Inclination (degrees) of the bed surface at each sample, from the centroid."""
    x = traj.positions[:, :, 0].mean(axis=1)
    y = traj.positions[:, :, 1].mean(axis=1)
    return np.degrees(np.arctan2(x, -y))


def corotation(traj):
    """Per particle and sample: tangential velocity over that of the wall at its radius."""
    p, v = traj.positions, traj.velocities
    r = np.hypot(p[:, :, 0], p[:, :, 1])
    vt = (p[:, :, 0] * v[:, :, 1] - p[:, :, 1] * v[:, :, 0]) / r
    w = traj.rpm[:, None] * 2 * np.pi / 60.0
    return vt / (w * r)


def test_low_speed_bed_avalanches_at_a_bounded_angle(tiny, tiny_bed):
    # 30 rpm in a 40 mm drum: Froude 0.02, the rolling regime
    traj = run(tiny, bed=tiny_bed, rpm=30.0, warmup_revolutions=1, revolutions=1,
               samples_per_revolution=8, velocities=True, progress=False)
    angles = repose_angles(traj)
    print(f"tiny drum, 30 rpm: dynamic angle of repose {angles.mean():.1f} deg "
          f"(range {angles.min():.1f}..{angles.max():.1f})")
    # the drum turned a full revolution but the bed stays tilted in the direction of rotation
    # (counter-clockwise lifts the bed on the +x side) at a bounded angle: it slides back down
    assert 10.0 < angles.mean() < 45.0
    assert angles.max() - angles.min() < 30.0
    # the bed does not turn with the drum: much of it flows
    assert np.median(corotation(traj)) < 0.9


def test_far_above_critical_speed_particles_corotate(tiny, tiny_bed):
    rpm = 3.0 * tiny.critical_rpm
    traj = run(tiny, bed=tiny_bed, rpm=rpm, warmup_revolutions=10, revolutions=1,
               samples_per_revolution=8, velocities=True, progress=False)
    ratio = corotation(traj)
    assert np.mean(ratio > 0.95) > 0.95
    # the centre of mass goes round with the drum: one turn per revolution
    turned = np.unwrap(np.radians(repose_angles(traj)))
    assert turned[-1] - turned[0] == pytest.approx(2 * np.pi, rel=0.05)
    # pressed onto the wall
    r = np.hypot(traj.positions[..., 0], traj.positions[..., 1])
    assert np.mean(r) > 0.8 * tiny.drum.radius


@pytest.mark.slow
@pytest.mark.parametrize("axial", ["periodic", "walls"])
def test_paper_drum_40_rpm_rolling(axial):
    scene = Scene.paper().updated(drum={"axial": axial})
    bed = settle(scene, progress=False)
    traj = run(scene, bed=bed, rpm=40.0, warmup_revolutions=1, revolutions=2,
               samples_per_revolution=10, velocities=True, progress=False)
    angles = repose_angles(traj)
    print(f"paper drum ({axial}), 40 rpm: dynamic angle of repose {angles.mean():.1f} deg "
          f"(range {angles.min():.1f}..{angles.max():.1f}); "
          f"{traj.meta['particle_steps_per_second'] / 1e6:.2f} M particle-steps/s")
    assert 15.0 < angles.mean() < 45.0
    assert angles.max() - angles.min() < 20.0


@pytest.mark.slow
def test_paper_drum_corotates_at_three_times_critical():
    # Started from rest, the paper drum's bed slips on the wall at 2x the critical speed (median
    # co-rotation ~0.1 after 10 revolutions: the wall, mu_w = 0.3, drags it but cannot lift it
    # into co-rotation); at 3x it centrifuges. It locks in gradually: in some trajectories a
    # third of the bed still slips at revolution 10 and all of it co-rotates by revolution 13
    # (the fraction rises sample by sample), so the last revolution is the one judged.
    scene = Scene.paper()
    bed = settle(scene, progress=False)
    spr = 4
    traj = run(scene, bed=bed, rpm=3.0 * scene.critical_rpm, warmup_revolutions=10,
               revolutions=3, samples_per_revolution=spr, velocities=True, progress=False)
    ratio = corotation(traj)
    last = ratio[-spr:]
    print(f"paper drum, 3x critical: median co-rotation {np.median(ratio):.3f}; share of "
          f"particles above 0.95 per sample {np.round(np.mean(ratio > 0.95, axis=1), 3)}")
    assert np.median(ratio) > 0.95
    assert np.mean(last > 0.95) > 0.9


def test_periodic_then_walls_in_one_process_keeps_the_end_walls():
    # Both feature sets' kernels live side by side in one process (and in numba's disk cache):
    # the walls variant must never run the periodic kernels.
    from drumctl.scene import Scene

    geometry = {"diameter": 0.04, "length": 0.012}
    for axial in ("periodic", "walls"):
        scene = Scene.paper().updated(drum={**geometry, "axial": axial},
                                      particles={"count": 100})
        bed = settle(scene, progress=False)
    z, r = bed.positions[:, 2], bed.radii
    assert np.all(z >= r * 0.9) and np.all(z <= scene.drum.length - r * 0.9)
