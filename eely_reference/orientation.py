"""Orientation references from filtered roll-pitch-yaw (ZYX) angles (SPEC 5).

``R = R_z(psi) R_y(theta) R_x(phi)`` maps the desired head frame to ``world_ned``. The body
angular velocity is ``omega_d = T(Theta)^-1 Theta_dot`` with Fossen's ZYX kinematics
(Fossen 2011, eq. 2.29), and ``omega_dot_d`` its exact time derivative.
"""

from __future__ import annotations

import math

import numpy as np

from eely_model.jit import kernel
from eely_model.lie import quat_to_rpy, rot_to_rpy, rpy_to_quat

__all__ = ["body_acceleration", "body_rate", "orientation_reference", "quat_to_rpy",
           "rot_to_rpy", "rpy_to_quat"]


@kernel
def body_rate(rpy: np.ndarray, rpy_dot: np.ndarray) -> np.ndarray:
    """Body angular velocity ``omega = T(Theta)^-1 Theta_dot`` (3,) [rad/s]."""
    sphi, cphi = math.sin(rpy[0]), math.cos(rpy[0])
    sth, cth = math.sin(rpy[1]), math.cos(rpy[1])
    dphi, dth, dpsi = rpy_dot[0], rpy_dot[1], rpy_dot[2]
    return np.array([dphi - sth * dpsi,
                     cphi * dth + sphi * cth * dpsi,
                     -sphi * dth + cphi * cth * dpsi])


@kernel
def body_acceleration(rpy: np.ndarray, rpy_dot: np.ndarray, rpy_ddot: np.ndarray
                      ) -> np.ndarray:
    """Time derivative of :func:`body_rate` (3,) [rad/s^2]."""
    sphi, cphi = math.sin(rpy[0]), math.cos(rpy[0])
    sth, cth = math.sin(rpy[1]), math.cos(rpy[1])
    dphi, dth, dpsi = rpy_dot[0], rpy_dot[1], rpy_dot[2]
    aphi, ath, apsi = rpy_ddot[0], rpy_ddot[1], rpy_ddot[2]
    return np.array([
        aphi - sth * apsi - cth * dth * dpsi,
        (cphi * ath - sphi * dphi * dth + sphi * cth * apsi
         + cphi * dphi * cth * dpsi - sphi * sth * dth * dpsi),
        (-sphi * ath - cphi * dphi * dth + cphi * cth * apsi
         - sphi * dphi * cth * dpsi - cphi * sth * dth * dpsi),
    ])


@kernel
def orientation_reference(rpy: np.ndarray, rpy_dot: np.ndarray, rpy_ddot: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(p_d (4,), omega_d (3,), omega_dot_d (3,))`` from filtered ZYX angles and rates.

    ``omega_d`` and ``omega_dot_d`` are expressed in the desired head frame [rad/s, rad/s^2].
    """
    return rpy_to_quat(rpy), body_rate(rpy, rpy_dot), body_acceleration(rpy, rpy_dot, rpy_ddot)
