"""Units: drum speed in rpm (the public API) and rad/s (the DEM and the physics).

Every conversion between the two goes through here.
"""

from __future__ import annotations

import math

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
