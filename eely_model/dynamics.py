"""Articulated-body dynamics ``M(q) zeta_dot + C zeta + D zeta + g = tau`` [2.9].

Every term is the projection of per-link wrenches through the link Jacobians:

* ``M = sum J_i^T M_i J_i`` with ``M_i = M_RB,i + M_A,i``, computed by composite rigid
  bodies (:func:`mass_matrix_crba`; the sum itself is :func:`mass_matrix_from_jacobians`);
* ``C(q, zeta) zeta = sum J_i^T (M_i J_dot_i zeta - W(M_i nu_i) nu_i)`` [2.10];
* ``D(q, zeta) zeta = sum J_i^T D_i(nu_r,i) nu_r,i``;
* ``g(eta_b, q) = sum J_i^T g_i``, ``g_i = -[(W - B) e; W r_g x e - B r_b x e]`` with
  ``e = R_i^T [0, 0, 1]`` the gravity direction (inertial NED +z, down) in link i's frame.

With an ocean current ``v_c`` (inertial frame, [m/s]) the drag and the added-mass terms
see the relative twist ``nu_r,i = nu_i - [R_i^T v_c; 0]`` (Fossen's form
``M_A nu_r_dot + C_A(nu_r) nu_r``); with ``nu_r_dot = nu_dot + [w x v_cb - R_i^T v_c_dot; 0]``
the extra added-mass terms are part of the bias ``C zeta``.

The per-link loops allocate nothing and call no BLAS routine (3x3 and 6x6 products are
written out): numba's calls into BLAS for such small products, and the temporaries of
array expressions, cost more than their arithmetic.
"""

from __future__ import annotations

import numpy as np

from eely_model.arrays import KernelModel, unpack_kernel_model
from eely_model.hydrodynamics import add_link_damping
from eely_model.jit import inline_kernel, kernel
from eely_model.kinematics import (
    chain_placements,
    link_jacobians,
    link_velocities,
    state_parts,
)
from eely_model.layout import POSE_SIZE, POSITION_SIZE
from eely_model.lie import mat3_t_vec, quat_rate, quat_to_rot
from eely_model.linalg import cholesky, cholesky_solve, cholesky_solve_factored


@inline_kernel
def add_projected(jac: np.ndarray, i: int, n_cols: int, wrench: np.ndarray,
                  out: np.ndarray) -> None:
    """``out[:n_cols] += J_i[:, :n_cols]^T wrench`` (``J_i = jac[i]``, read on indices)."""
    for c in range(n_cols):
        s = 0.0
        for a in range(6):
            s += jac[i, a, c] * wrench[a]
        out[c] += s


@inline_kernel
def mat6_vec_pair(m: np.ndarray, x: np.ndarray, y: np.ndarray, mx: np.ndarray,
                  my: np.ndarray) -> None:
    """``mx = m x`` and ``my = m y`` for a (6, 6) ``m``, in one pass, without allocating.

    The zero entries of ``m`` are skipped (a link's inertia has 10 of 36, its added mass 9):
    a sum that starts at +0 is never -0, so adding a product ``0 x_c = +-0`` leaves it as it
    is, and skipping it gives the dense loop's bits for finite ``x``, ``y`` (the branches
    follow the same pattern on every call, so they predict well).
    """
    for r in range(6):
        sx = 0.0
        sy = 0.0
        for c in range(6):
            m_rc = m[r, c]
            if m_rc != 0.0:
                sx += m_rc * x[c]
                sy += m_rc * y[c]
        mx[r] = sx
        my[r] = sy


@inline_kernel
def current_wrench(m_a: np.ndarray, r_rel_i: np.ndarray, nu_i: np.ndarray, v_cb: np.ndarray,
                   v_cb_dot: np.ndarray, nu_r: np.ndarray, h_r: np.ndarray, h_i: np.ndarray,
                   wrench: np.ndarray) -> None:
    """The added-mass terms of a current on link i, in place, without allocating.

    ``v_cb``, ``v_cb_dot`` (3,) are the current and its rate in the base frame
    (``R_b^T v_c``, ``R_b^T v_c_dot``) and ``r_rel_i`` link i's rotation in the base frame,
    so that ``R_i^T v_c = r_rel_i^T v_cb``. ``nu_r = nu_i - [R_i^T v_c; 0]`` (written into
    ``nu_r``), and ``wrench += M_A a_c - W(M_A nu_r) nu_r + W(M_A nu_i) nu_i`` with
    ``a_c = [w x R_i^T v_c - R_i^T v_c_dot; 0]`` (module docstring); ``h_r``, ``h_i`` (6,)
    are scratch.
    """
    vb0, vb1, vb2 = mat3_t_vec(r_rel_i, v_cb[0], v_cb[1], v_cb[2])
    vd0, vd1, vd2 = mat3_t_vec(r_rel_i, v_cb_dot[0], v_cb_dot[1], v_cb_dot[2])
    w0, w1, w2 = nu_i[3], nu_i[4], nu_i[5]
    a0 = w1 * vb2 - w2 * vb1 - vd0
    a1 = w2 * vb0 - w0 * vb2 - vd1
    a2 = w0 * vb1 - w1 * vb0 - vd2
    nu_r[0] = nu_i[0] - vb0
    nu_r[1] = nu_i[1] - vb1
    nu_r[2] = nu_i[2] - vb2
    mat6_vec_pair(m_a, nu_r, nu_i, h_r, h_i)
    for r in range(6):
        wrench[r] += m_a[r, 0] * a0 + m_a[r, 1] * a1 + m_a[r, 2] * a2
    add_momentum_cross(h_r, nu_r, -1.0, wrench)      # - W(h_r) nu_r + W(h_i) nu_i [2.10]
    add_momentum_cross(h_i, nu_i, 1.0, wrench)


@inline_kernel
def add_momentum_cross(h: np.ndarray, nu: np.ndarray, sign: float, out: np.ndarray) -> None:
    """``out += sign W(h) nu`` with ``W(h) = [[0, S(h_v)], [S(h_v), S(h_w)]]`` [2.10], in place.

    For a body with (added) inertia ``M`` the Coriolis-centripetal wrench is
    ``C(nu) nu = -W(M nu) nu``; ``nu^T W(h) nu = 0`` keeps the energy balance.
    """
    hv0, hv1, hv2, hw0, hw1, hw2 = h[0], h[1], h[2], h[3], h[4], h[5]
    v0, v1, v2, x0, x1, x2 = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    out[0] += sign * (hv1 * x2 - hv2 * x1)
    out[1] += sign * (hv2 * x0 - hv0 * x2)
    out[2] += sign * (hv0 * x1 - hv1 * x0)
    out[3] += sign * (hv1 * v2 - hv2 * v1 + hw1 * x2 - hw2 * x1)
    out[4] += sign * (hv2 * v0 - hv0 * v2 + hw2 * x0 - hw0 * x2)
    out[5] += sign * (hv0 * v1 - hv1 * v0 + hw0 * x1 - hw1 * x0)


@kernel
def mass_matrix_from_jacobians(km: KernelModel, jac: np.ndarray) -> np.ndarray:
    """``M = sum_i J_i^T M_i J_i`` (n_z, n_z) [kg, kg m, kg m^2], as defined.

    The reference :func:`mass_matrix_crba` (which the dynamics use) is tested against;
    about three times its products.
    """
    n = km.lengths.shape[0]
    n_z = 5 + n
    m_out = np.zeros((n_z, n_z))
    mj = np.empty((6, n_z))
    for i in range(n):
        n_cols = 6 + i
        m_i = km.mass[i]
        for a in range(6):
            for c in range(n_cols):
                s = 0.0
                for b in range(6):
                    s += m_i[a, b] * jac[i, b, c]
                mj[a, c] = s
        for c1 in range(n_cols):
            for c2 in range(c1, n_cols):
                s = 0.0
                for a in range(6):
                    s += jac[i, a, c1] * mj[a, c2]
                m_out[c1, c2] += s
    for c1 in range(n_z):
        for c2 in range(c1):
            m_out[c1, c2] = m_out[c2, c1]
    return m_out


@inline_kernel
def rotate_block(r: np.ndarray, blk: np.ndarray, r0: int, c0: int, tmp: np.ndarray,
                 out: np.ndarray) -> None:
    """``out = R B R^T`` for the (3, 3) block ``B = blk[r0:r0+3, c0:c0+3]``; ``tmp`` scratch."""
    for a in range(3):
        for b in range(3):
            tmp[a, b] = (blk[r0 + a, c0] * r[b, 0] + blk[r0 + a, c0 + 1] * r[b, 1]
                         + blk[r0 + a, c0 + 2] * r[b, 2])
    for a in range(3):
        for b in range(3):
            out[a, b] = r[a, 0] * tmp[0, b] + r[a, 1] * tmp[1, b] + r[a, 2] * tmp[2, b]


@inline_kernel
def add_transformed_inertia(inertia: np.ndarray, r: np.ndarray, p: np.ndarray,
                            scratch: np.ndarray, out: np.ndarray) -> None:
    """``out += X^T I X`` for ``X = Ad^-1(T)``, ``T = (R, p)``: an inertia moved to frame A.

    ``I`` (6, 6) is a spatial inertia in frame B, ``T`` frame B's placement in frame A. With
    ``Ad_T^-1 = diag(R^T, R^T) [[1, -S(p)], [0, 1]]`` and ``diag(R, R) I diag(R^T, R^T) =
    [[A, B], [B^T, C]]`` (each block rotated): ``X^T I X = [[A, B - A S], [., C + S B +
    (S B)^T - S A S]]`` with ``S = S(p)``. ``scratch`` is (6, 3, 3).
    """
    tmp = scratch[0]
    a_blk = scratch[1]
    b_blk = scratch[2]
    c_blk = scratch[3]
    sa = scratch[4]
    sb = scratch[5]
    rotate_block(r, inertia, 0, 0, tmp, a_blk)
    rotate_block(r, inertia, 0, 3, tmp, b_blk)
    rotate_block(r, inertia, 3, 3, tmp, c_blk)
    p0, p1, p2 = p[0], p[1], p[2]
    # S(p) = [[0, -p2, p1], [p2, 0, -p0], [-p1, p0, 0]]; sa = S A, sb = S B
    for b in range(3):
        sa[0, b] = -p2 * a_blk[1, b] + p1 * a_blk[2, b]
        sa[1, b] = p2 * a_blk[0, b] - p0 * a_blk[2, b]
        sa[2, b] = -p1 * a_blk[0, b] + p0 * a_blk[1, b]
        sb[0, b] = -p2 * b_blk[1, b] + p1 * b_blk[2, b]
        sb[1, b] = p2 * b_blk[0, b] - p0 * b_blk[2, b]
        sb[2, b] = -p1 * b_blk[0, b] + p0 * b_blk[1, b]
    sas = scratch[0]                                       # tmp is free again
    for a in range(3):
        # (S A S)[a, :] = sa[a, :] S
        sas[a, 0] = sa[a, 1] * p2 - sa[a, 2] * p1
        sas[a, 1] = -sa[a, 0] * p2 + sa[a, 2] * p0
        sas[a, 2] = sa[a, 0] * p1 - sa[a, 1] * p0
    # the upper triangle, mirrored: the sum stays exactly symmetric
    for a in range(3):
        for b in range(3):
            top = b_blk[a, b] + sa[b, a]         # B - A S, as A S = -(S A)^T (A = A^T)
            out[a, 3 + b] += top
            out[3 + b, a] += top
        for b in range(a, 3):
            top_left = a_blk[a, b]
            bottom_right = c_blk[a, b] + sb[a, b] + sb[b, a] - sas[a, b]
            out[a, b] += top_left
            out[3 + a, 3 + b] += bottom_right
            if b != a:
                out[b, a] += top_left
                out[3 + b, 3 + a] += bottom_right


@kernel
def mass_matrix_crba(km: KernelModel, r_joint: np.ndarray, jac: np.ndarray) -> np.ndarray:
    """``M = sum_i J_i^T M_i J_i`` (n_z, n_z) by composite rigid bodies (Featherstone's CRBA).

    The composite inertia of links i..n-1 in frame i is ``I^c_i = M_i + X_i^T I^c_(i+1) X_i``
    (``X_i = Ad^-1(A_i)``, :func:`add_transformed_inertia`). The base block is ``I^c_0``, and
    joint j's column, above the diagonal, is ``M[c, 6 + j] = J_(j+1)[:, c]^T I^c_(j+1) S_j``
    (``S_j = [0; a_j]``; every link beyond joint j sees column c through ``J_(j+1)``). About
    a third of :func:`mass_matrix_from_jacobians`'s products, the same matrix up to
    round-off.
    """
    n = km.lengths.shape[0]
    n_z = 5 + n
    comp = km.mass.copy()
    scratch = np.empty((6, 3, 3))
    offset = np.zeros(3)
    for j in range(n - 2, -1, -1):
        offset[0] = km.lengths[j]
        add_transformed_inertia(comp[j + 1], r_joint[j], offset, scratch, comp[j])
    m_out = np.empty((n_z, n_z))
    for a in range(6):
        for b in range(a, 6):
            m_out[a, b] = comp[0, a, b]
            m_out[b, a] = comp[0, a, b]
    force = np.empty(6)
    for j in range(n - 1):
        ic = comp[j + 1]
        a0, a1, a2 = km.axes[j, 0], km.axes[j, 1], km.axes[j, 2]
        for a in range(6):
            force[a] = ic[a, 3] * a0 + ic[a, 4] * a1 + ic[a, 5] * a2
        col = 6 + j
        jac_j = jac[j + 1]
        for c in range(col + 1):
            s = 0.0
            for a in range(6):
                s += jac_j[a, c] * force[a]
            m_out[c, col] = s
            m_out[col, c] = s
    return m_out


@kernel
def dynamics_terms(km: KernelModel, r_rel: np.ndarray, r_joint: np.ndarray, jac: np.ndarray,
                   nu_b: np.ndarray, qd: np.ndarray, rot_b: np.ndarray, v_c: np.ndarray,
                   v_c_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """All terms of [2.9] at one state.

    Parameters
    ----------
    km : the packed model.
    r_rel, r_joint, jac : the chain at q (:func:`chain_placements`, :func:`link_jacobians`).
    qd : (n_q,) joint rates [rad/s].
    nu_b : (6,) base twist in the base frame [m/s, rad/s].
    rot_b : (3, 3) base orientation (base -> inertial NED).
    v_c, v_c_dot : (3,) ocean current and its time derivative, inertial [m/s, m/s^2].

    Returns
    -------
    m, c, d, g : the mass matrix (n_z, n_z) and the wrenches ``C zeta``, ``D zeta``,
        ``g`` (n_z,) [N, N m].
    """
    n = km.lengths.shape[0]
    n_z = 5 + n
    nu, acc = link_velocities(r_joint, km.axes, km.lengths, nu_b, qd)
    m_out = mass_matrix_crba(km, r_joint, jac)
    c_out = np.zeros(n_z)
    d_out = np.zeros(n_z)
    g_out = np.zeros(n_z)
    has_current = (v_c[0] != 0.0 or v_c[1] != 0.0 or v_c[2] != 0.0
                   or v_c_dot[0] != 0.0 or v_c_dot[1] != 0.0 or v_c_dot[2] != 0.0)
    wrench = np.empty(6)
    nu_r = np.empty(6)
    h = np.empty(6)
    h_i = np.empty(6)
    # the current and the gravity direction in the base frame, once
    v_cb = np.empty(3)
    v_cb_dot = np.empty(3)
    v_cb[0], v_cb[1], v_cb[2] = mat3_t_vec(rot_b, v_c[0], v_c[1], v_c[2])
    v_cb_dot[0], v_cb_dot[1], v_cb_dot[2] = mat3_t_vec(rot_b, v_c_dot[0], v_c_dot[1],
                                                       v_c_dot[2])
    for i in range(n):
        n_cols = 6 + i
        r_i = r_rel[i]
        nu_i = nu[i]
        # Coriolis-centripetal and J_dot zeta terms: M_i J_dot_i zeta - W(M_i nu_i) nu_i [2.10]
        mat6_vec_pair(km.mass[i], acc[i], nu_i, wrench, h)
        nu_r[:] = nu_i
        add_momentum_cross(h, nu_i, -1.0, wrench)
        if has_current:
            current_wrench(km.mass_added[i], r_i, nu_i, v_cb, v_cb_dot, nu_r, h, h_i, wrench)
        add_projected(jac, i, n_cols, wrench, c_out)
        # damping with the relative twist
        wrench[:] = 0.0
        add_link_damping(i, nu_r, km.damping_linear, km.drag_surge, km.drag_roll,
                         km.drag_cross, km.quad_x, km.quad_w, wrench)
        add_projected(jac, i, n_cols, wrench, d_out)
        # restoring wrench, gravity along inertial +z (NED): e = R_i^T e_z = r_i^T R_b^T e_z
        e0, e1, e2 = mat3_t_vec(r_i, rot_b[2, 0], rot_b[2, 1], rot_b[2, 2])
        w_i = km.weight[i]
        b_i = km.buoyancy[i]
        g0, g1, g2 = km.r_g[i, 0], km.r_g[i, 1], km.r_g[i, 2]
        c0, c1, c2 = km.r_b[i, 0], km.r_b[i, 1], km.r_b[i, 2]
        wrench[0] = -(w_i - b_i) * e0
        wrench[1] = -(w_i - b_i) * e1
        wrench[2] = -(w_i - b_i) * e2
        wrench[3] = -(w_i * (g1 * e2 - g2 * e1) - b_i * (c1 * e2 - c2 * e1))
        wrench[4] = -(w_i * (g2 * e0 - g0 * e2) - b_i * (c2 * e0 - c0 * e2))
        wrench[5] = -(w_i * (g0 * e1 - g1 * e0) - b_i * (c0 * e1 - c1 * e0))
        add_projected(jac, i, n_cols, wrench, g_out)
    return m_out, c_out, d_out, g_out


@kernel
def generalized_force(km: KernelModel, jac: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``tau = B(q) u`` (n_z,) without forming B (thruster columns ``J_i^T w_k``)."""
    n = km.lengths.shape[0]
    n_q = n - 1
    n_t = km.thruster_link.shape[0]
    tau = np.zeros(6 + n_q)
    wrench = np.empty(6)
    for k in range(n_t):
        i = km.thruster_link[k]
        for a in range(6):                   # w_k u_k, then projected (the same products)
            wrench[a] = km.thruster_wrench[k, a] * u[k]
        add_projected(jac, i, 6 + i, wrench, tau)
    for j in range(n_q):
        tau[6 + j] += u[n_t + j]
    return tau


@kernel
def state_derivative(km: KernelModel, x: np.ndarray, u: np.ndarray, v_c: np.ndarray,
                     v_c_dot: np.ndarray) -> np.ndarray:
    """``x_dot`` for ``x = [t_b (3), p_b (4), q (n_q), nu_b (6), q_dot (n_q)]``.

    ``t_b_dot = R(p_b) v_b``, ``p_b_dot = 1/2 p_b (x) [0; omega_b]`` (T(eta_b) of [2.9]),
    ``zeta_dot = M^-1 (B u - C zeta - D zeta - g)``. ``u`` (n_t + n_q,) [N, N m] is held
    over the step. The quaternion is used as given (normalised for R only).
    """
    n_q = km.lengths.shape[0] - 1
    _, quat, q, nu_b, qd = state_parts(x, n_q)
    rot_b = quat_to_rot(quat)
    r_rel, _, r_joint = chain_placements(q, km.axes, km.lengths)
    jac = link_jacobians(r_joint, km.axes, km.lengths)
    m, c, d, g = dynamics_terms(km, r_rel, r_joint, jac, nu_b, qd, rot_b, v_c, v_c_dot)
    tau = generalized_force(km, jac, u)
    xdot = np.empty_like(x)
    z0 = POSE_SIZE + n_q                     # zeta's offset (eely_model.layout)
    xdot[0:POSITION_SIZE] = rot_b @ nu_b[:3]
    xdot[POSITION_SIZE:POSE_SIZE] = quat_rate(quat, nu_b[3:])
    xdot[POSE_SIZE:z0] = qd
    xdot[z0:] = cholesky_solve(m, tau - c - d - g)
    return xdot


@kernel
def held_state_derivative(km: KernelModel, x: np.ndarray, u: np.ndarray, stuck: np.ndarray,
                          v_c: np.ndarray, v_c_dot: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
    """``(x_dot, u_held)``: :func:`state_derivative` with the joints ``stuck`` held.

    A held joint's torque is the brake's: the one that makes its acceleration zero.
    ``zeta_dot = M^-1 (B u - C zeta - D zeta - g)`` is affine in those torques (joint
    torque j enters as ``e_(6+j)``): with ``a0`` the accelerations with their torques set
    to zero and ``G = (M^-1)_(S,S)``, ``tau_S = -G^-1 a0_S``, and
    ``zeta_dot = a0 + M^-1 E_S tau_S``. The dynamics once, one Cholesky factor.
    """
    n_q = km.lengths.shape[0] - 1
    n_t = km.thruster_link.shape[0]
    _, quat, q, nu_b, qd = state_parts(x, n_q)
    rot_b = quat_to_rot(quat)
    r_rel, _, r_joint = chain_placements(q, km.axes, km.lengths)
    jac = link_jacobians(r_joint, km.axes, km.lengths)
    m, c, d, g = dynamics_terms(km, r_rel, r_joint, jac, nu_b, qd, rot_b, v_c, v_c_dot)
    held = u.copy()
    n_s = stuck.shape[0]
    for s in range(n_s):
        held[n_t + stuck[s]] = 0.0
    n_z = 6 + n_q
    rhs = np.zeros((n_z, 1 + n_s))
    rhs[:, 0] = generalized_force(km, jac, held) - c - d - g
    for s in range(n_s):
        rhs[6 + stuck[s], 1 + s] = 1.0
    low, _ = cholesky(m)
    sol = cholesky_solve_factored(low, rhs)
    gain = np.empty((n_s, n_s))
    a0 = np.empty(n_s)
    for r in range(n_s):
        a0[r] = -sol[6 + stuck[r], 0]
        for s in range(n_s):
            gain[r, s] = sol[6 + stuck[r], 1 + s]
    if n_s == 1:       # LAPACK's 1 x 1 solve is this one division (the same bits), without
        tau_s = a0 / gain[0, 0]            # its copies, on every held step
    else:
        tau_s = np.linalg.solve(gain, a0)
    zeta_dot = sol[:, 0].copy()
    for s in range(n_s):
        held[n_t + stuck[s]] = tau_s[s]
        zeta_dot += tau_s[s] * sol[:, 1 + s]
    xdot = np.empty_like(x)
    z0 = POSE_SIZE + n_q
    xdot[0:POSITION_SIZE] = rot_b @ nu_b[:3]
    xdot[POSITION_SIZE:POSE_SIZE] = quat_rate(quat, nu_b[3:])
    xdot[POSE_SIZE:z0] = qd
    xdot[z0:] = zeta_dot
    return xdot, held


@kernel
def dynamics_at_state(km: KernelModel, x: np.ndarray, v_c: np.ndarray, v_c_dot: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(M, C zeta, D zeta, g)`` at the state ``x`` (layout of :func:`state_derivative`)."""
    n_q = km.lengths.shape[0] - 1
    _, quat, q, nu_b, qd = state_parts(x, n_q)
    r_rel, _, r_joint = chain_placements(q, km.axes, km.lengths)
    jac = link_jacobians(r_joint, km.axes, km.lengths)
    return dynamics_terms(km, r_rel, r_joint, jac, nu_b, qd, quat_to_rot(quat), v_c, v_c_dot)


@kernel
def state_derivative_packed(floats: np.ndarray, ints: np.ndarray, x: np.ndarray,
                            u: np.ndarray, v_c: np.ndarray, v_c_dot: np.ndarray) -> np.ndarray:
    """:func:`state_derivative` of a packed model (:func:`~eely_model.arrays.pack_kernel_model`)."""
    return state_derivative(unpack_kernel_model(floats, ints), x, u, v_c, v_c_dot)


@kernel
def dynamics_at_state_packed(floats: np.ndarray, ints: np.ndarray, x: np.ndarray,
                             v_c: np.ndarray, v_c_dot: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`dynamics_at_state` of a packed model."""
    return dynamics_at_state(unpack_kernel_model(floats, ints), x, v_c, v_c_dot)
