"""Compiled calls for a control step (issue 15).

:func:`law_step` is :meth:`OSFController.step <eely_osf_controller.controller.
OSFController.step>` from the task terms to the allocation in one call, for the cases that
make nearly every step of a run: any law (PID, STA, GSTA), the set-based task switched (not
blended), the DLS allocation with fixed damping. It forms every value it uses by the same
operations in the same order on the same values as the step's general path, its
matrix-vector products numpy's BLAS (:func:`~eely_model.linalg.matvec`), so its results
are the general path's bit for bit (tests compare them step by step), but it forms only
what the step uses: the projectors of the active tasks' torque (:func:`needed_torque_parts`;
for one undamped task none, nor ``M^-1``), and for the PID the task inertias without the
projectors (:func:`task_inertias`). The general path stays for the smooth activation and
the adaptive and constrained allocations.

:func:`supervised_law_step` is the in-process runner's whole controller side of a step in
one call: the controller model's evaluation, the set-based supervisor's switch and
reference filter, then :func:`law_step`, the same kernels on the same values as the three
calls the nodes make (:meth:`OSFController.supervised_step
<eely_osf_controller.controller.OSFController.supervised_step>`).

Task kinds are coded :data:`KIND_CODES`; laws :data:`LAW_CODES`.
"""

from __future__ import annotations

import numpy as np

from eely_model.arrays import unpack_kernel_model
from eely_model.evaluation import evaluate_all
from eely_model.jit import kernel
from eely_model.layout import POSE_SIZE, TWIST_SIZE
from eely_model.linalg import all_finite, dot, matvec
from eely_osf_controller.allocation import allocation_report, unconstrained
from eely_osf_controller.laws import gsta_force, pid_force, sta_force
from eely_osf_controller.operational_space import (
    needed_torque_parts,
    sum_parts,
    task_inertias,
)
from eely_osf_controller.supervisor import switch_decision
from eely_osf_controller.tasks import head_task_terms
from eely_reference.filter import filter_output_and_step
from eely_reference.orientation import orientation_reference

KIND_CODES = {"head": 0, "joints": 1, "sigma": 2}
LAW_CODES = {"pid": 0, "sta": 1, "gsta": 2}


@kernel
def stacked_terms(kinds: np.ndarray, offsets: np.ndarray, zeta: np.ndarray,
                  q: np.ndarray, qd: np.ndarray, t_h: np.ndarray, r_h: np.ndarray,
                  j_h: np.ndarray, j_h_dot: np.ndarray, sigma: float,
                  j_sigma: np.ndarray, js_zeta: float, jsd_zeta: float,
                  head_v: np.ndarray, head_r: np.ndarray, head_a: np.ndarray,
                  joint_v: np.ndarray, joint_r: np.ndarray, joint_a: np.ndarray,
                  sig_v: float, sig_r: float, sig_a: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every task's ``(e, e_dot, J, h)`` stacked in priority order [6.8]-[6.19].

    Parameters as :func:`law_step`'s of the same names.
    """
    n_z = zeta.shape[0]
    k = kinds.shape[0]
    m = offsets[k]
    e_all = np.empty(m)
    e_dot_all = np.empty(m)
    jac = np.zeros((m, n_z))
    h = np.empty(m)
    for i in range(k):
        a, z = offsets[i], offsets[i + 1]
        if kinds[i] == 0:
            p_d, w_d, w_dot_d = orientation_reference(head_v[3:6], head_r[3:6], head_a[3:6])
            e, e_dot, jac_i, h_i = head_task_terms(t_h, r_h, j_h, j_h_dot, zeta,
                                                   head_v[0:3], head_r[0:3], head_a[0:3],
                                                   p_d, w_d, w_dot_d)
            e_all[a:z] = e
            e_dot_all[a:z] = e_dot
            jac[a:z] = jac_i
            h[a:z] = h_i
        elif kinds[i] == 1:
            n_q = q.shape[0]
            e_all[a:z] = q - joint_v
            e_dot_all[a:z] = qd - joint_r
            for j in range(n_q):
                jac[a + j, 6 + j] = 1.0
            h[a:z] = -joint_a
        else:
            e_all[a] = sigma - sig_v
            e_dot_all[a] = js_zeta - sig_r
            jac[a] = j_sigma
            h[a] = jsd_zeta - sig_a
    return e_all, e_dot_all, jac, h


@kernel
def torque_and_allocation(jac: np.ndarray, offsets: np.ndarray, f: np.ndarray,
                          zeta: np.ndarray, mass: np.ndarray, pattern: int,
                          rows_on: np.ndarray, splits_on: np.ndarray, k_dis_on: np.ndarray,
                          k_dis_all: np.ndarray,
                          b: np.ndarray, damping: float, threshold: float,
                          lower: np.ndarray, upper: np.ndarray, no_map: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray, float, int, bool]:
    """``(u, tau, residual, saturated, inside)`` from the stacked task forces ``f`` [3.18].

    ``pattern``: 0 every task active, 1 none, 2 those of ``rows_on``, ``splits_on``,
    ``k_dis_on``; only the projectors the torque uses are formed
    (:func:`needed_torque_parts`). The other parameters as :func:`law_step`'s.
    """
    n_z = zeta.shape[0]
    if pattern == 0:
        parts = needed_torque_parts(mass, jac, offsets, f, k_dis_all, zeta)
    elif pattern == 1:
        parts = np.zeros((1, n_z))
    else:
        jac_on = np.ascontiguousarray(jac[rows_on])
        parts = needed_torque_parts(mass, jac_on, splits_on, f[rows_on], k_dis_on, zeta)
    tau = sum_parts(parts)
    u = unconstrained(b, tau, damping, threshold, False, no_map)
    residual, n_sat, inside = allocation_report(b, u, tau, lower, upper)
    return u, tau, residual, n_sat, inside


@kernel
def law_step(kinds: np.ndarray, offsets: np.ndarray, zeta: np.ndarray,
             q: np.ndarray, qd: np.ndarray, t_h: np.ndarray, r_h: np.ndarray,
             j_h: np.ndarray, j_h_dot: np.ndarray, sigma: float,
             j_sigma: np.ndarray, j_sigma_dot: np.ndarray, sigma_task: bool,
             head_v: np.ndarray, head_r: np.ndarray, head_a: np.ndarray,
             joint_v: np.ndarray, joint_r: np.ndarray, joint_a: np.ndarray,
             sig_v: float, sig_r: float, sig_a: float,
             law: int, g0: np.ndarray, g1: np.ndarray, g2: np.ndarray,
             g3: np.ndarray, g4: np.ndarray, st0: np.ndarray, st1: np.ndarray,
             dt: float, mass: np.ndarray, bias: np.ndarray, pattern: int,
             rows_on: np.ndarray, splits_on: np.ndarray, k_dis_on: np.ndarray,
             k_dis_all: np.ndarray,
             b: np.ndarray, damping: float, threshold: float, lower: np.ndarray,
             upper: np.ndarray, no_map: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, int,
                        bool, float]:
    """``(u, tau, e, e_dot, residual, saturated, inside, sigma_dot)`` of one control step.

    Parameters
    ----------
    kinds, offsets : (k,) task kind codes in priority order and (k + 1,) row offsets.
    zeta, q, qd : (n_z,), (n_q,), (n_q,) the measured state's parts.
    t_h, r_h, j_h, j_h_dot, sigma, j_sigma, j_sigma_dot : the controller model's evaluation.
    sigma_task : whether the list has an equality sigma task, whose ``h`` needs
        ``J_sigma_dot zeta`` (0 otherwise). ``sigma_dot = J_sigma zeta`` [5.14] is returned.
    head_v, head_r, head_a, joint_v, ..., sig_a : each task's filtered reference, rate
        and acceleration (empty or 0 for a kind not in the list).
    law, g0 ... g4, st0, st1 : law code, per-component gains (PID: k_p, k_d, k_i; STA:
        alpha_m, eps1, omega1, lambda1, gamma1; GSTA: k1, k2, beta) and states (PID: the
        integral; STA: alpha, v; GSTA: z), the states advanced in place.
    dt : step [s]. mass : (n_z, n_z) M.
    bias : (n_z,) ``C zeta + D zeta + g`` of the controller's model, the PID's model
        terms [8.1] (unused by the sliding-mode laws: any array).
    pattern : 0 every task active, 1 none, 2 those of ``rows_on``, ``splits_on``,
        ``k_dis_on``; ``k_dis_all`` the damping gains of every task.
    b, damping, threshold, lower, upper, no_map : the DLS allocation and its limits.
    """
    # the same BLAS dot numpy's ``J @ zeta`` calls (the caller's before): the same bits
    js_zeta = np.dot(j_sigma, zeta)
    jsd_zeta = np.dot(j_sigma_dot, zeta) if sigma_task else 0.0
    e_all, e_dot_all, jac, h = stacked_terms(
        kinds, offsets, zeta, q, qd, t_h, r_h, j_h, j_h_dot, sigma, j_sigma, js_zeta,
        jsd_zeta, head_v, head_r, head_a, joint_v, joint_r, joint_a, sig_v, sig_r, sig_a)
    if law == 0:                             # PID, as PidLaw.force on every task's rows
        minv, lam = task_inertias(mass, jac, offsets)
        jmn = matvec(jac, matvec(minv, bias))                  # J M^-1 (C zeta + D zeta + g)
        f, integral = pid_force(e_all, e_dot_all, h, lam, jmn, st0, g0, g1, g2, dt)
        st0[:] = integral
    elif law == 1:
        s = e_all + e_dot_all                                  # [4.3]
        f, alpha, v = sta_force(s, st0.copy(), st1.copy(), g0, g1, g2, g3, g4, dt)
        st0[:] = alpha
        st1[:] = v
    else:
        f, z_next = gsta_force(e_all + e_dot_all, st0.copy(), g0, g1, g2, dt)     # [4.3]
        st0[:] = z_next
    u, tau, residual, n_sat, inside = torque_and_allocation(
        jac, offsets, f, zeta, mass, pattern, rows_on, splits_on, k_dis_on, k_dis_all, b,
        damping, threshold, lower, upper, no_map)
    return u, tau, e_all, e_dot_all, residual, n_sat, inside, js_zeta


@kernel
def supervised_law_step(floats: np.ndarray, ints: np.ndarray, x: np.ndarray,
                        v_c: np.ndarray, v_c_dot: np.ndarray, restart: bool,
                        sup_state: np.ndarray, sup_omega: np.ndarray, sup_lam: float,
                        sup_delta: float, sup_h: float, sigma_min: float,
                        sigma_max: float, kinds: np.ndarray, offsets: np.ndarray,
                        head_v: np.ndarray, head_r: np.ndarray, head_a: np.ndarray,
                        joint_v: np.ndarray, joint_r: np.ndarray, joint_a: np.ndarray,
                        law: int, g0: np.ndarray, g1: np.ndarray, g2: np.ndarray,
                        g3: np.ndarray, g4: np.ndarray, st0: np.ndarray, st1: np.ndarray,
                        dt: float, pattern_off: int, rows_off: np.ndarray,
                        splits_off: np.ndarray, k_dis_off: np.ndarray,
                        k_dis_all: np.ndarray, damping: float, threshold: float,
                        lower: np.ndarray, upper: np.ndarray, no_map: np.ndarray
                        ) -> tuple[bool, np.ndarray, float, int, bool, float, float,
                                   bool, float, float]:
    """One step of the controller side with a switched set-based task, in one call.

    ``(finite, [u; tau; e; e_dot; reference], residual, saturated, inside, sigma_dot,
    sigma, free, setpoint, sigma_rate)``: whether every entry of ``x`` is finite (if not,
    nothing is computed or advanced and the array is empty), :func:`law_step`'s
    results, then the supervisor's (``free``: the extended tangent cone holds, mode 1;
    ``sigma_rate = (d sigma/dq) q_dot`` [5.14]; ``reference`` (3,) the sigma reference's
    value, rate and acceleration). The five arrays come in one new array
    (n_u + n_z + 2 m + 3): numba boxes each array it returns with a call back into Python.

    Parameters
    ----------
    floats, ints : the controller model, packed. x : (n_x,) measured state.
    v_c, v_c_dot : (3,) the controller model's current and its rate [m/s, m/s^2].
    restart : the supervisor's first step: its filter starts at rest at this sigma.
    sup_state : (3, 1) the sigma filter's state, advanced in place; ``sup_omega``,
        ``sup_lam``, ``sup_delta``, ``sup_h`` its constants and step.
    sigma_min, sigma_max : the feasible set's bounds.
    pattern_off, rows_off, splits_off, k_dis_off : the active pattern while the set-based
        task is off (mode 1; in mode 2 every task is on).
    The other parameters as :func:`law_step`'s (the sigma task's ``h`` always
    takes ``J_sigma_dot zeta``, as there).
    """
    if not all_finite(x):                    # before any state is advanced
        return False, np.empty(0), 0.0, 0, False, 0.0, 0.0, False, 0.0, 0.0
    n_q = ints[0] - 1
    m, c_zeta, d_zeta, g, b, sigma, j_sigma, j_sigma_dot, j_h, j_h_dot, t_h, r_h = \
        evaluate_all(unpack_kernel_model(floats, ints), x, v_c, v_c_dot, law == 0)
    z0 = POSE_SIZE + n_q
    q = x[POSE_SIZE:z0]
    zeta = x[z0:]
    qd = x[z0 + TWIST_SIZE:]
    # the supervisor: SupervisorLoop.step, then SetBasedSupervisor.step with the switch
    if restart:                              # the filter starts at the first measured sigma
        sup_state[:, :] = 0.0
        sup_state[0, 0] = sigma
        sup_state[1, 0] = sigma
    sigma_rate = dot(j_sigma[6:], qd)                                      # [5.14]
    free, edge = switch_decision(sigma, sigma_rate, sigma_min, sigma_max)    # SPEC 6
    setpoint = sigma if free else edge
    r = np.empty(1)
    r[0] = setpoint
    value, rate, accel, advanced = filter_output_and_step(sup_state, r, sup_omega, sup_lam,
                                                          sup_delta, sup_h)
    sup_state[:, :] = advanced
    pattern = pattern_off if free else 0
    u, tau, e_all, e_dot_all, residual, n_sat, inside, sigma_dot = law_step(
        kinds, offsets, zeta, q, qd, t_h, r_h, j_h, j_h_dot, sigma, j_sigma, j_sigma_dot,
        True, head_v, head_r, head_a, joint_v, joint_r, joint_a, value[0], rate[0], accel[0],
        law, g0, g1, g2, g3, g4, st0, st1, dt, m, c_zeta + d_zeta + g, pattern, rows_off,
        splits_off, k_dis_off, k_dis_all, b, damping, threshold, lower, upper, no_map)
    n_u = u.shape[0]
    n_z = tau.shape[0]
    n_e = e_all.shape[0]
    out = np.empty(n_u + n_z + 2 * n_e + 3)
    out[:n_u] = u
    out[n_u:n_u + n_z] = tau
    out[n_u + n_z:n_u + n_z + n_e] = e_all
    out[n_u + n_z + n_e:n_u + n_z + 2 * n_e] = e_dot_all
    out[-3] = value[0]                       # the sigma reference
    out[-2] = rate[0]
    out[-1] = accel[0]
    return (True, out, residual, n_sat, inside, sigma_dot, sigma, free, setpoint,
            sigma_rate)
