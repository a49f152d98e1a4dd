"""Scene: TOML round trip, every validation rule, derived numbers against hand calculations."""

import math
import warnings

import pytest

from drumctl.errors import SceneError, SceneTypeError
from drumctl.scene import BED_PACKING_FRACTION, GRAVITY, Scene, SceneWarning


def test_paper_defaults_match_the_issue():
    s = Scene.paper()
    assert (s.drum.diameter, s.drum.length, s.drum.axial) == (0.1, 0.017, "walls")
    assert s.drum.end_wall_friction is None and s.drum.end_friction == 0.3
    assert (s.particles.count, s.particles.diameter, s.particles.density) == (2000, 0.003, 2500.0)
    m = s.material
    assert (m.youngs_modulus, m.poisson_ratio, m.restitution) == (1e7, 0.3, 0.8)
    assert (m.friction, s.drum.wall_friction, m.rolling_friction) == (0.3, 0.3, 0.002)
    assert (s.run.time_step, s.run.time_step_fraction) == (None, 0.4)
    assert s.run.samples_per_revolution == 10
    assert (s.run.warmup_revolutions, s.run.revolutions) == (2, 20)


def test_toml_round_trip_is_exact(tmp_path):
    s = Scene.paper().updated(run={"rpm": 173.25, "seed": 7}, drum={"axial": "periodic"},
                              material={"youngs_modulus": 3.3e6})
    path = s.write_toml(tmp_path / "a.toml")
    back = Scene.from_toml(path)
    assert back == s
    assert back.to_toml() == s.to_toml()


def test_end_wall_friction_defaults_to_the_wall_and_round_trips(tmp_path):
    s = Scene.paper().updated(drum={"wall_friction": 0.5})
    assert s.drum.end_friction == 0.5  # unset: follows the cylinder wall
    assert "end_wall_friction = 0.5  (unset" in s.to_toml()
    assert "drum.end_wall_friction" in s.table() and "(= wall_friction)" in s.table()
    t = s.updated(drum={"end_wall_friction": 0.0})
    assert t.drum.end_friction == 0.0 and t.drum.wall_friction == 0.5
    back = Scene.from_toml(t.write_toml(tmp_path / "e.toml"))
    assert back == t and back.drum.end_friction == 0.0
    assert Scene.from_toml(s.write_toml(tmp_path / "u.toml")) == s


def test_time_step_fraction_round_trip(tmp_path):
    s = Scene.paper().updated(run={"time_step_fraction": 0.2})
    assert s.run.time_step is None
    back = Scene.from_toml(s.write_toml(tmp_path / "f.toml"))
    assert back == s
    assert math.isclose(back.time_step, 0.2 * back.rayleigh_time_step)


def test_partial_toml_takes_defaults():
    s = Scene.from_toml_string("[run]\nrpm = 150\n")
    assert s.run.rpm == 150
    assert s.particles == Scene.paper().particles


def test_derived_numbers_by_hand():
    s = Scene.paper()
    # Fill: 2000 spheres of 3 mm at packing 0.6 in a 100 mm x 17 mm cylinder.
    solid = 2000 * math.pi * 0.003**3 / 6
    drum = math.pi * 0.05**2 * 0.017
    assert math.isclose(s.fill_fraction, solid / BED_PACKING_FRACTION / drum)
    assert 0.34 < s.fill_fraction < 0.36
    # Critical speed: w^2 R = g -> 133.76 rpm for R = 50 mm.
    assert math.isclose(s.critical_rpm, math.sqrt(9.81 / 0.05) * 60 / (2 * math.pi))
    assert math.isclose(s.critical_rpm, 133.758, rel_tol=1e-4)
    w = 40 * 2 * math.pi / 60
    assert math.isclose(s.froude, w * w * 0.05 / GRAVITY)
    assert math.isclose(s.updated(run={"rpm": s.critical_rpm}).froude, 1.0)
    # Rayleigh step: pi R sqrt(rho / G) / (0.1631 nu + 0.8766), G = E / (2 (1 + nu)).
    G = 1e7 / 2.6
    dt_r = math.pi * 0.0015 * math.sqrt(2500 / G) / (0.1631 * 0.3 + 0.8766)
    assert math.isclose(s.rayleigh_time_step, dt_r)
    assert math.isclose(s.time_step, 0.4 * dt_r) and math.isclose(s.time_step_fraction, 0.4)
    # 40 rpm -> 1.5 s per revolution -> 28 888 steps of 0.4 dt_r = 51.9 us.
    assert s.steps_per_revolution == round(1.5 / (0.4 * dt_r)) == 28888
    # the paper's 2e-5 s, one key away: 75 000 steps of 20 us
    p = s.updated(run={"time_step": 2e-5})
    assert math.isclose(p.time_step_fraction, 2e-5 / dt_r) and p.steps_per_revolution == 75000
    assert Scene.from_toml_string("[run]\ntime_step = 2e-5\n").run.time_step_fraction is None


@pytest.mark.parametrize(
    "section, key, value",
    [
        ("drum", "diameter", 0.0),
        ("drum", "diameter", -0.1),
        ("drum", "length", 0.0),
        ("particles", "count", 0),
        ("particles", "diameter", -0.003),
        ("particles", "density", 0.0),
        ("material", "youngs_modulus", 0.0),
        ("material", "poisson_ratio", 0.0),
        ("material", "poisson_ratio", 0.5),
        ("material", "poisson_ratio", -0.1),
        ("material", "restitution", 0.0),
        ("material", "restitution", 1.01),
        ("material", "friction", -0.1),
        ("material", "rolling_friction", -1e-3),
        ("drum", "wall_friction", -0.3),
        ("drum", "end_wall_friction", -1.0),
        ("drum", "axial", "open"),
        ("run", "rpm", 0.0),
        ("run", "time_step", -1e-5),
        ("run", "revolutions", 0),
        ("run", "samples_per_revolution", 0),
        ("run", "warmup_revolutions", -1),
        ("run", "seed", -3),
    ],
)
def test_out_of_range_values_name_the_parameter(section, key, value):
    with pytest.raises(SceneError) as info:
        Scene.paper().updated(**{section: {key: value}})
    message = str(info.value)
    assert key in message and repr(value) in message


@pytest.mark.parametrize(
    "section, key, value",
    [
        ("particles", "count", 2000.0),
        ("particles", "diameter", "3mm"),
        ("material", "friction", True),
        ("run", "seed", 1.5),
        ("run", "revolutions", "20"),
    ],
)
def test_wrong_types_are_type_errors(section, key, value):
    with pytest.raises(SceneTypeError, match=key):
        Scene.paper().updated(**{section: {key: value}})
    assert issubclass(SceneTypeError, TypeError)


def test_restitution_one_is_allowed():
    assert Scene.paper().updated(material={"restitution": 1.0}).material.restitution == 1.0


def test_too_many_particles_do_not_fit():
    with pytest.raises(SceneError, match="count = 6000 does not fit") as info:
        Scene.paper().updated(particles={"count": 6000})
    assert "at most" in str(info.value)
    # The stated maximum really is the limit.
    limit = Scene.paper().max_particle_count
    Scene.paper().updated(particles={"count": limit})
    with pytest.raises(SceneError):
        Scene.paper().updated(particles={"count": limit + 1})


def test_time_step_above_rayleigh_is_an_error():
    dt_r = Scene.paper().rayleigh_time_step
    with pytest.raises(SceneError, match="Rayleigh") as info:
        Scene.paper().updated(run={"time_step": 1.1 * dt_r})
    assert "time_step" in str(info.value)


def test_time_step_above_warn_fraction_warns_only():
    dt_r = Scene.paper().rayleigh_time_step
    with pytest.warns(SceneWarning, match="Rayleigh"):
        s = Scene.paper().updated(run={"time_step": 0.51 * dt_r})
    assert math.isclose(s.time_step_fraction, 0.51)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Scene.paper().updated(run={"time_step": 0.49 * dt_r})
        Scene.paper()  # the default warns nothing


def test_time_step_and_fraction_together_is_an_error():
    with pytest.raises(SceneError, match="exactly one"):
        Scene.from_toml_string("[run]\ntime_step = 1e-5\ntime_step_fraction = 0.1\n")


def test_unknown_key_names_key_and_section():
    with pytest.raises(SceneError, match=r"unknown key 'diamter' in section \[particles\]"):
        Scene.from_toml_string("[particles]\ndiamter = 0.003\n")


def test_unknown_section_is_named():
    with pytest.raises(SceneError, match=r"\[motor\]"):
        Scene.from_toml_string("[motor]\npower = 3\n")


def test_malformed_toml_and_missing_file(tmp_path):
    with pytest.raises(SceneError, match="not valid TOML"):
        Scene.from_toml_string("[run\nrpm = 4")
    with pytest.raises(SceneError, match="does not exist"):
        Scene.from_toml(tmp_path / "nope.toml")


def test_drum_too_small_or_short():
    with pytest.raises(SceneError, match="at least 4 particle diameters"):
        Scene.paper().updated(drum={"diameter": 0.01}, particles={"count": 10})
    with pytest.raises(SceneError, match="periodic"):
        Scene.paper().updated(drum={"length": 0.005, "axial": "periodic"},
                              particles={"count": 100})
    with pytest.raises(SceneError, match="shorter than one particle"):
        Scene.paper().updated(drum={"length": 0.002}, particles={"count": 100})


def test_scene_is_frozen():
    s = Scene.paper()
    with pytest.raises(AttributeError):
        s.run.rpm = 10.0  # type: ignore[misc]


def test_table_lists_values_and_derived_numbers():
    text = Scene.paper().table()
    for needle in ("drum.diameter", "run.rpm", "derived.critical_rpm", "28888", "35.3 %"):
        assert needle in text


# -- plausibility --------------------------------------------------------------------------

def test_samples_must_span_ten_time_steps_and_the_message_names_the_fastest_speed():
    paper = Scene.paper().updated(run={"time_step": 2e-5})  # 10 samples per revolution
    top = 60.0 / (10 * 2e-5 * 10)  # rpm at which a sample interval is exactly 10 steps
    assert paper.max_sampled_rpm() == pytest.approx(top, rel=1e-12)
    paper.updated(run={"rpm": 0.999 * top})
    with pytest.raises(SceneError) as info:
        paper.updated(run={"rpm": 1e6})
    text = str(info.value)
    assert text.startswith("[run] rpm = 1e+06 with [run] samples_per_revolution = 10 puts 0.3 ")
    assert float(text.split("use [run] rpm <= ")[1].split(",")[0]) == 30000.0
    # fewer samples per revolution allow faster drums
    paper.updated(run={"rpm": 2 * top, "samples_per_revolution": 5})
    with pytest.raises(SceneError, match="samples_per_revolution = 20"):
        paper.updated(run={"samples_per_revolution": 20, "rpm": 0.6 * top})


def test_drums_above_fifteen_metres_are_refused_and_millimetres_are_recognised():
    Scene.paper().updated(drum={"diameter": 12.0, "length": 1.0},
                          particles={"diameter": 0.1})  # the largest mills
    with pytest.raises(SceneError) as info:
        Scene.paper().updated(drum={"diameter": 100})
    assert str(info.value) == (
        "[drum] diameter: 100 m is not allowed: at most 15 m (the largest mills are about 12 m); "
        "did you mean millimetres? values are in metres (100 mm = 0.1 m)")
    with pytest.raises(SceneError) as info:
        Scene.paper().updated(drum={"diameter": 20000.0})
    assert "millimetres" not in str(info.value)  # 20 m is no drum either
    with pytest.raises(SceneError) as info:
        Scene.paper().updated(particles={"diameter": 3})
    assert "at least 4 particle diameters" in str(info.value)
    assert str(info.value).endswith("did you mean millimetres? values are in metres "
                                    "(3 mm = 0.003 m)")
    with pytest.raises(SceneError) as info:  # a quarter of the drum and more, in metres
        Scene.paper().updated(particles={"diameter": 0.026})
    assert "millimetres" not in str(info.value)
    Scene.paper().updated(drum={"length": 0.06},
                          particles={"diameter": 0.025, "count": 10})  # exactly a quarter


def test_a_bad_value_in_a_scene_file_names_the_file(tmp_path):
    path = tmp_path / "drum.toml"
    path.write_text("[drum]\ndiameter = 100\n")
    with pytest.raises(SceneError, match=r"drum.toml: \[drum\] diameter: 100 m"):
        Scene.from_toml(path)
    path.write_bytes(b"[drum]\ndiameter = 0.1 \xff\n")
    with pytest.raises(SceneError, match="drum.toml.*not UTF-8"):
        Scene.from_toml(path)


def test_repr_is_one_short_line_of_key_numbers():
    text = repr(Scene.paper())
    assert "\n" not in text and len(text) < 250
    # critical speed sqrt(g / R) * 60 / (2 pi) with R = 0.05 m: 133.8 rpm
    for part in ("100 x 17 mm", "end walls", "2000 particles of 3 mm", "40 rpm",
                 "critical 134 rpm", "2 + 20 revolutions"):
        assert part in text, part
    periodic = Scene.paper().updated(drum={"axial": "periodic"})
    assert "periodic axis" in repr(periodic)


def test_html_repr_is_the_table():
    import xml.etree.ElementTree as ET

    scene = Scene.paper()
    table = ET.fromstring(scene._repr_html_())
    rows = [[td.text or "" for td in tr] for tr in table.iter("tr")][1:]  # after the header
    text_rows = scene.table().splitlines()[2:]
    assert len(rows) == len(text_rows)
    assert rows[0] == ["drum.diameter", "0.1", "m"]
    assert ["run.rpm", "40", "rpm"] in rows


def test_negative_end_wall_friction_names_the_key_the_value_and_the_range(tmp_path):
    with pytest.raises(SceneError) as info:
        Scene.paper().updated(drum={"end_wall_friction": -1})
    assert str(info.value) == ("[drum] end_wall_friction = -1 is not allowed: it must be a "
                               "finite number >= 0")
    path = tmp_path / "drum.toml"
    path.write_text("[drum]\nend_wall_friction = -0.5\n")
    with pytest.raises(SceneError, match=r"drum.toml.*end_wall_friction = -0.5"):
        Scene.from_toml(path)
