"""Operational-space tasks [ch. 6] (SPEC 2): coordinate error, Jacobian and drift.

Every task gives, at a state and a reference, the error ``e`` (m,), its rate ``e_dot``
(m,), the task Jacobian ``J`` (m, n_z) and the drift ``h`` (m,) such that

    e_dd = J zeta_dot + h,   i.e.  h = J_dot zeta - x_dd_d  (plus the reference's own terms),

so that a law that wants ``e_dd = a`` asks for ``J zeta_dot = a - h``. The PID law uses
``h`` for its compensation (``c_x`` of [3.13] is ``M_x (J M^-1 C zeta - J_dot zeta)``);
the sliding-mode laws use ``s = e + e_dot`` only [4.3].

End-effector (m = 6): ``x = [t_h; eps]`` [6.12]. The orientation error is the vector part
``eps~`` of ``p~ = p_d^* (x) p`` [6.15]-[6.17]; its rate is ``1/2 (eta~ I + S(eps~)) omega~``
with ``omega~ = omega - R~^T omega_d`` in the head frame (R~ = R_d^T R). Decision: the
orientation rows of J use ``p~`` (the error quaternion), not ``p``: the two coincide when
``p_d`` is the identity, and only the error form makes ``e_dot = J zeta - (reference)``
exact for a rotated reference (SPEC 2 prints the ``p`` form).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from eely_model.jit import kernel
from eely_model.lie import quat_multiply, quat_to_rot, rot_to_quat, skew

TASK_KINDS = ("head", "joints", "sigma")
"""Task kinds: end-effector pose, joint angles, actuation index."""


class TaskTerms(NamedTuple):
    """Error, error rate, Jacobian (m, n_z) and drift ``h`` of one task (see module doc)."""

    e: np.ndarray
    e_dot: np.ndarray
    J: np.ndarray
    h: np.ndarray


@dataclass(frozen=True)
class TaskSpec:
    """One task in a priority list.

    Attributes
    ----------
    kind : ``head``, ``joints`` or ``sigma``.
    set_based : the task is switched on and off by the set-based supervisor (sigma only).
    """

    kind: str
    set_based: bool = False

    def components(self, n_joints: int) -> tuple[str, ...]:
        """Names of the task's components, in order (errors topics and metrics)."""
        if self.kind == "head":
            return ("x", "y", "z", "ex", "ey", "ez")
        if self.kind == "joints":
            return tuple(f"q{i + 1}" for i in range(n_joints))
        return ("sigma",)

    def size(self, n_joints: int) -> int:
        """Task dimension m."""
        return len(self.components(n_joints))


@kernel
def head_task_terms(t_h: np.ndarray, r_h: np.ndarray, j_h: np.ndarray, j_h_dot: np.ndarray,
                    zeta: np.ndarray, t_d: np.ndarray, t_d_dot: np.ndarray,
                    t_dd_d: np.ndarray, p_d: np.ndarray, w_d: np.ndarray,
                    w_dot_d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray]:
    """End-effector task terms ``(e, e_dot, J, h)`` [6.8], [6.12], [6.15]-[6.17].

    Parameters
    ----------
    t_h, r_h : head position (3,) [m] and rotation (3, 3) head -> world_ned.
    j_h, j_h_dot : (6, n_z) head body-twist Jacobian and its time derivative.
    zeta : (n_z,) generalized velocity.
    t_d, t_d_dot, t_dd_d : (3,) desired position [m], velocity, acceleration (world_ned).
    p_d : (4,) desired unit quaternion [w, x, y, z], desired head -> world_ned.
    w_d, w_dot_d : (3,) desired angular velocity and acceleration in the desired frame.
    """
    n_z = zeta.shape[0]
    twist = j_h @ zeta
    drift = j_h_dot @ zeta
    v = twist[0:3]
    w = twist[3:6]
    e = np.empty(6)
    e_dot = np.empty(6)
    jac = np.empty((6, n_z))
    h = np.empty(6)
    # position rows: t_dot = R v, t_dd = R (S(w) v + v_dot)                       [6.8]
    e[0:3] = t_h - t_d
    e_dot[0:3] = r_h @ v - t_d_dot
    jac[0:3] = r_h @ j_h[0:3]
    h[0:3] = r_h @ (skew(w) @ v + drift[0:3]) - t_dd_d
    # orientation rows: p~ = p_d^* (x) p, shortest rotation (eta~ >= 0)          [6.15]
    p = rot_to_quat(r_h)
    conj = np.array([p_d[0], -p_d[1], -p_d[2], -p_d[3]])
    pe = quat_multiply(conj, p)
    if pe[0] < 0.0:
        pe = -pe
    eta = pe[0]
    eps = pe[1:4].copy()
    r_e = quat_to_rot(pe)                       # R~ = R_d^T R
    wd_h = r_e.T @ w_d                          # omega_d in the head frame
    w_e = w - wd_h                              # omega~
    emat = 0.5 * (eta * np.eye(3) + skew(eps))  # eps~_dot = E omega~              [6.17]
    eps_dot = emat @ w_e
    eta_dot = -0.5 * (eps[0] * w_e[0] + eps[1] * w_e[1] + eps[2] * w_e[2])
    e[3:6] = eps
    e_dot[3:6] = eps_dot
    jac[3:6] = emat @ j_h[3:6]
    w_e_drift = drift[3:6] + skew(w) @ wd_h - r_e.T @ w_dot_d
    h[3:6] = emat @ w_e_drift + 0.5 * (eta_dot * w_e + skew(eps_dot) @ w_e)
    return e, e_dot, jac, h


def joint_jacobian(n_q: int) -> np.ndarray:
    """``J_q = [0_{n_q x 6}  I_{n_q}]`` [6.19] (read-only; constant)."""
    jac = np.zeros((n_q, 6 + n_q))
    jac[:, 6:] = np.eye(n_q)
    jac.flags.writeable = False
    return jac


def joint_task_terms(q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, q_d_dot: np.ndarray,
                     q_dd_d: np.ndarray, jac: np.ndarray | None = None) -> TaskTerms:
    """Joint task [6.19]: ``e = q - q_d``, ``J = [0 I]``, ``h = -q_dd_d`` (angles in rad).

    ``jac`` may pass a precomputed :func:`joint_jacobian`.
    """
    if jac is None:
        jac = joint_jacobian(q.shape[0])
    return TaskTerms(q - q_d, qd - q_d_dot, jac, -np.asarray(q_dd_d, dtype=float))


def sigma_task_terms(sigma: float, j_sigma: np.ndarray, j_sigma_dot: np.ndarray,
                     zeta: np.ndarray, s_d: float, s_d_dot: float, s_dd_d: float
                     ) -> TaskTerms:
    """Actuation-index task [5.14], [5.15]: ``e = sigma - sigma_d``, ``J = J_sigma`` (1, n_z)."""
    return TaskTerms(np.array([sigma - s_d]), np.array([float(j_sigma @ zeta) - s_d_dot]),
                     j_sigma.reshape(1, -1), np.array([float(j_sigma_dot @ zeta) - s_dd_d]))
