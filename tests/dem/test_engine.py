"""Engine: settling, sampling, schedules, checkpoints, determinism, streaming, blow-up guard."""

import math

import numpy as np
import pytest

from drumctl.dem import Bed, fill, run, settle
from drumctl.dem.engine import MAX_OVERLAP_FRACTION, SETTLE_KE_FRACTION
from drumctl.errors import SimulationError, StoreError, ValidationError
from drumctl.scene import GRAVITY
from drumctl.trajectory import Trajectory


def test_fill_has_no_overlaps_and_is_reproducible(tiny):
    a, b = fill(tiny), fill(tiny)
    np.testing.assert_array_equal(a.positions, b.positions)
    p = a.positions
    d = np.sqrt(((p[:, None] - p[None]) ** 2).sum(-1))
    dz = np.abs(p[:, None, 2] - p[None, :, 2])
    # minimum image along the periodic axis
    d = np.sqrt(np.maximum(d**2 - dz**2 + np.minimum(dz, tiny.drum.length - dz) ** 2, 0.0))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 2 * tiny.particles.radius
    assert np.hypot(p[:, 0], p[:, 1]).max() <= tiny.drum.radius - tiny.particles.radius
    other = fill(tiny.updated(run={"seed": 1}))
    assert not np.array_equal(other.positions, a.positions)


def test_settled_bed_is_at_rest_at_the_bottom(tiny, tiny_bed):
    bed = tiny_bed
    n = bed.n_particles
    m, d = tiny.particles.mass, tiny.particles.diameter
    assert bed.kinetic_energy() < SETTLE_KE_FRACTION * m * GRAVITY * d * n
    assert bed.meta["settle_seconds"] < tiny.run.settle_time
    # a 35 % fill lies in the lower half of the drum
    assert np.mean(bed.positions[:, 1]) < -0.3 * tiny.drum.radius
    assert bed.time == 0.0 and bed.drum_angle == 0.0
    assert len(bed.contact_pairs) > n  # a connected bed


def test_run_samples_at_equal_drum_angles(tiny, tiny_bed):
    traj = run(tiny, bed=tiny_bed, rpm=60.0, revolutions=2, warmup_revolutions=1,
               samples_per_revolution=5, progress=False)
    assert isinstance(traj, Trajectory)
    assert traj.n_samples == 2 * 5 + 1
    assert traj.samples_per_revolution == 5
    np.testing.assert_allclose(np.diff(traj.drum_angle), 2 * math.pi / 5, rtol=1e-12)
    assert traj.drum_angle[0] == pytest.approx(2 * math.pi)  # after one warm-up revolution
    np.testing.assert_allclose(traj.times, 1.0 + 0.2 * np.arange(11), rtol=1e-9)
    np.testing.assert_array_equal(traj.rpm, 60.0)
    assert traj.scene.run.rpm == 60.0 and traj.scene.run.revolutions == 2
    assert traj.velocities is None
    assert traj.meta["particle_steps_per_second"] > 0


def test_same_seed_same_trajectory_bit_for_bit(tiny):
    a = run(tiny, progress=False, velocities=True)  # settles inside
    b = run(tiny, progress=False, velocities=True)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    # ... and the seed matters: another seed fills the drum differently.
    c = run(tiny.updated(run={"seed": tiny.run.seed + 1}), progress=False)
    assert not np.array_equal(a.positions, c.positions)


@pytest.mark.parametrize("spr", [2, 10])
def test_restart_from_a_checkpoint_continues_exactly(tiny, tiny_bed, tmp_path, spr):
    # spr = 10: sample angles are no binary fractions of a turn, so a grid restarted at the
    # checkpoint's angle would round differently from the whole run's (and chaos grows the
    # difference to a particle size within a revolution)
    whole = run(tiny, bed=tiny_bed, revolutions=2, samples_per_revolution=spr, progress=False)
    first, bed = run(tiny, bed=tiny_bed, revolutions=1, samples_per_revolution=spr,
                     progress=False, return_bed=True)
    bed = Bed.read(bed.write(tmp_path / "ckpt.h5"))  # through the file, as sweeps do
    second = run(tiny, bed=bed, revolutions=1, samples_per_revolution=spr, progress=False)
    np.testing.assert_array_equal(whole.positions[:spr + 1], first.positions)
    np.testing.assert_array_equal(whole.positions[spr:], second.positions)
    np.testing.assert_array_equal(whole.drum_angle[spr:], second.drum_angle)
    np.testing.assert_allclose(whole.times[spr:], second.times, rtol=1e-12)


def test_bed_file_round_trip(tmp_path, tiny, tiny_bed):
    path = tiny_bed.write(tmp_path / "bed.h5")
    back = Bed.read(path)
    for name in ("positions", "velocities", "spins", "forces", "torques", "radii", "masses",
                 "contact_pairs", "contact_history", "wall_history"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tiny_bed, name))
    assert back.scene == tiny
    assert back.meta["settle_seconds"] == tiny_bed.meta["settle_seconds"]
    assert (back.angle_origin, back.turns) == (tiny_bed.angle_origin, tiny_bed.turns) == (0.0, 0)
    # a bed file from before the sample grid was kept: the grid starts at its drum angle
    import h5py

    from drumctl.store import _write_check

    with h5py.File(path, "r+") as fh:
        fh.attrs["drum_angle"] = 3.0
        del fh.attrs["angle_origin"], fh.attrs["turns"]
    with pytest.raises(StoreError, match="does not match the check"):
        Bed.read(path)  # an edited file is a damaged file to drumctl ...
    _write_check(path)  # ... unless its check is written again
    old = Bed.read(path)
    assert (old.angle_origin, old.turns) == (3.0, 0)
    traj_path = tmp_path / "t.h5"
    Trajectory(np.zeros((1, 2, 3)), [0.0], [0.0], [1.0], 1, [1.0, 1.0]).write(traj_path)
    with pytest.raises(StoreError, match="bed"):
        Bed.read(traj_path)


def test_output_streams_the_same_trajectory(tmp_path, tiny, tiny_bed):
    mem = run(tiny, bed=tiny_bed, spins=True, progress=False)
    out = tmp_path / "run.h5"
    disk = run(tiny, bed=tiny_bed, spins=True, output=out, progress=False)
    assert out.exists()
    np.testing.assert_array_equal(mem.positions, disk.positions)
    np.testing.assert_array_equal(mem.spins, disk.spins)
    np.testing.assert_array_equal(Trajectory.read(out).times, mem.times)
    assert disk.scene == mem.scene


def test_schedule_with_ramps(tiny, tiny_bed):
    sched = [60.0, 120.0, 120.0, 40.0]
    ramp = 0.3
    traj = run(tiny, bed=tiny_bed, schedule=sched, ramp_time=ramp, warmup_revolutions=1,
               samples_per_revolution=4, progress=False)
    assert traj.n_samples == 3 * 4 + 1
    np.testing.assert_allclose(np.diff(traj.drum_angle), math.pi / 2, rtol=1e-12)
    # revolution 2 (the first learning one) ramps 60 -> 120 rpm in 0.3 s, turning 0.9 pi rad
    # meanwhile; its first quarter turn solves w0 t + a t^2 / 2 = pi / 2
    w0, w1 = 2 * math.pi, 4 * math.pi
    a = (w1 - w0) / ramp
    t_q = (-w0 + math.sqrt(w0**2 + 2 * a * math.pi / 2)) / a
    assert traj.times[0] == pytest.approx(1.0, rel=1e-12)
    assert traj.times[1] - traj.times[0] == pytest.approx(t_q, rel=1e-9)
    assert traj.rpm[1] == pytest.approx(60.0 + 200.0 * t_q, rel=1e-9)
    # the ramp ends at 0.9 pi; the last 0.1 pi of the half turn goes at 120 rpm
    assert traj.times[2] - traj.times[0] == pytest.approx(ramp + 0.1 * math.pi / w1, rel=1e-9)
    assert traj.rpm[2] == 120.0
    # revolution 3 at a steady 120 rpm: quarter turns of 0.125 s
    np.testing.assert_allclose(np.diff(traj.times[4:9]), 0.125, rtol=1e-9)
    assert traj.rpm[8] == 120.0
    # ramp down to 40 rpm inside revolution 4, then steady
    assert traj.rpm[-1] == 40.0
    np.testing.assert_array_equal(traj.meta["schedule_rpm"], sched)


def test_blowup_stops_with_a_checkpoint_and_advice(tiny, tiny_bed):
    bed = Bed(**{name: getattr(tiny_bed, name).copy() for name in (
        "positions", "velocities", "spins", "forces", "torques", "radii", "masses")})
    # push one particle half into its neighbour: a stiff overlap far above the limit
    p = bed.positions
    d = np.sqrt(((p - p[0]) ** 2).sum(1))
    d[0] = np.inf
    j = int(np.argmin(d))
    p[0] = p[j] + (p[0] - p[j]) / d[j] * tiny.particles.radius * 1.0
    with pytest.raises(SimulationError) as info:
        run(tiny, bed=bed, progress=False)
    msg = str(info.value)
    assert "overlap" in msg and "Rayleigh" in msg and "time_step" in msg
    assert isinstance(info.value.checkpoint, Bed)
    np.testing.assert_array_equal(info.value.checkpoint.positions, bed.positions)
    assert MAX_OVERLAP_FRACTION < 1.0


def test_particle_outside_the_drum_is_caught(tiny, tiny_bed):
    from drumctl.dem.engine import State, _Blowup

    bed = Bed(**{name: getattr(tiny_bed, name).copy() for name in (
        "positions", "velocities", "spins", "forces", "torques", "radii", "masses")})
    bed.positions[5, :2] = [0.0, tiny.drum.radius * 1.5]  # tunnelled through the wall
    state = State(tiny, bed)
    with pytest.raises(_Blowup, match="particle 5 left the drum"):
        state.check(0.0)
    # in a run the wall then throws it back with a huge overlap: caught either way
    with pytest.raises(SimulationError, match="left the drum|overlap"):
        run(tiny, bed=bed, progress=False)


@pytest.mark.parametrize("kwargs, word", [
    ({"rpm": -3.0}, "rpm"), ({"revolutions": 0}, "revolutions"),
    ({"samples_per_revolution": 0}, "samples_per_revolution"),
    ({"warmup_revolutions": -1}, "warmup_revolutions"),
    ({"schedule": [40.0, -1.0]}, "schedule"), ({"schedule": [40.0, 50.0], "revolutions": 5},
                                               "schedule"),
    ({"schedule": [40.0], "rpm": 40.0}, "rpm or schedule"),
    ({"schedule": [10.0, 200.0], "ramp_time": 5.0, "warmup_revolutions": 0}, "ramp_time"),
    ({"ramp_time": -1.0}, "ramp_time"),
    ({"rpm": 1e6}, r"rpm = 1e\+06 with samples_per_revolution = 4 puts .* use rpm <= "),
    ({"samples_per_revolution": 10**6}, "samples_per_revolution = 1000000 puts"),
    ({"schedule": [60.0, 1e6]}, "the fastest schedule speed = 1e"),
])
def test_bad_run_arguments(tiny, tiny_bed, kwargs, word):
    with pytest.raises(ValidationError, match=word):
        run(tiny, bed=tiny_bed, progress=False, **kwargs)


def test_bed_of_another_size_is_refused(tiny, tiny_bed):
    with pytest.raises(ValidationError, match="particles"):
        run(tiny.updated(particles={"count": 100}), bed=tiny_bed, progress=False)


def test_settle_refuses_non_scenes():
    with pytest.raises(ValidationError, match="Scene"):
        settle({"drum": {}}, progress=False)
