"""Rigid-motion algebra on twists and wrenches (SE(3), se(3)) and unit quaternions.

Conventions (Featherstone/Lynch, linear part first, as the study [2.9]):

* a twist is ``nu = [v; omega]`` (6,), [m/s; rad/s], expressed in a body frame;
* a wrench is ``f = [force; moment]`` (6,), [N; N m], dual to the twist;
* a placement ``T = (R, p)`` maps frame-B coordinates to frame-A coordinates,
  ``x_A = R x_B + p``;
* ``Ad_T = [[R, S(p) R], [0, R]]`` maps B-twists to A-twists, so
  ``Ad_T^-1 = [[R^T, -R^T S(p)], [0, R^T]]``;
* ``ad_xi = [[S(w), S(v)], [0, S(w)]]`` for ``xi = [v; w]`` (the Lie bracket
  ``ad_xi eta = [xi, eta]``); its transpose is the co-adjoint action on wrenches;
* quaternions are ``[w, x, y, z]`` (scalar first, the study's ``[eta; eps]``) and rotate
  body coordinates into the inertial frame.

All functions are numba kernels; inputs are float64 arrays.
"""

from __future__ import annotations

import math

import numpy as np

from eely_model.jit import inline_kernel, kernel


@kernel
def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix ``S(v)`` (3, 3) with ``S(v) w = v x w``."""
    s = np.empty((3, 3))
    skew_into(v[0], v[1], v[2], s)
    return s


@kernel
def skew_into(v0: float, v1: float, v2: float, s: np.ndarray) -> None:
    """:func:`skew` of ``v = (v0, v1, v2)`` into ``s`` (3, 3), every entry written."""
    s[0, 0] = 0.0
    s[0, 1] = -v2
    s[0, 2] = v1
    s[1, 0] = v2
    s[1, 1] = 0.0
    s[1, 2] = -v0
    s[2, 0] = -v1
    s[2, 1] = v0
    s[2, 2] = 0.0


@kernel
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product ``a x b`` of two 3-vectors."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@inline_kernel
def rotation_about_into(axis: np.ndarray, angle: float, r: np.ndarray) -> None:
    """Rotation matrix (3, 3) of ``angle`` [rad] about the unit ``axis`` (Rodrigues), into ``r``."""
    c = np.cos(angle)
    s = np.sin(angle)
    t = 1.0 - c
    x, y, z = axis[0], axis[1], axis[2]
    r[0, 0] = c + x * x * t
    r[0, 1] = x * y * t - z * s
    r[0, 2] = x * z * t + y * s
    r[1, 0] = y * x * t + z * s
    r[1, 1] = c + y * y * t
    r[1, 2] = y * z * t - x * s
    r[2, 0] = z * x * t - y * s
    r[2, 1] = z * y * t + x * s
    r[2, 2] = c + z * z * t


@inline_kernel
def mat3_mul_into(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ b`` for (3, 3) matrices, without BLAS or allocation (``out`` distinct)."""
    for r in range(3):
        a0, a1, a2 = a[r, 0], a[r, 1], a[r, 2]
        for c in range(3):
            out[r, c] = a0 * b[0, c] + a1 * b[1, c] + a2 * b[2, c]


@inline_kernel
def mat3_t_vec(a: np.ndarray, x0: float, x1: float, x2: float) -> tuple[float, float, float]:
    """``a^T x`` for a (3, 3) matrix and the 3-vector ``(x0, x1, x2)``, as three floats."""
    return (a[0, 0] * x0 + a[1, 0] * x1 + a[2, 0] * x2,
            a[0, 1] * x0 + a[1, 1] * x1 + a[2, 1] * x2,
            a[0, 2] * x0 + a[1, 2] * x1 + a[2, 2] * x2)


@inline_kernel
def adjoint_inverse_apply(r: np.ndarray, p: np.ndarray, x: np.ndarray,
                          out: np.ndarray) -> None:
    """``out = Ad_T^-1 x`` for the placement ``T = (r, p)`` and a twist ``x`` (6,)."""
    vx = x[0] - (p[1] * x[5] - p[2] * x[4])
    vy = x[1] - (p[2] * x[3] - p[0] * x[5])
    vz = x[2] - (p[0] * x[4] - p[1] * x[3])
    for k in range(3):
        out[k] = r[0, k] * vx + r[1, k] * vy + r[2, k] * vz
        out[3 + k] = r[0, k] * x[3] + r[1, k] * x[4] + r[2, k] * x[5]


@kernel
def coadjoint_apply_into(xi: np.ndarray, f: np.ndarray, out: np.ndarray) -> None:
    """Co-adjoint action ``ad_xi^T f`` on a wrench ``f = [n; m]``, into ``out`` (6,).

    ``ad_xi^T [n; m] = [n x w; n x v + m x w]`` for ``xi = [v; w]``.
    """
    v0, v1, v2, w0, w1, w2 = xi[0], xi[1], xi[2], xi[3], xi[4], xi[5]
    n0, n1, n2, m0, m1, m2 = f[0], f[1], f[2], f[3], f[4], f[5]
    out[0] = n1 * w2 - n2 * w1
    out[1] = n2 * w0 - n0 * w2
    out[2] = n0 * w1 - n1 * w0
    out[3] = n1 * v2 - n2 * v1 + m1 * w2 - m2 * w1
    out[4] = n2 * v0 - n0 * v2 + m2 * w0 - m0 * w2
    out[5] = n0 * v1 - n1 * v0 + m0 * w1 - m1 * w0


@kernel
def quat_to_rot(qu: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of the quaternion ``[w, x, y, z]`` (normalised first)."""
    r = np.empty((3, 3))
    quat_to_rot_into(qu, 0, r)
    return r


@kernel
def quat_to_rot_into(qu: np.ndarray, at: int, r: np.ndarray) -> None:
    """:func:`quat_to_rot` of the quaternion ``qu[at:at + 4]`` into ``r`` (3, 3)."""
    n = np.sqrt(qu[at] ** 2 + qu[at + 1] ** 2 + qu[at + 2] ** 2 + qu[at + 3] ** 2)
    w, x, y, z = qu[at] / n, qu[at + 1] / n, qu[at + 2] / n, qu[at + 3] / n
    r[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[0, 1] = 2.0 * (x * y - w * z)
    r[0, 2] = 2.0 * (x * z + w * y)
    r[1, 0] = 2.0 * (x * y + w * z)
    r[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[1, 2] = 2.0 * (y * z - w * x)
    r[2, 0] = 2.0 * (x * z - w * y)
    r[2, 1] = 2.0 * (y * z + w * x)
    r[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@kernel
def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` with ``w >= 0`` of a rotation matrix (Shepperd)."""
    qu = np.empty(4)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > max(r[0, 0], r[1, 1], r[2, 2]):
        s = 2.0 * np.sqrt(1.0 + tr)
        qu[0] = 0.25 * s
        qu[1] = (r[2, 1] - r[1, 2]) / s
        qu[2] = (r[0, 2] - r[2, 0]) / s
        qu[3] = (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] >= r[1, 1] and r[0, 0] >= r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        qu[0] = (r[2, 1] - r[1, 2]) / s
        qu[1] = 0.25 * s
        qu[2] = (r[0, 1] + r[1, 0]) / s
        qu[3] = (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] >= r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        qu[0] = (r[0, 2] - r[2, 0]) / s
        qu[1] = (r[0, 1] + r[1, 0]) / s
        qu[2] = 0.25 * s
        qu[3] = (r[1, 2] + r[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        qu[0] = (r[1, 0] - r[0, 1]) / s
        qu[1] = (r[0, 2] + r[2, 0]) / s
        qu[2] = (r[1, 2] + r[2, 1]) / s
        qu[3] = 0.25 * s
    if qu[0] < 0.0:
        qu = -qu
    return qu


@kernel
def quat_rate(qu: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """``p_dot = 1/2 p (x) [0; omega]`` for a body angular velocity ``omega`` [rad/s]."""
    w, x, y, z = qu[0], qu[1], qu[2], qu[3]
    out = np.empty(4)
    out[0] = 0.5 * (-x * omega[0] - y * omega[1] - z * omega[2])
    out[1] = 0.5 * (w * omega[0] + y * omega[2] - z * omega[1])
    out[2] = 0.5 * (w * omega[1] + z * omega[0] - x * omega[2])
    out[3] = 0.5 * (w * omega[2] + x * omega[1] - y * omega[0])
    return out


@kernel
def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a (x) b`` of quaternions ``[w, x, y, z]``."""
    out = np.empty(4)
    quat_multiply_into(a, 0, b[0], b[1], b[2], b[3], out)
    return out


@kernel
def quat_multiply_into(a: np.ndarray, at: int, b0: float, b1: float, b2: float, b3: float,
                       out: np.ndarray) -> None:
    """:func:`quat_multiply` of ``a[at:at + 4]`` and ``b = (b0, b1, b2, b3)`` into ``out`` (4,).

    ``out`` may be ``a`` itself (its entries are read before any is written).
    """
    a0, a1, a2, a3 = a[at], a[at + 1], a[at + 2], a[at + 3]
    out[0] = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    out[1] = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    out[2] = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    out[3] = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0


@kernel
def rpy_to_quat(rpy: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` (4,) of ZYX Euler angles ``[phi, theta, psi]`` [rad]."""
    cr, sr = math.cos(0.5 * rpy[0]), math.sin(0.5 * rpy[0])
    cp, sp = math.cos(0.5 * rpy[1]), math.sin(0.5 * rpy[1])
    cy, sy = math.cos(0.5 * rpy[2]), math.sin(0.5 * rpy[2])
    return np.array([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy])


@kernel
def rot_to_rpy(rot: np.ndarray) -> np.ndarray:
    """ZYX Euler angles ``[phi, theta, psi]`` [rad] (3,) of a rotation matrix (3, 3)."""
    theta = -math.asin(max(-1.0, min(1.0, rot[2, 0])))
    return np.array([math.atan2(rot[2, 1], rot[2, 2]), theta, math.atan2(rot[1, 0], rot[0, 0])])


@kernel
def quat_to_rpy(p: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (3,) [rad] of a unit quaternion ``[w, x, y, z]``."""
    w, x, y, z = p[0], p[1], p[2], p[3]
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([phi, theta, psi])


@kernel
def quats_to_rpy(p: np.ndarray) -> np.ndarray:
    """:func:`quat_to_rpy` of each row of ``p`` (n, 4) ``[w, x, y, z]``: (n, 3) [rad]."""
    out = np.empty((p.shape[0], 3))
    for i in range(p.shape[0]):
        out[i] = quat_to_rpy(p[i])
    return out
