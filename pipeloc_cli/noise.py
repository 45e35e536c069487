"""The reading of the paper's noise terms (docs/decisions.md, D1), for the robot and the filters alike.

Eq. 3, 5, 14 and 18 give the noise of a step as ``sigma * magnitude``
(``sigma_x dx``, ``sigma_theta |dtheta|``, ``sigma_psi dx``) and call it a
variance; Table II gives the sigmas in m and rad, the units of a standard
deviation. A scenario's ``noise_reading`` chooses: ``"variance"`` takes the
product as a variance, ``"std"`` as a standard deviation. The simulator and
every filter read it through :func:`std`, so they can never disagree.
"""

from __future__ import annotations

import math

READINGS = ("variance", "std")


def std(sigma: float, magnitude: float, std_reading: bool) -> float:
    """The standard deviation of the noise ``sigma * magnitude`` under the reading (``magnitude >= 0``)."""
    return sigma * magnitude if std_reading else math.sqrt(sigma * magnitude)


def is_std(reading: str) -> bool:
    if reading not in READINGS:
        raise ValueError(f"noise_reading must be one of {READINGS}, got {reading!r}")
    return reading == "std"
