"""The robot's noise models, as the simulator draws them and as the filters match them (docs/decisions.md D1).

Eq. 3, 5, 14 and 18 give the noise of a step as ``sigma * magnitude``
(``sigma_x dx``, ``sigma_theta |dtheta|``, ``sigma_psi dx``) and call it a
variance; Table II gives the sigmas in m and rad, the units of a standard
deviation. A scenario's ``noise_reading`` chooses: ``"std"`` (the default)
takes the product as a standard deviation, ``"variance"`` as a variance. The
simulator and every filter read it through :func:`std` and
:func:`heading_std`, so they can never disagree.

Matching (D17): a filter's parameters follow the robot's model. Under eq. 3
the filters' Gaussian ``sigma_psi`` is Table II's ``1.2 sigma_x``; under eq.
4 (integrated uniform noise, a drift) the filters either carry a drift state
per particle (:func:`drift_step`) or, where they cannot (the grid filter) or
the user asks for a Gaussian, take the drift's long-run variance per step,
``u_x^2 / 3``, whatever ``k_v`` (:func:`matched_sigma_psi`).
"""

from __future__ import annotations

import math

import numpy as np

READINGS = ("variance", "std")

#: Table II widens the filters' motion noise by 1.2 over the robot's (sigma_psi = 1.2 sigma_x).
TABLE_II_FACTOR = 1.2


def is_std(reading: str) -> bool:
    if reading not in READINGS:
        raise ValueError(f"noise_reading must be one of {READINGS}, got {reading!r}")
    return reading == "std"


def std(sigma: float, magnitude: float, std_reading: bool) -> float:
    """The standard deviation of the noise ``sigma * magnitude`` under the reading (``magnitude >= 0``)."""
    return sigma * magnitude if std_reading else math.sqrt(sigma * magnitude)


def heading_std(sigma, floor: float, angles, std_reading: bool):
    """Std of a measured heading change made of parts (a bend and a turn, each read by eq. 5), plus a floor.

    The parts are measured with independent noise, so their variances add:
    ``sqrt(sigma * sum|a| + floor^2)`` under the variance reading (the floor,
    Table II's ``sigma_omega_min = 0.1 rad``, a std, squared), and
    ``sigma * hypot(a...) + floor`` under the std reading (eq. 14's
    ``sigma_omega dtheta + sigma_omega_min``, each term a std). ``sigma`` may
    be an array.
    """
    if std_reading:
        return sigma * math.hypot(*angles) + floor
    return np.sqrt(sigma * sum(abs(a) for a in angles) + floor * floor)


def drift_long_run_std(u: float) -> float:
    """Per-step std of a Gaussian walk with eq. 4's long-run variance: ``u / sqrt(3)`` (the variance of
    U[-u, u]; the AR(1) filter ``(1 - k) / (1 - k z^-1)`` has gain 1 at zero frequency, whatever k)."""
    return u / math.sqrt(3.0)


def sigma_for_std(step_std: float, dx: float, std_reading: bool) -> float:
    """The ``sigma`` whose ``sigma * dx`` gives ``step_std`` under the reading (inverse of :func:`std`)."""
    if dx <= 0:
        return 0.0
    return step_std / dx if std_reading else step_std * step_std / dx


def matched_sigma_psi(scenario: dict) -> float:
    """``sigma_psi: matched``: Table II's ``1.2 sigma_x`` under eq. 3; under eq. 4 the sigma whose Gaussian
    step has 1.2 times the drift's long-run std at the commanded step."""
    robot = scenario["robot"]
    if robot["motion_noise"] == "gaussian":
        return TABLE_II_FACTOR * float(robot["sigma_x"])
    s = TABLE_II_FACTOR * drift_long_run_std(float(robot["u_x"]))
    return sigma_for_std(s, float(robot["dx"]), is_std(scenario["noise_reading"]))


def drift_step(b, k: float, u: float, uniform):
    """Eq. 4: ``v_t = k v_{t-1} + (1 - k) u (2 U - 1)``, ``uniform`` ~ U[0, 1) (scalars or arrays)."""
    return k * b + (1.0 - k) * u * (2.0 * uniform - 1.0)
