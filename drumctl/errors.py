"""Exceptions raised by drumctl.

Every exception derives from :class:`DrumctlError`, and most also from the
built-in type a caller would expect (``ValueError`` for a bad value,
``TypeError`` for a wrong type, ``OSError`` for a bad file), so that generic
``except ValueError`` code keeps working.
"""

from __future__ import annotations

import math

import numpy as np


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

    Parameters
    ----------
    message : str
        What went wrong.
    checkpoint : object, optional
        The last good state.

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

    Parameters
    ----------
    message : str
        What is out of reach and why.
    closest : object, optional
        The closest reachable result.
    binding : str
        Which constraint binds.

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


def is_integer(value) -> bool:
    """True for a Python or NumPy integer, False for a bool and anything else.

    ``bool`` is a subclass of ``int``, so ``True`` would pass a plain ``isinstance`` check and
    silently count as 1.

    Parameters
    ----------
    value : object
        What the caller gave.
    """
    return not isinstance(value, bool) and isinstance(value, (int, np.integer))


def is_number(value) -> bool:
    """True for a Python or NumPy integer or float, False for a bool and anything else.

    Parameters
    ----------
    value : object
        What the caller gave.
    """
    return not isinstance(value, bool) and isinstance(value, (int, float, np.integer,
                                                              np.floating))


def check_integer(name: str, value, minimum: int | None = None, maximum: int | None = None, *,
                  what: str = "an integer", exc=ValidationError) -> int:
    """Return ``value`` as int if it is an integer in ``[minimum, maximum]``, else raise ``exc``.

    Parameters
    ----------
    name : str
        The parameter, as the message names it.
    value : object
        What the caller gave.
    minimum, maximum : int, optional
        Inclusive bounds (None: unbounded).
    what : str
        What the parameter must be, e.g. ``"an integer number of samples"``.
    exc : type
        The exception raised.
    """
    ok = is_integer(value) and (minimum is None or value >= minimum) and (
        maximum is None or value <= maximum)
    if not ok:
        if maximum is not None:
            where = f" in [{minimum}, {maximum}]"
        else:
            where = "" if minimum is None else f" >= {minimum}"
        raise exc(f"{name} = {value!r} is not allowed: it must be {what}{where}")
    return int(value)


def check_finite(name: str, value, *, exc=ValidationError) -> float:
    """Return ``value`` as float if it is a finite number, else raise ``exc``.

    Parameters
    ----------
    name : str
        The parameter, as the message names it.
    value : object
        What the caller gave.
    exc : type
        The exception raised.
    """
    if not is_number(value):
        raise exc(f"{name} = {value!r} is not allowed: a number is required")
    v = float(value)
    if not math.isfinite(v):
        raise exc(f"{name} = {value!r} is not allowed: a finite number is required")
    return v


def check_positive(name: str, value, *, allow_zero: bool = False, exc=SceneError) -> float:
    """Return ``value`` as float if it is a finite positive number, else raise ``exc``.

    The message names the parameter, the value and the allowed range. A value that is no number
    raises :class:`SceneTypeError` for a scene parameter (``exc=SceneError``), ``exc`` otherwise.

    Parameters
    ----------
    name : str
        The parameter, as the message names it.
    value : object
        What the caller gave.
    allow_zero : bool
        Accept 0.
    exc : type
        The exception raised.
    """
    _check_number(name, value, exc)
    v = float(value)
    ok = (v >= 0.0) if allow_zero else (v > 0.0)
    if not ok or not math.isfinite(v):
        allowed = ">= 0" if allow_zero else "> 0"
        raise exc(f"{name} = {value!r} is not allowed: it must be a finite number {allowed}")
    return v


def check_range(name: str, value, low: float, high: float, *, low_open=False, high_open=False,
                exc=SceneError) -> float:
    """Return ``value`` as float if it lies in the given interval, else raise ``exc``.

    Parameters
    ----------
    name : str
        The parameter, as the message names it.
    value : object
        What the caller gave.
    low, high : float
        The interval's ends.
    low_open, high_open : bool
        Leave that end out of the interval.
    exc : type
        The exception raised (a value that is no number: see :func:`check_positive`).
    """
    _check_number(name, value, exc)
    v = float(value)
    above = v > low if low_open else v >= low
    below = v < high if high_open else v <= high
    if not (above and below):
        lb = "(" if low_open else "["
        rb = ")" if high_open else "]"
        raise exc(f"{name} = {value!r} is not allowed: it must lie in {lb}{low}, {high}{rb}")
    return v


# The type error that goes with a value error: a scene's wrong type has its own class.
_TYPE_ERRORS = {SceneError: SceneTypeError}


def _check_number(name: str, value, exc) -> None:
    if not is_number(value):
        raise _TYPE_ERRORS.get(exc, exc)(
            f"{name} = {value!r} has type {type(value).__name__}; a number is required")
