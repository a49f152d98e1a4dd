"""The Scene: drum, particles, material and run control, with validation and derived numbers.

A :class:`Scene` is four frozen dataclasses, one per TOML section. All values are SI units except
``run.rpm`` (revolutions per minute, what operators use). Missing keys take the paper's defaults
(:meth:`Scene.paper`); unknown keys, wrong types and out-of-range values raise
:class:`~drumctl.errors.SceneError` or :class:`~drumctl.errors.SceneTypeError` naming the
section, key, value and what is allowed.

TOML schema (every key optional; shown with the paper defaults)::

    [drum]
    diameter = 0.1            # m
    length = 0.017            # m, axial extent of the simulated slice
    axial = "walls"           # "walls" (flat end walls turning with the drum, the paper's drum)
                              # or "periodic" (an infinitely long drum: no end walls)
    wall_friction = 0.3       # sliding friction particle-cylinder wall
    end_wall_friction = 0.3   # sliding friction particle-end wall (unset: wall_friction)

    [particles]
    count = 2000
    diameter = 0.003          # m (monodisperse)
    density = 2500.0          # kg/m^3

    [material]
    youngs_modulus = 1e7      # Pa
    poisson_ratio = 0.3
    restitution = 0.8         # normal coefficient of restitution, (0, 1]
    friction = 0.3            # sliding friction particle-particle
    rolling_friction = 0.002  # rolling friction coefficient (dimensionless, times R*)

    [run]
    rpm = 40.0
    time_step_fraction = 0.4  # of the Rayleigh step; or time_step = 2e-5 (s), not both
    settle_time = 0.5         # s, upper bound on settling under gravity
    warmup_revolutions = 2
    revolutions = 20          # learning revolutions
    samples_per_revolution = 10
    seed = 12345
"""

from __future__ import annotations

import math
import tomllib
import warnings
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from drumctl.errors import (
    DrumctlError,
    SceneError,
    SceneTypeError,
    check_positive,
    check_range,
    is_integer,
    is_number,
)
from drumctl.store import atomic_write_text, read_attr_text
from drumctl.units import rad_s_to_rpm, rpm_to_rad_s

GRAVITY = 9.81
"""Gravitational acceleration, m/s^2, acting along -y."""

BED_PACKING_FRACTION = 0.6
"""Solid fraction of a settled random bed, used for the fill fraction (the paper's 35 %)."""

RAYLEIGH_WARN_FRACTION = 0.5
"""Time steps above this fraction of the Rayleigh step warn (beyond the largest one the
time-step study, ``studies/timestep.py``, found indistinguishable); above 1 they are an error."""

DEFAULT_TIME_STEP_FRACTION = 0.4
"""The default time step over the Rayleigh step. In ``studies/timestep.py`` the paper drum's P,
CDI, cell occupancy, angle of repose and centrifuging lock-in at 0.4 were indistinguishable from
0.1 within the spread between seeds (rolling, cataracting and centrifuging speeds); a binary
collision is then resolved in 5-7 steps and rebounds somewhat more elastically than its
restitution coefficient says. The paper does not state its time step; 2e-5 s (0.15) is one key
away (``time_step = 2e-5``)."""

AXIAL_MODES = ("periodic", "walls")

MAX_DRUM_DIAMETER = 15.0
"""Largest drum diameter accepted, m (the largest mills are about 12 m across)."""

MIN_STEPS_PER_SAMPLE = 10
"""The time between two samples must span at least this many DEM time steps."""


class SceneWarning(UserWarning):
    """A scene is valid but risky (e.g. a time step close to the stability limit)."""


def _section_error(section: str, key: str, message: str) -> str:
    return f"[{section}] {key}: {message}"


def _number(section: str, key: str, value) -> float:
    if not is_number(value):
        raise SceneTypeError(
            _section_error(section, key, f"{value!r} has type {type(value).__name__}; "
                           "a number is required")
        )
    return float(value)


def _integer(section: str, key: str, value) -> int:
    if not is_integer(value):
        raise SceneTypeError(
            _section_error(section, key, f"{value!r} has type {type(value).__name__}; "
                           "an integer is required")
        )
    return int(value)


def _positive(section: str, key: str, value, *, allow_zero=False) -> float:
    _number(section, key, value)
    return check_positive(f"[{section}] {key}", value, allow_zero=allow_zero)


def _millimetre_hint(value: float, fits) -> str:
    """A hint for a length that was given in millimetres, if read so it would be allowed."""
    if fits(value / 1000.0):
        return (f"; did you mean millimetres? values are in metres ({value:g} mm = "
                f"{value / 1000.0:g} m)")
    return ""


def _positive_int(section: str, key: str, value, *, minimum: int = 1) -> int:
    v = _integer(section, key, value)
    if v < minimum:
        raise SceneError(_section_error(section, key, f"{value!r} is not allowed: it must be an "
                                        f"integer >= {minimum}"))
    return v


@dataclass(frozen=True)
class Drum:
    """The drum: a horizontal cylinder turning about its axis (the z axis).

    ``axial = "walls"`` closes the drum with flat end walls at ``z = 0`` and ``z = length``
    that turn with it: the physical drum. In a short drum such as the paper's (5.7 particle
    diameters long) the end walls touch more of the bed than the cylinder does and drag it into
    centrifuging. ``axial = "periodic"`` models an infinitely long drum (no end walls).
    ``end_wall_friction`` is the sliding friction of the end walls; unset (None), it is
    ``wall_friction`` (see :attr:`end_friction`).

    Attributes
    ----------
    diameter : float
        m.
    length : float
        Axial extent of the simulated slice, m.
    axial : {"walls", "periodic"}
        End walls turning with the drum, or a periodic axis.
    wall_friction : float
        Sliding friction particle-cylinder wall.
    end_wall_friction : float or None
        Sliding friction particle-end wall (None: ``wall_friction``).
    """

    diameter: float = 0.1
    length: float = 0.017
    axial: str = "walls"
    wall_friction: float = 0.3
    end_wall_friction: float | None = None

    def __post_init__(self):
        _positive("drum", "diameter", self.diameter)
        if self.diameter > MAX_DRUM_DIAMETER:
            hint = _millimetre_hint(self.diameter, lambda v: v <= MAX_DRUM_DIAMETER)
            raise SceneError(_section_error(
                "drum", "diameter", f"{self.diameter!r} m is not allowed: at most "
                f"{MAX_DRUM_DIAMETER:g} m (the largest mills are about 12 m){hint}"))
        _positive("drum", "length", self.length)
        if not isinstance(self.axial, str) or self.axial not in AXIAL_MODES:
            raise SceneError(_section_error("drum", "axial", f"{self.axial!r} is not allowed: "
                                            f"use one of {', '.join(map(repr, AXIAL_MODES))}"))
        _positive("drum", "wall_friction", self.wall_friction, allow_zero=True)
        if self.end_wall_friction is not None:
            _positive("drum", "end_wall_friction", self.end_wall_friction, allow_zero=True)

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    @property
    def end_friction(self) -> float:
        """Sliding friction of the end walls (``end_wall_friction``, else ``wall_friction``)."""
        return self.wall_friction if self.end_wall_friction is None else self.end_wall_friction


@dataclass(frozen=True)
class Particles:
    """The particles: monodisperse spheres for now.

    Per-particle radius and mass are arrays inside the DEM, so a size distribution is a change
    here (a new key), not in the kernels.

    Attributes
    ----------
    count : int
        Number of particles.
    diameter : float
        m.
    density : float
        kg/m^3.
    """

    count: int = 2000
    diameter: float = 0.003
    density: float = 2500.0

    def __post_init__(self):
        _positive_int("particles", "count", self.count)
        _positive("particles", "diameter", self.diameter)
        _positive("particles", "density", self.density)

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    @property
    def volume(self) -> float:
        """Volume of one particle, m^3."""
        return math.pi * self.diameter**3 / 6.0

    @property
    def mass(self) -> float:
        """Mass of one particle, kg."""
        return self.density * self.volume


@dataclass(frozen=True)
class Material:
    """Contact material (Hertz-Mindlin with restitution damping and rolling resistance).

    Attributes
    ----------
    youngs_modulus : float
        Pa.
    poisson_ratio : float
        In (0, 0.5).
    restitution : float
        Normal coefficient of restitution, (0, 1].
    friction : float
        Sliding friction particle-particle.
    rolling_friction : float
        Rolling friction coefficient (dimensionless, times R*).
    """

    youngs_modulus: float = 1e7
    poisson_ratio: float = 0.3
    restitution: float = 0.8
    friction: float = 0.3
    rolling_friction: float = 0.002

    def __post_init__(self):
        _positive("material", "youngs_modulus", self.youngs_modulus)
        _number("material", "poisson_ratio", self.poisson_ratio)
        if not 0.0 < self.poisson_ratio < 0.5:
            raise SceneError(_section_error(
                "material", "poisson_ratio",
                f"{self.poisson_ratio!r} is not allowed: it must lie in (0, 0.5)"))
        _number("material", "restitution", self.restitution)
        check_range("[material] restitution", self.restitution, 0.0, 1.0, low_open=True)
        _positive("material", "friction", self.friction, allow_zero=True)
        _positive("material", "rolling_friction", self.rolling_friction, allow_zero=True)

    @property
    def shear_modulus(self) -> float:
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class Run:
    """Run control: drum speed, time step, settling, revolutions and sampling.

    Attributes
    ----------
    rpm : float
        Drum speed.
    time_step : float or None
        s; or ``time_step_fraction``, not both.
    time_step_fraction : float or None
        The time step as a fraction of the Rayleigh step.
    settle_time : float
        Upper bound on settling under gravity, s.
    warmup_revolutions : int
        Revolutions before sampling.
    revolutions : int
        Learning revolutions.
    samples_per_revolution : int
        Samples per revolution.
    seed : int
        Seed of the random fill.
    """

    rpm: float = 40.0
    time_step: float | None = None
    time_step_fraction: float | None = DEFAULT_TIME_STEP_FRACTION
    settle_time: float = 0.5
    warmup_revolutions: int = 2
    revolutions: int = 20
    samples_per_revolution: int = 10
    seed: int = 12345

    def __post_init__(self):
        _positive("run", "rpm", self.rpm)
        if (self.time_step is None) == (self.time_step_fraction is None):
            raise SceneError(
                "[run] time_step / time_step_fraction: give exactly one of them "
                f"(got time_step={self.time_step!r}, time_step_fraction="
                f"{self.time_step_fraction!r}; time_step_fraction defaults to "
                f"{DEFAULT_TIME_STEP_FRACTION}: with time_step, set time_step_fraction=None)")
        if self.time_step is not None:
            _positive("run", "time_step", self.time_step)
        if self.time_step_fraction is not None:
            _number("run", "time_step_fraction", self.time_step_fraction)
            check_range("[run] time_step_fraction", self.time_step_fraction, 0.0, 1.0,
                        low_open=True)
        _positive("run", "settle_time", self.settle_time)
        _positive_int("run", "warmup_revolutions", self.warmup_revolutions, minimum=0)
        _positive_int("run", "revolutions", self.revolutions)
        _positive_int("run", "samples_per_revolution", self.samples_per_revolution)
        _integer("run", "seed", self.seed)
        if self.seed < 0:
            raise SceneError(_section_error("run", "seed", f"{self.seed!r} is not allowed: "
                                            "it must be an integer >= 0"))

    @property
    def omega(self) -> float:
        """Drum angular speed, rad/s."""
        return rpm_to_rad_s(self.rpm)


_SECTIONS = {"drum": Drum, "particles": Particles, "material": Material, "run": Run}


@dataclass(frozen=True)
class Scene:
    """A complete DEM scene of a rotating drum.

    Parameters
    ----------
    drum, particles, material, run
        The four sections; each defaults to the paper's values.

    Notes
    -----
    Construction validates every value and the combinations (the bed must fit in the drum, the
    time step must be below the Rayleigh step). Use :meth:`updated` to change values; it
    validates again.

    Examples
    --------
    >>> scene = Scene.paper().updated(run={"rpm": 150.0})
    >>> round(scene.fill_fraction, 2)
    0.35
    """

    drum: Drum = Drum()
    particles: Particles = Particles()
    material: Material = Material()
    run: Run = Run()

    def __post_init__(self):
        for name, cls in _SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise SceneTypeError(f"Scene.{name} must be a {cls.__name__}, "
                                     f"got {type(getattr(self, name)).__name__}")
        d_p, D = self.particles.diameter, self.drum.diameter
        if D < 4.0 * d_p:
            # a particle of a metre or more is a length in millimetres by mistake
            hint = _millimetre_hint(d_p, lambda v: d_p >= 1.0 and D >= 4.0 * v)
            raise SceneError(
                f"[drum] diameter = {D!r} is too small for [particles] diameter = {d_p!r}: "
                f"the drum must be at least 4 particle diameters across{hint}")
        if self.drum.axial == "periodic" and self.drum.length < 2.0 * d_p:
            raise SceneError(
                f"[drum] length = {self.drum.length!r} is too short for a periodic axis with "
                f"[particles] diameter = {d_p!r}: it must be at least 2 particle diameters")
        if self.drum.axial == "walls" and self.drum.length < d_p:
            raise SceneError(
                f"[drum] length = {self.drum.length!r} is shorter than one particle "
                f"([particles] diameter = {d_p!r})")
        if self.fill_fraction > 1.0:
            raise SceneError(
                f"[particles] count = {self.particles.count} does not fit in the drum: at a "
                f"packing fraction of {BED_PACKING_FRACTION} the bed would fill "
                f"{100 * self.fill_fraction:.0f} % of it; at most "
                f"{self.max_particle_count} particles of diameter {d_p} m fit")
        frac = self.time_step_fraction
        if frac > 1.0:
            raise SceneError(
                f"[run] time_step = {self.time_step:.3g} s is {frac:.2f} times the Rayleigh "
                f"time step ({self.rayleigh_time_step:.3g} s): the DEM would be unstable; use "
                f"at most {RAYLEIGH_WARN_FRACTION} of it "
                f"(time_step <= {RAYLEIGH_WARN_FRACTION * self.rayleigh_time_step:.3g} s)")
        self.check_sampling(self.run.rpm)
        if frac > RAYLEIGH_WARN_FRACTION:
            warnings.warn(
                f"[run] time_step = {self.time_step:.3g} s is {frac:.2f} of the Rayleigh time "
                f"step ({self.rayleigh_time_step:.3g} s); above {RAYLEIGH_WARN_FRACTION} "
                "(the largest step drumctl's time-step study found indistinguishable) dense beds "
                "can lose energy conservation or blow up", SceneWarning, stacklevel=3)

    # ------------------------------------------------------------------ construction
    @classmethod
    def paper(cls) -> Scene:
        """The paper's drum: 100 mm x 17 mm with end walls, 2000 particles of 3 mm, 40 rpm."""
        return cls()

    def updated(self, **sections: dict) -> Scene:
        """Return a copy with some values changed, validated again.

        Parameters
        ----------
        **sections : dict
            ``section={key: value}`` for any of ``drum``, ``particles``, ``material``, ``run``.
            Setting ``time_step`` clears ``time_step_fraction`` and vice versa.
        """
        changes = {}
        for name, values in sections.items():
            if name not in _SECTIONS:
                raise SceneError(f"unknown scene section {name!r}; use one of "
                                 f"{', '.join(_SECTIONS)}")
            values = dict(values)
            _reject_unknown(name, values)
            if name == "run":
                if "time_step" in values and "time_step_fraction" not in values:
                    values["time_step_fraction"] = None
                if "time_step_fraction" in values and "time_step" not in values:
                    values["time_step"] = None
            changes[name] = replace(getattr(self, name), **values)
        return replace(self, **changes)

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "scene") -> Scene:
        """Build a scene from nested dicts ``{section: {key: value}}``; missing keys default.

        Parameters
        ----------
        data : dict
            ``{section: {key: value}}``.
        source : str
            Where the data came from (named in errors).
        """
        if not isinstance(data, dict):
            raise SceneTypeError(f"{source}: a table of sections is required, got "
                                 f"{type(data).__name__}")
        unknown = [k for k in data if k not in _SECTIONS]
        if unknown:
            raise SceneError(f"{source}: unknown section [{unknown[0]}]; allowed sections are "
                             f"{', '.join('[' + s + ']' for s in _SECTIONS)}")
        parts = {}
        for name, section_cls in _SECTIONS.items():
            values = data.get(name, {})
            if not isinstance(values, dict):
                raise SceneTypeError(f"{source}: [{name}] must be a table, got {values!r}")
            _reject_unknown(name, values, source)
            values = dict(values)
            if name == "run" and "time_step_fraction" in values and "time_step" not in values:
                values["time_step"] = None
            if name == "run" and "time_step" in values and "time_step_fraction" not in values:
                values["time_step_fraction"] = None
            parts[name] = section_cls(**values)
        return cls(**parts)

    @classmethod
    def from_toml(cls, path: str | Path) -> Scene:
        """Read a scene from a TOML file (see the module docstring for the schema).

        Parameters
        ----------
        path : path-like
            The TOML file.
        """
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise SceneError(f"scene file {str(path)!r} does not exist") from None
        except OSError as exc:
            raise SceneError(f"scene file {str(path)!r} cannot be read: {exc}") from None
        except UnicodeDecodeError as exc:
            raise SceneError(f"scene file {str(path)!r} is not UTF-8 text (damaged or not a "
                             f"scene): {exc}") from None
        try:
            return cls.from_toml_string(text, source=str(path))
        except (SceneError, SceneTypeError) as exc:
            if str(path) in str(exc):
                raise
            raise type(exc)(f"{path}: {exc}") from None  # name the file a bad value is in

    @classmethod
    def from_toml_string(cls, text: str, *, source: str = "scene") -> Scene:
        """Parse a scene from TOML text.

        Parameters
        ----------
        text : str
            TOML text.
        source : str
            Where the text came from (named in errors).
        """
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise SceneError(f"{source}: not valid TOML: {exc}") from None
        return cls.from_dict(data, source=source)

    def to_dict(self) -> dict:
        """Nested dicts ``{section: {key: value}}``; ``None`` values are left out."""
        return {name: {k: v for k, v in asdict(getattr(self, name)).items() if v is not None}
                for name in _SECTIONS}

    def to_toml(self) -> str:
        """The scene as TOML text, every key written (floats round-trip exactly)."""
        lines = ["# drumctl scene: SI units except run.rpm (revolutions per minute)"]
        for name, values in self.to_dict().items():
            lines.append("")
            lines.append(f"[{name}]")
            for key, value in values.items():
                lines.append(f"{key} = {_toml_value(value)}")
            if name == "drum" and self.drum.end_wall_friction is None:
                lines.append(f"# end_wall_friction = {_toml_value(self.drum.end_friction)}"
                             "  (unset: the end walls take wall_friction)")
        return "\n".join(lines) + "\n"

    def write_toml(self, path: str | Path) -> Path:
        """Write the scene to ``path`` atomically (temporary file + rename).

        Parameters
        ----------
        path : path-like
            The TOML file.
        """
        return atomic_write_text(path, self.to_toml())

    # ------------------------------------------------------------------ derived numbers
    @property
    def drum_volume(self) -> float:
        """Drum volume, m^3."""
        return math.pi * self.drum.radius**2 * self.drum.length

    @property
    def fill_fraction(self) -> float:
        """Fraction of the drum volume the settled bed fills (at :data:`BED_PACKING_FRACTION`)."""
        solid = self.particles.count * self.particles.volume
        return solid / BED_PACKING_FRACTION / self.drum_volume

    @property
    def max_particle_count(self) -> int:
        """Largest particle count whose bed still fits in the drum."""
        return int(self.drum_volume * BED_PACKING_FRACTION / self.particles.volume)

    @property
    def froude(self) -> float:
        """Froude number w^2 R / g at the run's speed (1 at the critical speed)."""
        return self.run.omega**2 * self.drum.radius / GRAVITY

    @property
    def critical_rpm(self) -> float:
        """Drum speed (rpm) at which w^2 R / g = 1."""
        return rad_s_to_rpm(math.sqrt(GRAVITY / self.drum.radius))

    @property
    def rayleigh_time_step(self) -> float:
        """Rayleigh time step pi R sqrt(rho/G) / (0.1631 nu + 0.8766), s."""
        nu = self.material.poisson_ratio
        G = self.material.shear_modulus
        return (math.pi * self.particles.radius * math.sqrt(self.particles.density / G)
                / (0.1631 * nu + 0.8766))

    @property
    def time_step(self) -> float:
        """The DEM time step in seconds (resolved from ``time_step_fraction`` if given)."""
        if self.run.time_step is not None:
            return self.run.time_step
        return self.run.time_step_fraction * self.rayleigh_time_step

    @property
    def time_step_fraction(self) -> float:
        """The chosen time step over the Rayleigh step."""
        return self.time_step / self.rayleigh_time_step

    @property
    def revolution_period(self) -> float:
        """Seconds per drum revolution at the run's speed."""
        return 60.0 / self.run.rpm

    @property
    def steps_per_revolution(self) -> int:
        """DEM steps per revolution (rounded; the engine uses exactly this many)."""
        return max(1, round(self.revolution_period / self.time_step))

    def max_sampled_rpm(self, samples_per_revolution: int | None = None) -> float:
        """Largest drum speed (rpm) whose samples lie :data:`MIN_STEPS_PER_SAMPLE` time steps
        apart.

        Parameters
        ----------
        samples_per_revolution : int, optional
            Samples per revolution (default ``run.samples_per_revolution``).
        """
        spr = self.run.samples_per_revolution if samples_per_revolution is None \
            else samples_per_revolution
        return 60.0 / (MIN_STEPS_PER_SAMPLE * self.time_step * spr)

    def check_sampling(self, rpm: float, samples_per_revolution: int | None = None, *,
                       rpm_name: str = "[run] rpm",
                       spr_name: str = "[run] samples_per_revolution", exc=SceneError) -> None:
        """Refuse a speed whose samples would lie fewer than :data:`MIN_STEPS_PER_SAMPLE` time
        steps apart (the samples would not resolve the motion the steps compute).

        Parameters
        ----------
        rpm : float
            Drum speed, rpm.
        samples_per_revolution : int, optional
            Default ``run.samples_per_revolution``.
        rpm_name, spr_name : str
            How the message names the two values (a command names its flags).
        exc : type
            The exception to raise.
        """
        spr = self.run.samples_per_revolution if samples_per_revolution is None \
            else samples_per_revolution
        steps = 60.0 / (rpm * spr) / self.time_step
        if steps < MIN_STEPS_PER_SAMPLE:
            top = self.max_sampled_rpm(spr)
            shown = math.floor(top / 10 ** (math.floor(math.log10(top)) - 3)) * 10 ** (
                math.floor(math.log10(top)) - 3)  # four digits, rounded down
            raise exc(
                f"{rpm_name} = {rpm:g} with {spr_name} = {spr} puts {steps:.3g} time steps "
                f"between samples (time step {self.time_step:.3g} s); at least "
                f"{MIN_STEPS_PER_SAMPLE} are needed: use {rpm_name} <= {shown:g}, fewer "
                "samples per revolution or a smaller time step")

    def derived(self) -> dict[str, float]:
        """The derived numbers by name, for tables and files."""
        return {
            "fill_fraction": self.fill_fraction,
            "froude": self.froude,
            "critical_rpm": self.critical_rpm,
            "rayleigh_time_step": self.rayleigh_time_step,
            "time_step": self.time_step,
            "time_step_fraction": self.time_step_fraction,
            "steps_per_revolution": float(self.steps_per_revolution),
            "particle_mass": self.particles.mass,
        }

    def __repr__(self) -> str:
        d, p, r = self.drum, self.particles, self.run
        ends = "end walls" if d.axial == "walls" else "periodic axis"
        return (f"Scene(drum {_mm(d.diameter)} x {_mm(d.length)} mm, {ends}; {p.count} "
                f"particles of {_mm(p.diameter)} mm, fill {100 * self.fill_fraction:.0f} %; "
                f"{r.rpm:g} rpm, Froude {self.froude:.3g}, critical {self.critical_rpm:.0f} rpm; "
                f"{r.warmup_revolutions} + {r.revolutions} revolutions, "
                f"{r.samples_per_revolution} samples/rev, dt {self.time_step_fraction:.2g} of "
                "the Rayleigh step)")

    def _repr_html_(self) -> str:
        """The rows of :meth:`table` as an HTML table (shown by Jupyter)."""
        import html

        body = "".join(
            "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" if row[0]
            else '<tr><td colspan="3"></td></tr>' for row in self._rows())
        return ("<table><thead><tr><th>parameter</th><th>value</th><th>unit</th></tr></thead>"
                f"<tbody>{body}</tbody></table>")

    def table(self) -> str:
        """The scene and its derived numbers as an aligned plain-text table."""
        rows = self._rows()
        width = max(len(r[0]) for r in rows)
        vwidth = max(len(r[1]) for r in rows)
        out = [f"{'parameter':<{width}}  {'value':<{vwidth}}  unit",
               f"{'-' * width}  {'-' * vwidth}  ----"]
        for key, value, unit in rows:
            out.append(f"{key:<{width}}  {value:<{vwidth}}  {unit}".rstrip() if key else "")
        return "\n".join(out)

    def _rows(self) -> list[tuple[str, str, str]]:
        """``(parameter, value, unit)`` of every key and derived number; an empty row between."""
        rows: list[tuple[str, str, str]] = []
        units = _UNITS
        for name, values in self.to_dict().items():
            for key, value in values.items():
                rows.append((f"{name}.{key}", _fmt(value), units.get(key, "")))
            if name == "drum" and self.drum.end_wall_friction is None:
                rows.append(("drum.end_wall_friction",
                             f"{_fmt(self.drum.end_friction)} (= wall_friction)", ""))
        derived_units = {"fill_fraction": "", "froude": "", "critical_rpm": "rpm",
                         "rayleigh_time_step": "s", "time_step": "s", "time_step_fraction": "",
                         "steps_per_revolution": "", "particle_mass": "kg"}
        rows.append(("", "", ""))
        for key, value in self.derived().items():
            if key == "steps_per_revolution":
                shown = str(int(value))
            elif key == "fill_fraction":
                shown = f"{value:.3f} ({100 * value:.1f} %)"
            else:
                shown = _fmt(value)
            rows.append((f"derived.{key}", shown, derived_units[key]))
        return rows


def _mm(metres: float) -> str:
    return f"{1000 * metres:.4g}"


_UNITS = {"diameter": "m", "length": "m", "density": "kg/m^3", "youngs_modulus": "Pa",
          "rpm": "rpm", "time_step": "s", "settle_time": "s"}


def _reject_unknown(section: str, values: dict, source: str = "scene") -> None:
    allowed = [f.name for f in fields(_SECTIONS[section])]
    for key in values:
        if key not in allowed:
            raise SceneError(f"{source}: unknown key {key!r} in section [{section}]; allowed "
                             f"keys are {', '.join(allowed)}")


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise DrumctlError(f"cannot write {value!r} to TOML")  # pragma: no cover


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def read_scene(fh) -> Scene | None:
    """The Scene stored beside the data of an open drumctl file (see :mod:`drumctl.store`).

    Parameters
    ----------
    fh : h5py.File
        An open drumctl file.

    Returns
    -------
    Scene or None
        None when the file carries no scene.
    """
    text = read_attr_text(fh, "scene_toml")
    if text is None:
        return None
    return Scene.from_toml_string(text, source=f"{fh.filename}:scene_toml")
