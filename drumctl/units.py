"""Drum speeds: rpm (the public API) and rad/s (the DEM and the physics), and speed schedules.

Every conversion between the two units goes through here, and so does every check of a speed
schedule (one speed per revolution, rpm) and its text form (``"40x5,150x10"``).
"""

from __future__ import annotations

import math

import numpy as np

from drumctl.errors import ValidationError

RPM_TO_RAD_S = 2.0 * math.pi / 60.0
"""Angular speed in rad/s of one revolution per minute."""


def rpm_to_rad_s(rpm):
    """Drum speed(s) ``rpm`` (a number or an array) in rad/s.

    Parameters
    ----------
    rpm : float or ndarray
        Revolutions per minute.
    """
    return rpm * RPM_TO_RAD_S


def rad_s_to_rpm(omega):
    """Angular speed(s) ``omega`` (a number or an array) in revolutions per minute.

    Parameters
    ----------
    omega : float or ndarray
        Radians per second.
    """
    return omega / RPM_TO_RAD_S


def check_schedule(rpm_schedule, name: str = "rpm_schedule") -> np.ndarray:
    """A speed schedule (one rpm per step) as a 1-D float array, or a ValidationError.

    Parameters
    ----------
    rpm_schedule : array_like, shape (K,) or a number
        Speeds, rpm.
    name : str
        The caller's name for ``rpm_schedule``, for the error message.
    """
    try:
        s = np.asarray(rpm_schedule, dtype=float)
    except (TypeError, ValueError):
        raise ValidationError(f"{name} = {rpm_schedule!r} is not allowed: a 1-D sequence "
                              "of speeds (rpm per revolution) is required") from None
    if s.ndim == 0:
        s = s[None]
    if s.ndim != 1 or not np.all(np.isfinite(s)):
        raise ValidationError(f"{name} has shape {s.shape} or non-finite entries; a 1-D "
                              "sequence of finite speeds is required")
    return s


def parse_schedule(text: str) -> np.ndarray:
    """Parse ``"40x5,150x10,210"`` into one rpm per revolution (``RPMxCOUNT``, count 1 if absent).

    Parameters
    ----------
    text : str
        Items ``RPMxCOUNT`` separated by commas.

    Raises
    ------
    ValidationError
        On an empty or malformed item, a non-finite speed or a count < 1.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValidationError(f"schedule = {text!r} is not allowed: e.g. '40x5,150x10,210x5' "
                              "(rpm x revolutions, comma separated)")
    out: list[float] = []
    for item in text.split(","):
        item = item.strip()
        rpm_s, _, count_s = item.partition("x")
        try:
            rpm = float(rpm_s)
            count = int(count_s) if count_s else 1
        except ValueError:
            raise ValidationError(f"schedule item {item!r} is not allowed: 'RPMxREVOLUTIONS' "
                                  "like '150x10' is required") from None
        if not np.isfinite(rpm) or count < 1:
            raise ValidationError(f"schedule item {item!r} is not allowed: a finite rpm and a "
                                  "revolution count >= 1 are required")
        out.extend([rpm] * count)
    return np.asarray(out)
