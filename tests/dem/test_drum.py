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
@pytest.mark.parametrize("drum, locks_in", [
    ({}, True),                                   # the paper drum: its end walls lift the bed
    ({"axial": "periodic"}, False),               # an infinitely long drum slips on its wall
    ({"end_wall_friction": 0.0}, False),          # frictionless end walls: slips again
])
def test_paper_drum_centrifuges_at_twice_critical_by_its_end_walls(drum, locks_in):
    # Started from rest at about twice the critical speed, the 17 mm drum (5.7 particle
    # diameters long) centrifuges within a few revolutions: the two end plates touch more of
    # the bed than the cylinder does. Without them (periodic) or with frictionless ones the
    # cylinder (mu_w = 0.3) drags the bed round but cannot lift it into co-rotation.
    scene = Scene.paper().updated(drum=drum)
    bed = settle(scene, progress=False)
    spr = 4
    traj = run(scene, bed=bed, rpm=2.0 * scene.critical_rpm, warmup_revolutions=3,
               revolutions=2, samples_per_revolution=spr, velocities=True, progress=False)
    share = np.mean(corotation(traj) > 0.9, axis=1)
    print(f"paper drum {drum}, 2x critical: share co-rotating per sample {np.round(share, 3)}")
    if locks_in:
        assert share[-spr:].min() > 0.9
    else:
        assert share.max() < 0.1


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
