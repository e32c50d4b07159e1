"""Chain kinematics: link placements, link Jacobians and their time derivatives.

Frames (SPEC 1): link i's frame sits at its proximal joint with x along the link; the
base frame is link 1's frame (tail tip); joint i sits at the front end of link i, so
the placement of frame i+1 in frame i is ``A_i(q_i) = (Rot(a_i, q_i), [l_i, 0, 0])``.

With ``zeta = [nu_b; q_dot]`` (6 + n_q,) the body twist of link i in its own frame is
``nu_i = J_i zeta``, built by the recursion [2.11]

    J_1 = [I_6 0 ... 0],   J_{i+1} = Ad^-1(A_i) J_i + [0 ... xi_i ... 0],

where ``xi_i = [0; a_i]`` is joint i's screw in frame i+1 (column 6 + i). Its time
derivative follows by differentiating the recursion [2.12]: since
``d/dt Ad^-1(A_i) = -q_dot_i ad_{xi_i} Ad^-1(A_i)``,

    J_dot_{i+1} = Ad^-1(A_i) J_dot_i - q_dot_i ad_{xi_i} J_{i+1}.

Only the first ``6 + i`` columns of ``J_i`` (0-based link i) can be non-zero: link i
moves with the base and joints 0..i-1. The kernels use that.

Indices here are 0-based: link 0 is the tail, joint j joins link j and link j+1.
"""

from __future__ import annotations

import numpy as np

from eely_model.jit import inline_kernel, kernel
from eely_model.layout import POSE_SIZE, POSITION_SIZE, TWIST_SIZE
from eely_model.lie import (
    adjoint_inverse_apply,
    mat3_mul_into,
    quat_to_rot,
    rot_to_quat,
    rotation_about_into,
)


@kernel
def state_parts(x: np.ndarray, n_q: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray, np.ndarray]:
    """``(t_b, p_b, q, nu_b, q_dot)`` views of ``x`` for the compiled kernels."""
    q0 = POSE_SIZE
    z0 = q0 + n_q
    return (x[0:POSITION_SIZE], x[POSITION_SIZE:POSE_SIZE], x[q0:z0],
            x[z0:z0 + TWIST_SIZE], x[z0 + TWIST_SIZE:z0 + TWIST_SIZE + n_q])


@kernel
def chain_placements(q: np.ndarray, axes: np.ndarray,
                     lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Placements of every link frame in the base frame.

    Parameters
    ----------
    q : (n_q,) joint angles [rad].
    axes : (n_q, 3) unit joint axes in the proximal link frame.
    lengths : (n,) link lengths [m].

    Returns
    -------
    r_rel : (n, 3, 3) rotation of link i's frame in the base frame.
    p_rel : (n, 3) origin of link i's frame in the base frame [m].
    r_joint : (n_q, 3, 3) rotation of ``A_j(q_j)``.
    """
    n = lengths.shape[0]
    n_q = n - 1
    r_rel = np.empty((n, 3, 3))
    p_rel = np.zeros((n, 3))
    r_joint = np.empty((max(n_q, 0), 3, 3))
    r_rel[0] = 0.0
    for k in range(3):
        r_rel[0, k, k] = 1.0
    for j in range(n_q):
        rotation_about_into(axes[j], q[j], r_joint[j])
        mat3_mul_into(r_rel[j], r_joint[j], r_rel[j + 1])
        for k in range(3):
            p_rel[j + 1, k] = p_rel[j, k] + r_rel[j, k, 0] * lengths[j]
    return r_rel, p_rel, r_joint


@kernel
def link_jacobians(r_joint: np.ndarray, axes: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Link Jacobians ``J_i`` (n, 6, 6 + n_q) by the recursion [2.11]."""
    n = lengths.shape[0]
    n_z = 5 + n
    jac = np.zeros((n, 6, n_z))
    for k in range(6):
        jac[0, k, k] = 1.0
    for j in range(n - 1):
        _transport_columns(r_joint, j, lengths[j], jac)
        jac[j + 1, 3, 6 + j] = axes[j, 0]
        jac[j + 1, 4, 6 + j] = axes[j, 1]
        jac[j + 1, 5, 6 + j] = axes[j, 2]
    return jac


@inline_kernel
def _transport_columns(r_joint: np.ndarray, j: int, length: float, a: np.ndarray) -> None:
    """``a[j + 1, :, c] = Ad^-1(A_j) a[j, :, c]`` for ``c < 6 + j``, ``A_j = (R_j, [l_j, 0, 0])``.

    :func:`~eely_model.lie.adjoint_inverse_apply`'s operations in its order (the offset's
    zero entries multiplied as there), on indices: a view per column would cost more
    than its arithmetic. The same bits.
    """
    p0 = length
    p1 = 0.0
    p2 = 0.0
    r00, r01, r02 = r_joint[j, 0, 0], r_joint[j, 0, 1], r_joint[j, 0, 2]
    r10, r11, r12 = r_joint[j, 1, 0], r_joint[j, 1, 1], r_joint[j, 1, 2]
    r20, r21, r22 = r_joint[j, 2, 0], r_joint[j, 2, 1], r_joint[j, 2, 2]
    for c in range(6 + j):
        x0, x1, x2 = a[j, 0, c], a[j, 1, c], a[j, 2, c]
        x3, x4, x5 = a[j, 3, c], a[j, 4, c], a[j, 5, c]
        vx = x0 - (p1 * x5 - p2 * x4)
        vy = x1 - (p2 * x3 - p0 * x5)
        vz = x2 - (p0 * x4 - p1 * x3)
        a[j + 1, 0, c] = r00 * vx + r10 * vy + r20 * vz
        a[j + 1, 1, c] = r01 * vx + r11 * vy + r21 * vz
        a[j + 1, 2, c] = r02 * vx + r12 * vy + r22 * vz
        a[j + 1, 3, c] = r00 * x3 + r10 * x4 + r20 * x5
        a[j + 1, 4, c] = r01 * x3 + r11 * x4 + r21 * x5
        a[j + 1, 5, c] = r02 * x3 + r12 * x4 + r22 * x5


@kernel
def link_jacobian_rates(r_joint: np.ndarray, axes: np.ndarray, lengths: np.ndarray,
                        jac: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Time derivatives ``J_dot_i`` (n, 6, 6 + n_q) by the recursion [2.12]."""
    n = lengths.shape[0]
    n_z = 5 + n
    jd = np.zeros((n, 6, n_z))
    for j in range(n - 1):
        _transport_columns(r_joint, j, lengths[j], jd)
        ax0, ax1, ax2 = axes[j, 0] * qd[j], axes[j, 1] * qd[j], axes[j, 2] * qd[j]
        for c in range(6 + j):
            y0, y1, y2 = jac[j + 1, 0, c], jac[j + 1, 1, c], jac[j + 1, 2, c]
            y3, y4, y5 = jac[j + 1, 3, c], jac[j + 1, 4, c], jac[j + 1, 5, c]
            # - q_dot_j ad_{xi_j} y with xi_j = [0; a_j]: [-(a x y_v); -(a x y_w)] q_dot_j
            jd[j + 1, 0, c] -= ax1 * y2 - ax2 * y1
            jd[j + 1, 1, c] -= ax2 * y0 - ax0 * y2
            jd[j + 1, 2, c] -= ax0 * y1 - ax1 * y0
            jd[j + 1, 3, c] -= ax1 * y5 - ax2 * y4
            jd[j + 1, 4, c] -= ax2 * y3 - ax0 * y5
            jd[j + 1, 5, c] -= ax0 * y4 - ax1 * y3
    return jd


@kernel
def link_velocities(r_joint: np.ndarray, axes: np.ndarray, lengths: np.ndarray,
                    nu_b: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Link twists ``nu_i = J_i zeta`` and bias accelerations ``J_dot_i zeta``.

    The vector form of [2.11]-[2.12]: it never builds a Jacobian.

    Returns
    -------
    nu : (n, 6) body twist of every link in its own frame [m/s, rad/s].
    acc : (n, 6) ``J_dot_i zeta`` [m/s^2, rad/s^2].
    """
    n = lengths.shape[0]
    nu = np.zeros((n, 6))
    acc = np.zeros((n, 6))
    nu[0] = nu_b
    offset = np.zeros(3)
    for j in range(n - 1):
        offset[0] = lengths[j]
        adjoint_inverse_apply(r_joint[j], offset, nu[j], nu[j + 1])
        a0, a1, a2 = axes[j, 0], axes[j, 1], axes[j, 2]
        nu[j + 1, 3] += a0 * qd[j]
        nu[j + 1, 4] += a1 * qd[j]
        nu[j + 1, 5] += a2 * qd[j]
        adjoint_inverse_apply(r_joint[j], offset, acc[j], acc[j + 1])
        # - q_dot_j ad_{xi_j} nu_{j+1} with xi_j = [0; a_j]: [a x v; a x w] [2.12]
        y = nu[j + 1]
        acc[j + 1, 0] -= qd[j] * (a1 * y[2] - a2 * y[1])
        acc[j + 1, 1] -= qd[j] * (a2 * y[0] - a0 * y[2])
        acc[j + 1, 2] -= qd[j] * (a0 * y[1] - a1 * y[0])
        acc[j + 1, 3] -= qd[j] * (a1 * y[5] - a2 * y[4])
        acc[j + 1, 4] -= qd[j] * (a2 * y[3] - a0 * y[5])
        acc[j + 1, 5] -= qd[j] * (a0 * y[4] - a1 * y[3])
    return nu, acc


@kernel
def head_pose_of_state(x: np.ndarray, axes: np.ndarray, lengths: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Head frame of a state ``x``: inertial position (3,) [m] and quaternion [w, x, y, z]."""
    n_q = lengths.shape[0] - 1
    t_b, p_b, q, _, _ = state_parts(x, n_q)
    rot_b = quat_to_rot(p_b)
    r_rel, p_rel, _ = chain_placements(q, axes, lengths)
    return t_b + rot_b @ p_rel[n_q], rot_to_quat(rot_b @ r_rel[n_q])
