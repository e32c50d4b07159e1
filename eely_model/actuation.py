"""Actuation geometry: B(q), its derivatives, the actuation index and allocation.

``tau = B(q) u`` [2.13]-[2.16] with ``u = [thruster forces (n_t); joint torques (n_q)]``
[N, N m] and ``B = [B_thr | [0_{6 x n_q}; I_{n_q}]]`` (n_z x (n_t + n_q)). Thruster k on
link i with unit wrench ``w_k = [d_k; r_k x d_k]`` (link frame) has the column
``B_thr[:, k] = J_i^T w_k``: its wrench at the base *and* its torque on every joint
between the base and link i (SPEC 1).

Closed-form derivatives (SPEC 2 decision). For j < i let ``xi_j = J_i[:, 6 + j]`` be
joint j's screw in link i's frame. Differentiating the recursion [2.11] gives
``dJ_i/dq_j [:, c] = -ad_{xi_j} J_i[:, c]`` for the columns c < 6 + j (zero otherwise),
so with the co-adjoint action ``ad^T``:

    dB[j][c, k]     = -J_i[:, c] . (ad_{xi_j}^T w_k)                     c < 6 + j
    d2B[j, m][c, k] =  J_i[:, c] . (ad_{xi_b}^T ad_{xi_a}^T w_k)          c < 6 + b

with ``a = max(j, m)``, ``b = min(j, m)`` (symmetric in j, m by the Jacobi identity).

Actuation index ``sigma = det(B B^T)`` [5.1]. With ``G = B B^T = U diag(lambda) U^T``,
``p_k = prod_{l != k} lambda_l`` and ``p_km = prod_{l not in {k, m}} lambda_l`` (the
adjugate and its second-order minors, finite even where G is singular):

    d sigma/dq_j = sum_k p_k (U^T G_j U)_kk                 (= 2 sigma tr(B_j B^+) [5.14])
    d2 sigma/dq_i dq_j = sum_{k != m} p_km (G^_i,kk G^_j,mm - G^_i,km G^_j,km)
                         + sum_k p_k (U^T G_ij U)_kk

where ``G_j = B_j B^T + B B_j^T``, ``G^ = U^T G U``. ``J_sigma = [0_{1x6}, d sigma/dq]`` and
``J_sigma_dot = [0_{1x6}, (H q_dot)^T]`` [5.15], [5.28].
"""

from __future__ import annotations

import numpy as np

from eely_model._jit import kernel
from eely_model.arrays import KernelModel
from eely_model.lie import coadjoint_apply


@kernel
def actuation_matrix_from_jacobians(km: KernelModel, jac: np.ndarray) -> np.ndarray:
    """Full ``B`` (n_z, n_t + n_q) from the link Jacobians."""
    n = km.lengths.shape[0]
    n_q = n - 1
    n_z = 6 + n_q
    n_t = km.thruster_link.shape[0]
    b = np.zeros((n_z, n_t + n_q))
    for k in range(n_t):
        i = km.thruster_link[k]
        w = km.thruster_wrench[k]
        for c in range(6 + i):
            s = 0.0
            for a in range(6):
                s += jac[i, a, c] * w[a]
            b[c, k] = s
    for j in range(n_q):
        b[6 + j, n_t + j] = 1.0
    return b


@kernel
def actuation_derivatives(km: KernelModel, jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``dB/dq`` (n_q, n_z, n_u) and ``d2B/dq dq`` (n_q, n_q, n_z, n_u) in closed form."""
    n = km.lengths.shape[0]
    n_q = n - 1
    n_z = 6 + n_q
    n_t = km.thruster_link.shape[0]
    n_u = n_t + n_q
    db = np.zeros((n_q, n_z, n_u))
    d2b = np.zeros((n_q, n_q, n_z, n_u))
    f = np.empty((max(n_q, 1), 6))
    for k in range(n_t):
        i = km.thruster_link[k]
        w = km.thruster_wrench[k]
        for j in range(i):
            f[j] = coadjoint_apply(jac[i, :, 6 + j], w)
            for c in range(6 + j):
                s = 0.0
                for a in range(6):
                    s += jac[i, a, c] * f[j, a]
                db[j, c, k] = -s
        for a_idx in range(i):
            for b_idx in range(a_idx + 1):
                g2 = coadjoint_apply(jac[i, :, 6 + b_idx], f[a_idx])
                for c in range(6 + b_idx):
                    s = 0.0
                    for a in range(6):
                        s += jac[i, a, c] * g2[a]
                    d2b[a_idx, b_idx, c, k] = s
                    d2b[b_idx, a_idx, c, k] = s
    return db, d2b


@kernel
def _minor_products(lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``p_k = prod_{l != k} lam_l`` (n,) and ``p_km = prod_{l not in {k, m}} lam_l`` (n, n)."""
    n = lam.shape[0]
    p = np.ones(n)
    pkm = np.zeros((n, n))
    for k in range(n):
        for l_idx in range(n):
            if l_idx != k:
                p[k] *= lam[l_idx]
    for k in range(n):
        for m in range(k + 1, n):
            s = 1.0
            for l_idx in range(n):
                if l_idx != k and l_idx != m:
                    s *= lam[l_idx]
            pkm[k, m] = s
            pkm[m, k] = s
    return p, pkm


@kernel
def actuation_index_terms(b: np.ndarray, db: np.ndarray, d2b: np.ndarray,
                          directions: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Actuation index, its gradient and Hessian-times-directions.

    Parameters
    ----------
    b : (n_z, n_u) actuation matrix.
    db, d2b : its first and second derivatives in q.
    directions : (n_q, s) joint-space directions V.

    Returns
    -------
    sigma : float, ``det(B B^T)``.
    grad : (n_q,) ``d sigma / dq``.
    hv : (n_q, s) ``H V`` with H the Hessian of sigma in q.
    """
    n_q = db.shape[0]
    n_z = b.shape[0]
    s_dirs = directions.shape[1]
    gram = b @ b.T
    lam, u = np.linalg.eigh(gram)
    p, pkm = _minor_products(lam)
    sigma = 1.0
    for k in range(n_z):
        sigma *= lam[k]
    y = b.T @ u
    yj = np.empty((n_q, b.shape[1], n_z))
    gh = np.empty((n_q, n_z, n_z))
    grad = np.zeros(n_q)
    for j in range(n_q):
        yj[j] = db[j].T @ u
        gh[j] = yj[j].T @ y
        gh[j] += gh[j].T.copy()
        for k in range(n_z):
            grad[j] += p[k] * gh[j, k, k]
    hv = np.zeros((n_q, s_dirs))
    for s in range(s_dirs):
        ghv = np.zeros((n_z, n_z))
        yv = np.zeros((b.shape[1], n_z))
        for j in range(n_q):
            ghv += directions[j, s] * gh[j]
            yv += directions[j, s] * yj[j]
        for i in range(n_q):
            bij_v = np.zeros(b.shape)
            for j in range(n_q):
                bij_v += directions[j, s] * d2b[i, j]
            ybar = bij_v.T @ u
            acc = 0.0
            for k in range(n_z):
                diag = 0.0
                for r in range(b.shape[1]):
                    diag += ybar[r, k] * y[r, k] + yj[i, r, k] * yv[r, k]
                acc += 2.0 * p[k] * diag
                for m in range(n_z):
                    if m != k:
                        acc += pkm[k, m] * (gh[i, k, k] * ghv[m, m] - gh[i, k, m] * ghv[k, m])
            hv[i, s] = acc
    return sigma, grad, hv


@kernel
def damped_least_squares(b: np.ndarray, tau: np.ndarray, damping: float) -> np.ndarray:
    """``u = B^T (B B^T + lambda^2 I)^-1 tau`` [SPEC 1], bounded even where rank B < n_z."""
    gram = b @ b.T
    for k in range(gram.shape[0]):
        gram[k, k] += damping * damping
    return b.T @ np.linalg.solve(gram, tau)
