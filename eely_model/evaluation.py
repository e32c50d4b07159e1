"""One fused evaluation of everything a controller needs at a state.

:func:`evaluate_all` computes, from one pass over the chain, the dynamics terms of [2.9],
the actuation matrix, the actuation index with its Jacobian and Jacobian rate
[5.14]-[5.28], and the head pose, Jacobian and Jacobian rate. The controller calls it once
per control step.
"""

from __future__ import annotations

import numpy as np

from eely_model.actuation import (
    actuation_derivatives,
    actuation_index_terms,
    actuation_matrix_from_jacobians,
)
from eely_model.arrays import KernelModel, unpack_kernel_model
from eely_model.dynamics import dynamics_terms, mass_matrix_crba
from eely_model.jit import kernel
from eely_model.kinematics import (
    chain_placements,
    link_jacobian_rates,
    link_jacobians,
    state_parts,
)
from eely_model.lie import quat_to_rot


@kernel
def evaluate_all(km: KernelModel, x: np.ndarray, v_c: np.ndarray, v_c_dot: np.ndarray,
                 rates: bool = True
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float,
                            np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                            np.ndarray]:
    """Return ``(M, C zeta, D zeta, g, B, sigma, J_sigma, J_sigma_dot, J_h, J_h_dot, t_h, R_h)``.

    ``J_sigma`` and ``J_sigma_dot`` are (n_z,) rows; ``J_h``, ``J_h_dot`` (6, n_z) map
    ``zeta`` to the head's body twist; ``t_h`` (3,) and ``R_h`` (3, 3) are the head pose in
    the inertial frame.

    With ``rates=False`` only what a model-free task law needs is computed (M, B, sigma,
    J_sigma, J_h and the head pose); ``C zeta``, ``D zeta``, ``g``, ``J_sigma_dot`` and
    ``J_h_dot`` are returned as zeros.
    """
    n = km.lengths.shape[0]
    n_q = n - 1
    t_b, quat, q, nu_b, qd = state_parts(x, n_q)
    rot_b = quat_to_rot(quat)
    r_rel, p_rel, r_joint = chain_placements(q, km.axes, km.lengths)
    jac = link_jacobians(r_joint, km.axes, km.lengths)
    n_z = 6 + n_q
    b = actuation_matrix_from_jacobians(km, jac)
    j_sigma = np.zeros(n_z)
    j_sigma_dot = np.zeros(n_z)
    t_h = t_b + rot_b @ p_rel[n - 1]
    r_h = rot_b @ r_rel[n - 1]
    if not rates:
        m = mass_matrix_crba(km, r_joint, jac)
        db, d2b = actuation_derivatives(km, jac, False)
        sigma, grad, _ = actuation_index_terms(b, db, d2b, np.zeros((n_q, 0)))
        j_sigma[6:] = grad
        zero = np.zeros(n_z)
        return (m, zero, zero.copy(), zero.copy(), b, sigma, j_sigma, j_sigma_dot,
                jac[n - 1].copy(), np.zeros((6, n_z)), t_h, r_h)
    m, c, d, g = dynamics_terms(km, r_rel, r_joint, jac, nu_b, qd, rot_b, v_c, v_c_dot)
    db, d2b = actuation_derivatives(km, jac, True)
    sigma, grad, hv = actuation_index_terms(b, db, d2b, qd.reshape(n_q, 1).copy())
    j_sigma[6:] = grad
    j_sigma_dot[6:] = hv[:, 0]
    jd = link_jacobian_rates(r_joint, km.axes, km.lengths, jac, qd)
    return (m, c, d, g, b, sigma, j_sigma, j_sigma_dot, jac[n - 1].copy(), jd[n - 1].copy(),
            t_h, r_h)


@kernel
def index_and_gradient(km: KernelModel, q: np.ndarray) -> tuple[float, np.ndarray]:
    """``(sigma, d sigma/dq)`` [5.1], [5.14] from the joint angles alone (n_q,).

    The same operations on the same inputs as :func:`evaluate_all`, so the values are equal
    to its ``sigma`` and ``J_sigma[6:]`` bit for bit: a supervisor that receives only the
    joint state decides exactly as one handed the controller's evaluation.
    """
    n_q = km.lengths.shape[0] - 1
    _, _, r_joint = chain_placements(q, km.axes, km.lengths)
    jac = link_jacobians(r_joint, km.axes, km.lengths)
    b = actuation_matrix_from_jacobians(km, jac)
    db, d2b = actuation_derivatives(km, jac, False)
    sigma, grad, _ = actuation_index_terms(b, db, d2b, np.zeros((n_q, 0)))
    return sigma, grad


@kernel
def evaluate_all_packed(floats: np.ndarray, ints: np.ndarray, x: np.ndarray, v_c: np.ndarray,
                        v_c_dot: np.ndarray, rates: bool
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                   float, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                   np.ndarray, np.ndarray]:
    """:func:`evaluate_all` of a packed model (:func:`~eely_model.arrays.pack_kernel_model`)."""
    return evaluate_all(unpack_kernel_model(floats, ints), x, v_c, v_c_dot, rates)


@kernel
def index_and_gradient_packed(floats: np.ndarray, ints: np.ndarray, q: np.ndarray
                              ) -> tuple[float, np.ndarray]:
    """:func:`index_and_gradient` of a packed model."""
    return index_and_gradient(unpack_kernel_model(floats, ints), q)


@kernel
def indices_packed(floats: np.ndarray, ints: np.ndarray, qs: np.ndarray) -> np.ndarray:
    """Sigma [5.1] at each row of ``qs`` (n, n_q), as :func:`index_and_gradient` gives it."""
    km = unpack_kernel_model(floats, ints)
    out = np.empty(qs.shape[0])
    for i in range(qs.shape[0]):
        out[i] = index_and_gradient(km, qs[i])[0]
    return out
