"""Exceptions raised by drumctl.

Every exception derives from :class:`DrumctlError`, and most also from the
built-in type a caller would expect (``ValueError`` for a bad value,
``TypeError`` for a wrong type, ``OSError`` for a bad file), so that generic
``except ValueError`` code keeps working.
"""

from __future__ import annotations


class DrumctlError(Exception):
    """Base class of every error drumctl raises on purpose."""


class SceneError(DrumctlError, ValueError):
    """A scene parameter is out of range, inconsistent or unknown."""


class SceneTypeError(DrumctlError, TypeError):
    """A scene parameter has the wrong type (e.g. a string where a number belongs)."""


class ValidationError(DrumctlError, ValueError):
    """An argument to a public function has a bad value or shape."""


class SimulationError(DrumctlError, RuntimeError):
    """The DEM stopped because the state became unphysical (NaN, overlap, escape).

    Attributes
    ----------
    checkpoint : object or None
        The last good state before the failure, so that work is not lost.
    """

    def __init__(self, message: str, checkpoint=None):
        super().__init__(message)
        self.checkpoint = checkpoint


class StoreError(DrumctlError, OSError):
    """A drumctl file is missing, truncated, corrupt, of another kind or from a newer schema."""


class ScheduleInfeasibleError(DrumctlError, ValueError):
    """A speed-schedule target cannot be reached within the bounds and horizon.

    Attributes
    ----------
    closest : object or None
        The closest reachable result (schedule and predicted states), when one was computed.
    binding : str
        Which constraint binds.
    """

    def __init__(self, message: str, closest=None, binding: str = ""):
        super().__init__(message)
        self.closest = closest
        self.binding = binding


def check_positive(name: str, value, *, allow_zero: bool = False, exc=SceneError) -> float:
    """Return ``value`` as float if it is a finite positive number, else raise ``exc``.

    The message names the parameter, the value and the allowed range.
    """
    _check_number(name, value)
    v = float(value)
    ok = (v >= 0.0) if allow_zero else (v > 0.0)
    if not ok or v != v or v in (float("inf"), float("-inf")):
        allowed = ">= 0" if allow_zero else "> 0"
        raise exc(f"{name} = {value!r} is not allowed: it must be a finite number {allowed}")
    return v


def check_range(name: str, value, low: float, high: float, *, low_open=False, high_open=False,
                exc=SceneError) -> float:
    """Return ``value`` as float if it lies in the given interval, else raise ``exc``."""
    _check_number(name, value)
    v = float(value)
    above = v > low if low_open else v >= low
    below = v < high if high_open else v <= high
    if not (above and below):
        lb = "(" if low_open else "["
        rb = ")" if high_open else "]"
        raise exc(f"{name} = {value!r} is not allowed: it must lie in {lb}{low}, {high}{rb}")
    return v


def _check_number(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) and not _is_numpy_number(
        value
    ):
        raise SceneTypeError(
            f"{name} = {value!r} has type {type(value).__name__}; a number is required"
        )


def _is_numpy_number(value) -> bool:
    try:
        import numpy as np
    except ImportError:  # pragma: no cover - numpy is a hard dependency
        return False
    return isinstance(value, (np.integer, np.floating))
