"""Operational-space matrices, projectors and the priority composition [ch. 3] (SPEC 3).

For a task with Jacobian J_x (m, n_z) and the mass matrix M (n_z, n_z):

    M_x = (J_x M^-1 J_x^T)^-1                         [3.13]
    J_bar_x = M^-1 J_x^T M_x                          [3.15]
    N_x = I - J_x^T J_bar_x^T                         [3.17]

and for a priority list a > b > c > ... the torque is

    tau = tau_a + N_a tau_b + N_ab tau_c + ...        [3.18], [3.21]

with N_ab the projector of the augmented Jacobian [J_a; J_b]. ``N_{a..i}`` annihilates
the task-space accelerations of tasks a..i: ``J_a M^-1 N_ab tau = 0`` for any tau.

Where ``J_x M^-1 J_x^T`` is singular (an augmented Jacobian without full row rank), M_x is
its pseudo-inverse (eigenvalues below ``1e-12`` of the largest dropped), so the projector
still removes every direction the tasks span.
"""

from __future__ import annotations

import numpy as np

from eely_model.jit import kernel
from eely_model.linalg import cholesky, cholesky_solve_factored

PSEUDO_INVERSE_RCOND = 1e-12
"""Relative eigenvalue threshold below which M_x is taken as a pseudo-inverse."""


@kernel
def spd_inverse(a: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive semi-definite ``a`` (pseudo-inverse if singular)."""
    m = a.shape[0]
    low, ratio = cholesky(a)
    if ratio > PSEUDO_INVERSE_RCOND:
        return cholesky_solve_factored(low, np.eye(m))
    vals, vecs = np.linalg.eigh(0.5 * (a + a.T))
    top = max(vals.max(), 0.0)
    out = np.zeros((m, m))
    for k in range(m):
        if vals[k] > PSEUDO_INVERSE_RCOND * top and vals[k] > 0.0:
            v = vecs[:, k]
            out += np.outer(v, v) / vals[k]
    return out


@kernel
def mass_inverse(mass: np.ndarray) -> np.ndarray:
    """``M^-1`` (n_z, n_z) of an SPD mass matrix, by its Cholesky factor."""
    low, _ = cholesky(mass)
    return cholesky_solve_factored(low, np.eye(mass.shape[0]))


@kernel
def task_inertia(minv: np.ndarray, jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(J M^-1 (m, n_z), M_x (m, m))`` of one (possibly augmented) task Jacobian."""
    jm = jac @ minv                       # J M^-1
    return jm, spd_inverse(jm @ jac.T)    # M_x                              [3.13]


@kernel
def task_projector(minv: np.ndarray, jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(M_x (m, m), N_x (n_z, n_z))`` of one (possibly augmented) task Jacobian."""
    n = minv.shape[0]
    jm, lam = task_inertia(minv, jac)
    jbar = jm.T @ lam                     # J_bar = M^-1 J^T M_x             [3.15]
    proj = np.eye(n) - jac.T @ jbar.T     # N = I - J^T J_bar^T             [3.17]
    return lam, proj


@kernel
def operational_space(mass: np.ndarray, jac: np.ndarray, splits: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Operational-space quantities of a priority list of tasks.

    Parameters
    ----------
    mass : (n_z, n_z) mass matrix M (SPD).
    jac : (m, n_z) the task Jacobians stacked in priority order (highest first).
    splits : (k + 1,) int row offsets; task i owns rows ``splits[i]:splits[i + 1]``.

    Returns
    -------
    minv : (n_z, n_z) M^-1.
    lam : (m, m) block diagonal of the task inertias M_x.
    own : (k, n_z, n_z) each task's own projector N_x.
    aug : (k, n_z, n_z) the augmented projectors N_a, N_ab, N_abc, ...
    """
    n = mass.shape[0]
    k = splits.shape[0] - 1
    m = jac.shape[0]
    minv = mass_inverse(mass)
    lam = np.zeros((m, m))
    own = np.empty((k, n, n))
    aug = np.empty((k, n, n))
    for i in range(k):
        a, b = splits[i], splits[i + 1]
        lam_i, own_i = task_projector(minv, jac[a:b])
        lam[a:b, a:b] = lam_i
        own[i] = own_i
        if i == 0:
            aug[i] = own_i
        else:
            _, aug[i] = task_projector(minv, jac[0:b])
    return minv, lam, own, aug


@kernel
def task_inertias(mass: np.ndarray, jac: np.ndarray, splits: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``(M^-1, M_x)`` of :func:`operational_space`, bit for bit, without its projectors.

    ``M_x`` (m, m) is block diagonal, each task's ``(J_x M^-1 J_x^T)^-1`` [3.13] from
    :func:`task_inertia`, as :func:`task_projector` forms it.
    """
    k = splits.shape[0] - 1
    m = jac.shape[0]
    minv = mass_inverse(mass)
    lam = np.zeros((m, m))
    for i in range(k):
        a, b = splits[i], splits[i + 1]
        _, lam_i = task_inertia(minv, jac[a:b])
        lam[a:b, a:b] = lam_i
    return minv, lam


@kernel
def compose_torque_parts(jac: np.ndarray, splits: np.ndarray, force: np.ndarray,
                         own: np.ndarray, aug: np.ndarray, k_dis: np.ndarray,
                         zeta: np.ndarray) -> np.ndarray:
    """Each task's contribution ``N_{<i} (J_i^T f_i - N_i K_dis,i zeta)`` (k, n_z) [3.18].

    Parameters
    ----------
    jac, splits : stacked task Jacobians (m, n_z) and row offsets (k + 1,).
    force : (m,) stacked task forces f_x.
    own, aug : (k, n_z, n_z) own and augmented projectors from :func:`operational_space`.
    k_dis : (k,) Khatib null-space damping gains [N s/m] (0 for no damping).
    zeta : (n_z,) generalized velocity.
    """
    n = jac.shape[1]
    k = splits.shape[0] - 1
    parts = np.zeros((k, n))
    for i in range(k):
        a, b = splits[i], splits[i + 1]
        tau_i = jac[a:b].T @ force[a:b]
        if k_dis[i] != 0.0:
            tau_i -= k_dis[i] * (own[i] @ zeta)
        if i == 0:
            parts[i] = tau_i
        else:
            parts[i] = aug[i - 1] @ tau_i
    return parts


@kernel
def needed_torque_parts(mass: np.ndarray, jac: np.ndarray, splits: np.ndarray,
                        force: np.ndarray, k_dis: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """:func:`compose_torque_parts` of :func:`operational_space`'s projectors, bit for bit.

    Only the projectors the parts use are computed: task i's own ``N_i`` where
    ``K_dis,i != 0`` and the augmented ``N_{<i}`` of every task but the first (so the
    last task's augmented projector is never formed, and one undamped task needs no
    ``M^-1`` at all). Each is formed by the same calls on the same values as there.
    Arguments as :func:`compose_torque_parts`'s, with ``mass`` (n_z, n_z) M.
    """
    n = jac.shape[1]
    k = splits.shape[0] - 1
    needs = k > 1
    for i in range(k):
        needs = needs or k_dis[i] != 0.0
    minv = mass_inverse(mass) if needs else np.empty((0, 0))
    parts = np.zeros((k, n))
    for i in range(k):
        a, b = splits[i], splits[i + 1]
        tau_i = jac[a:b].T @ force[a:b]
        if k_dis[i] != 0.0:
            _, own_i = task_projector(minv, jac[a:b])                     # N_i [3.17]
            tau_i -= k_dis[i] * (own_i @ zeta)
        if i == 0:
            parts[i] = tau_i
        else:
            _, aug_prev = task_projector(minv, jac[0:a])                 # N_{<i} [3.21]
            parts[i] = aug_prev @ tau_i
    return parts


@kernel
def sum_parts(parts: np.ndarray) -> np.ndarray:
    """``tau = sum_i parts[i]``, added in priority order."""
    tau = np.zeros(parts.shape[1])
    for i in range(parts.shape[0]):
        tau += parts[i]
    return tau


@kernel
def compose_torques(jac: np.ndarray, splits: np.ndarray, force: np.ndarray, own: np.ndarray,
                    aug: np.ndarray, k_dis: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """``tau = sum_i N_{<i} (J_i^T f_i - N_i K_dis,i zeta)`` [3.18], [3.21], [8.5].

    The sum of :func:`compose_torque_parts` (same arguments).
    """
    return sum_parts(compose_torque_parts(jac, splits, force, own, aug, k_dis, zeta))


@kernel
def blend_set_based(tau_s: np.ndarray, proj_s: np.ndarray, parts_e: np.ndarray,
                    activation: float) -> np.ndarray:
    """Parts of ``tau = A tau_s + (I - A J_s^T J_bar_s^T) tau_e`` (SPEC 13), (1 + k, n_z).

    ``tau_s``: the set-based task's own torque ``J_s^T f_s - N_s K_dis zeta``; ``proj_s``:
    its projector ``N_s = I - J_s^T J_bar_s^T`` [3.17]; ``parts_e``: the contributions of the
    hierarchy without it; ``activation``: A in [0, 1]. ``(I - A (I - N_s)) tau_e =
    (1 - A) tau_e + A N_s tau_e``: tau_e at A = 0, ``tau_s + N_s tau_e`` at A = 1.
    """
    k, n = parts_e.shape
    out = np.zeros((k + 1, n))
    out[0] = activation * tau_s
    for i in range(k):
        out[i + 1] = (1.0 - activation) * parts_e[i] + activation * (proj_s @ parts_e[i])
    return out
