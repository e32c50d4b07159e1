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

from eely_model.arrays import KernelModel
from eely_model.jit import inline_kernel, kernel
from eely_model.lie import coadjoint_apply_into
from eely_model.linalg import cholesky, cholesky_solve, cholesky_solve_factored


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
def actuation_derivatives(km: KernelModel, jac: np.ndarray, second: bool = True
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Thruster columns of ``dB/dq`` (n_q, n_z, n_t) and ``d2B/dq dq`` (n_q, n_q, n_z, n_t).

    The joint-torque columns of B are constant, so their derivatives are zero and are not
    stored here (:meth:`EelyModel.actuation_derivatives` pads them back). With
    ``second=False`` the second derivatives are not computed: ``d2B`` is returned empty,
    (n_q, n_q, 0, n_t), which :func:`actuation_index_terms` accepts without directions.
    """
    n = km.lengths.shape[0]
    n_q = n - 1
    n_z = 6 + n_q
    n_t = km.thruster_link.shape[0]
    db = np.zeros((n_q, n_z, n_t))
    d2b = np.zeros((n_q, n_q, n_z, n_t) if second else (n_q, n_q, 0, n_t))
    f = np.empty((max(n_q, 1), 6))
    g2 = np.empty(6)
    for k in range(n_t):
        i = km.thruster_link[k]
        w = km.thruster_wrench[k]
        for j in range(i):
            coadjoint_apply_into(jac[i, :, 6 + j], w, f[j])
            for c in range(6 + j):
                s = 0.0
                for a in range(6):
                    s += jac[i, a, c] * f[j, a]
                db[j, c, k] = -s
        if not second:
            continue
        for a_idx in range(i):
            for b_idx in range(a_idx + 1):
                coadjoint_apply_into(jac[i, :, 6 + b_idx], f[a_idx], g2)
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
def actuation_index_terms_eigen(b: np.ndarray, db: np.ndarray, d2b: np.ndarray,
                                directions: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Actuation index terms by the eigen (adjugate) form: valid even where sigma = 0.

    Arguments and results as :func:`actuation_index_terms`.
    """
    n_q = db.shape[0]
    n_z = b.shape[0]
    n_t = db.shape[2]
    s_dirs = directions.shape[1]
    lam, u = np.linalg.eigh(b @ b.T)
    p, pkm = _minor_products(lam)
    sigma = 1.0
    for k in range(n_z):
        sigma *= lam[k]
    # thruster rows of Y = B^T U and Y_j = B_j^T U (the other rows of Y_j vanish)
    y = np.ascontiguousarray(b[:, :n_t]).T @ u
    yj = np.empty((n_q, n_t, n_z))
    gh = np.empty((n_q, n_z, n_z))
    grad = np.zeros(n_q)
    for j in range(n_q):
        yj[j] = np.ascontiguousarray(db[j]).T @ u
        for k in range(n_z):
            for m in range(k, n_z):
                acc = 0.0
                for r in range(n_t):
                    acc += yj[j, r, k] * y[r, m] + y[r, k] * yj[j, r, m]
                gh[j, k, m] = acc
                gh[j, m, k] = acc
            grad[j] += p[k] * gh[j, k, k]
    hv = np.zeros((n_q, s_dirs))
    ghv = np.empty((n_z, n_z))
    yv = np.empty((n_t, n_z))
    bij_v = np.empty((n_z, n_t))
    for s in range(s_dirs):
        ghv[:, :] = 0.0
        yv[:, :] = 0.0
        for j in range(n_q):
            if directions[j, s] != 0.0:
                ghv += directions[j, s] * gh[j]
                yv += directions[j, s] * yj[j]
        for i in range(n_q):
            bij_v[:, :] = 0.0
            for j in range(n_q):
                if directions[j, s] != 0.0:
                    bij_v += directions[j, s] * d2b[i, j]
            ybar = bij_v.T @ u
            acc = 0.0
            for k in range(n_z):
                diag = 0.0
                for r in range(n_t):
                    diag += ybar[r, k] * y[r, k] + yj[i, r, k] * yv[r, k]
                acc += 2.0 * p[k] * diag
                gik = gh[i, k, k]
                for m in range(n_z):
                    if m != k:
                        acc += pkm[k, m] * (gik * ghv[m, m] - gh[i, k, m] * ghv[k, m])
            hv[i, s] = acc
    return sigma, grad, hv


CHOLESKY_PIVOT_RATIO = 1e-8
"""Smallest/largest Cholesky pivot of B B^T above which the inverse form is used."""


@kernel
def actuation_index_terms_cholesky(b: np.ndarray, db: np.ndarray, d2b: np.ndarray,
                                   directions: np.ndarray, low: np.ndarray
                                   ) -> tuple[float, np.ndarray, np.ndarray]:
    """Actuation index terms by the inverse form, for a well-conditioned ``G = B B^T``.

    Only B's thruster columns R = B_t (n_z, n_t) depend on q, so with
    ``P_i = dB_t/dq_i``, ``Q = G^-1 R``, ``K_i = Q^T P_i``, ``S = R^T Q``, a direction v
    (``P_v = sum v_j P_j``, ``Z = G^-1 P_v``, ``B_iv = sum_j v_j d2B_t/dq_i dq_j``):

        d sigma/dq_i = 2 sigma tr(K_i)                                   [5.14]
        (H v)_i = sigma (4 tr K_i tr K_v - 2 tr(K_v K_i) - 2 tr(P_i^T Z S)
                         + 2 <Q, B_iv> + 2 <P_i, Z>)

    (Frobenius products ``<., .>``); every product is n_z x n_t or n_t x n_t.
    ``low`` is the Cholesky factor of G.
    """
    n_q = db.shape[0]
    n_z = b.shape[0]
    n_t = db.shape[2]
    sigma = 1.0
    for k in range(n_z):
        sigma *= low[k, k] * low[k, k]
    r = np.ascontiguousarray(b[:, :n_t])
    q_mat = cholesky_solve_factored(low, r)
    s_dirs = directions.shape[1]
    if s_dirs == 0:                  # the gradient needs only tr K_i = sum_a sum_e Q_ea P_i,ea
        tr_k = np.zeros(n_q)
        for i in range(n_q):
            db_i = db[i]
            for a in range(n_t):
                k_aa = 0.0                    # K_i[a, a], summed over e in the order below
                for e in range(n_z):
                    k_aa += q_mat[e, a] * db_i[e, a]
                tr_k[i] += k_aa
        return sigma, 2.0 * sigma * tr_k, np.zeros((n_q, 0))
    # row by row, the sums over e in order (contiguous inner loops)
    s_mat = np.zeros((n_t, n_t))                          # R^T Q
    for e in range(n_z):
        for a in range(n_t):
            r_ea = r[e, a]
            for c in range(n_t):
                s_mat[a, c] += r_ea * q_mat[e, c]
    k_mat = np.zeros((n_q, n_t, n_t))                     # K_i = Q^T P_i
    tr_k = np.zeros(n_q)
    for i in range(n_q):
        k_i = k_mat[i]
        db_i = db[i]
        for e in range(n_z):
            for a in range(n_t):
                q_ea = q_mat[e, a]
                for c in range(n_t):
                    k_i[a, c] += q_ea * db_i[e, c]
        for a in range(n_t):
            tr_k[i] += k_i[a, a]
    return sigma, 2.0 * sigma * tr_k, _hessian_products(db, d2b, directions, low, q_mat,
                                                        s_mat, k_mat, tr_k, sigma)


@inline_kernel
def _hessian_products(db: np.ndarray, d2b: np.ndarray, directions: np.ndarray,
                      low: np.ndarray, q_mat: np.ndarray, s_mat: np.ndarray,
                      k_mat: np.ndarray, tr_k: np.ndarray, sigma: float) -> np.ndarray:
    """``H v`` (n_q, s) of :func:`actuation_index_terms_cholesky` for each direction v.

    ``q_mat`` Q = G^-1 R, ``s_mat`` S = R^T Q, ``k_mat`` the K_i and ``tr_k`` their traces.
    """
    n_q = db.shape[0]
    n_z = db.shape[1]
    n_t = db.shape[2]
    s_dirs = directions.shape[1]
    hv = np.zeros((n_q, s_dirs))
    p_v = np.empty((n_z, n_t))
    k_v = np.empty((n_t, n_t))
    b_iv = np.empty((n_z, n_t))
    zs = np.empty((n_z, n_t))
    for s in range(s_dirs):
        p_v[:, :] = 0.0
        k_v[:, :] = 0.0
        tr_kv = 0.0
        for j in range(n_q):
            vj = directions[j, s]
            if vj != 0.0:
                for a in range(n_z):
                    for c in range(n_t):
                        p_v[a, c] += vj * db[j, a, c]
                for a in range(n_t):
                    for c in range(n_t):
                        k_v[a, c] += vj * k_mat[j, a, c]
                tr_kv += vj * tr_k[j]
        z = cholesky_solve_factored(low, p_v)
        zs[:, :] = 0.0
        for a in range(n_z):
            for e in range(n_t):
                z_ae = z[a, e]
                for c in range(n_t):
                    zs[a, c] += z_ae * s_mat[e, c]
        for i in range(n_q):
            b_iv[:, :] = 0.0
            for j in range(n_q):
                vj = directions[j, s]
                if vj != 0.0:
                    d2b_ij = d2b[i, j]
                    for a in range(n_z):
                        for c in range(n_t):
                            b_iv[a, c] += vj * d2b_ij[a, c]
            t_kk = 0.0
            for a in range(n_t):
                for c in range(n_t):
                    t_kk += k_v[a, c] * k_mat[i, c, a]
            t_pzs = 0.0
            t_qb = 0.0
            t_pz = 0.0
            for a in range(n_z):
                for c in range(n_t):
                    t_pzs += db[i, a, c] * zs[a, c]
                    t_qb += q_mat[a, c] * b_iv[a, c]
                    t_pz += db[i, a, c] * z[a, c]
            hv[i, s] = sigma * (4.0 * tr_k[i] * tr_kv - 2.0 * t_kk - 2.0 * t_pzs
                                + 2.0 * t_qb + 2.0 * t_pz)
    return hv


@kernel
def gram_matrix(b: np.ndarray) -> np.ndarray:
    """``G = B B^T`` (n_z, n_z) of a small ``B``, without BLAS, exactly symmetric."""
    n_z, n_u = b.shape
    gram = np.empty((n_z, n_z))
    for r in range(n_z):
        for c in range(r, n_z):
            acc = 0.0
            for k in range(n_u):
                acc += b[r, k] * b[c, k]
            gram[r, c] = acc
            gram[c, r] = acc
    return gram


@kernel
def actuation_index_terms(b: np.ndarray, db: np.ndarray, d2b: np.ndarray,
                          directions: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Actuation index, its gradient and Hessian-times-directions.

    Uses the inverse (Cholesky) form where ``B B^T`` is well conditioned (pivot ratio
    above :data:`CHOLESKY_PIVOT_RATIO`) and the adjugate (eigen) form elsewhere; the two
    agree to rounding (tests cross-check them).

    Parameters
    ----------
    b : (n_z, n_u) actuation matrix, thruster columns first.
    db, d2b : thruster columns of its first and second derivatives in q
        (n_q, n_z, n_t) and (n_q, n_q, n_z, n_t), from :func:`actuation_derivatives`.
    directions : (n_q, s) joint-space directions V.

    Returns
    -------
    sigma : float, ``det(B B^T)``.
    grad : (n_q,) ``d sigma / dq``.
    hv : (n_q, s) ``H V`` with H the Hessian of sigma in q.
    """
    low, ratio = cholesky(gram_matrix(b))
    if ratio > CHOLESKY_PIVOT_RATIO:
        return actuation_index_terms_cholesky(b, db, d2b, directions, low)
    return actuation_index_terms_eigen(b, db, d2b, directions)


@kernel
def damped_least_squares(b: np.ndarray, tau: np.ndarray, damping: float) -> np.ndarray:
    """``u = B^T (B B^T + lambda^2 I)^-1 tau`` [SPEC 1], bounded even where rank B < n_z."""
    gram = b @ b.T
    for k in range(gram.shape[0]):
        gram[k, k] += damping * damping
    return b.T @ cholesky_solve(gram, tau)


INVERSE_ITERATIONS = 6
"""Inverse-iteration sweeps of :func:`smallest_singular_value` (from a fixed start)."""


@kernel
def smallest_singular_value(a: np.ndarray) -> float:
    """An estimate of the smallest singular value ``s_min`` of a wide ``a`` (m, n), m <= n.

    Inverse iteration on ``G = A A^T`` with its Cholesky factor, from the fixed start
    ``(1, ..., 1)`` (so the estimate is a continuous function of ``a``), then the Rayleigh
    quotient; it never lies below the true ``s_min`` and converges fastest exactly where
    it matters, when ``s_min`` is small against the next singular value. 0 where ``G``
    has no Cholesky factor (rank-deficient ``a``).
    """
    m = a.shape[0]
    gram = a @ a.T
    low, ratio = cholesky(gram)
    if not ratio > 0.0:
        return 0.0
    v = np.ones((m, 1)) / np.sqrt(m)
    for _ in range(INVERSE_ITERATIONS):
        w = cholesky_solve_factored(low, v)
        v = w / np.sqrt(np.sum(w * w))
    return float(np.sqrt(max(np.sum(v * (gram @ v)), 0.0)))


@kernel
def adaptive_damping(s_min: float, damping: float, threshold: float) -> float:
    """``lambda_a = lambda sqrt(1 - (s_min / eps)^2)`` for ``s_min < eps``, else 0.

    The damping of the DLS literature (Nakamura and Hanafusa 1986; Chiaverini,
    Siciliano and Egeland 1994): zero while the smallest singular value is above the
    threshold ``eps``, rising smoothly (``lambda_a^2`` is C^1 in ``s_min``) to ``lambda``
    as ``s_min`` falls to zero.
    """
    if s_min >= threshold:
        return 0.0
    r = s_min / threshold
    return damping * np.sqrt(1.0 - r * r)


@kernel
def adaptive_least_squares(b: np.ndarray, tau: np.ndarray, damping: float,
                           threshold: float) -> np.ndarray:
    """Damped least squares with :func:`adaptive_damping` of B's smallest singular value.

    ``u = B^T (B B^T + lambda_a^2 I)^-1 tau``: the exact minimum-norm solution of
    ``B u = tau`` while ``s_min(B) >= eps``, bounded as B loses rank.
    """
    lam = adaptive_damping(smallest_singular_value(b), damping, threshold)
    return damped_least_squares(b, tau, lam)
