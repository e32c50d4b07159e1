"""The compiled control step (SPEC 2-4): the study's laws on the study's tasks, one call.

:func:`control_step` is one control step from the controller model's evaluation to the
allocated command, for the built-in laws (:class:`~eely_osf_controller.laws.PidLaw`,
:class:`~eely_osf_controller.laws.StaLaw`, :class:`~eely_osf_controller.laws.GstaLaw`) on
the built-in task kinds, the set-based task switched (not blended) and the DLS allocation
with fixed damping. :meth:`OSFController.step
<eely_osf_controller.controller.OSFController.step>` calls it for the nodes and for the
in-process runner's single steps, and the runner's blocks of steps
(:mod:`eely_bringup.blocks`) call it in their loop: there is one compiled step.

It is three stages, each a kernel of its own:

1. :func:`task_stack`: every task's ``(e, e_dot, J, h)`` stacked in priority order, each
   kind by its own kernel (:func:`~eely_osf_controller.tasks.head_terms`,
   :func:`~eely_osf_controller.tasks.joint_terms`,
   :func:`~eely_osf_controller.tasks.sigma_terms`), the ones its
   :class:`~eely_osf_controller.tasks.TaskKind` calls;
2. the law's force (:func:`law_force`: the laws' own kernels,
   :func:`~eely_osf_controller.laws.pid_force`, :func:`~eely_osf_controller.laws.sta_force`,
   :func:`~eely_osf_controller.laws.gsta_force`, with :func:`model_terms` for the PID);
3. :func:`torque_and_allocation`: the priority composition [3.18] and the allocation.

A law that is not built in (a plugin) runs the same stages 1 and 3 with its own Python
``force`` between them (:func:`staged_terms`, :func:`staged_torque`,
:meth:`OSFController.step`). The general path of
:class:`~eely_osf_controller.controller.OSFController` (plugin task kinds, the smooth
activation, the adaptive and constrained allocations) forms the same values with numpy and
the operational-space kernels; the tests hold this step against it, bit for bit.

Records cross from Python as plain tuples (``tuple(plan)``: numba types a plain tuple in
C, a named one in Python) and are named again on entry.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from eely_model.jit import inline_kernel, kernel
from eely_model.layout import POSE_SIZE, TWIST_SIZE
from eely_model.linalg import matvec
from eely_model.model import ModelEvaluation
from eely_osf_controller.allocation import allocation_report, unconstrained
from eely_osf_controller.laws import gsta_force, pid_force, sta_force
from eely_osf_controller.operational_space import (
    needed_torque_parts,
    sum_parts,
    task_inertias,
)
from eely_osf_controller.tasks import head_terms, joint_terms, sigma_terms

HEAD, JOINTS, SIGMA = 0, 1, 2
"""Codes of the built-in task kinds in :attr:`ControlPlan.kinds`."""
PID, STA, GSTA = 0, 1, 2
"""Codes of the built-in laws in :attr:`ControlPlan.law`."""
ALL, NONE, SOME = 0, 1, 2
"""Codes of :attr:`ActivePattern.code`: every task active, none, those listed."""


class ControlPlan(NamedTuple):
    """What the compiled step takes that is fixed for a controller.

    Attributes
    ----------
    kinds : (k,) int64 task kind codes (:data:`HEAD` ...), highest priority first.
    offsets : (k + 1,) int64 row offsets: task i owns rows ``offsets[i]:offsets[i + 1]``.
    law : the law's code (:data:`PID` ...).
    gains : (5, m) the law's per-component gains, one row per gain in the law's
        ``kernel_gains`` order (PID k_p, k_d, k_i; STA alpha_m, eps1, omega1, lambda1,
        gamma1; GSTA k1, k2, beta), unused rows zero.
    k_dis : (k,) the null-space damping gain of each task (0: none) [8.5].
    damping : lambda of the DLS allocation. threshold : its adaptive threshold (unused).
    lower, upper : (n_u,) the actuator limits (the allocation's report).
    no_map : (0, n_z) the empty force map of the fixed-damping DLS.
    """

    kinds: np.ndarray
    offsets: np.ndarray
    law: int
    gains: np.ndarray
    k_dis: np.ndarray
    damping: float
    threshold: float
    lower: np.ndarray
    upper: np.ndarray
    no_map: np.ndarray


class ActivePattern(NamedTuple):
    """Which tasks take part in the hierarchy at a step.

    Attributes
    ----------
    code : :data:`ALL`, :data:`NONE` or :data:`SOME`.
    rows : (m_on,) int64 the active tasks' rows (SOME; else empty).
    splits : (k_on + 1,) int64 their row offsets within ``rows`` (SOME; else empty).
    k_dis : (k_on,) their null-space damping gains (SOME; else empty).
    """

    code: int
    rows: np.ndarray
    splits: np.ndarray
    k_dis: np.ndarray


class StepReferences(NamedTuple):
    """A step's filtered references per channel: value, rate and acceleration of each.

    ``head_*`` (6,) ``[x y z roll pitch yaw]`` [m, rad]; ``joint_*`` (n_q,) [rad];
    ``sigma_*`` (1,); empty for a channel the task list does not use.
    """

    head_value: np.ndarray
    head_rate: np.ndarray
    head_accel: np.ndarray
    joint_value: np.ndarray
    joint_rate: np.ndarray
    joint_accel: np.ndarray
    sigma_value: np.ndarray
    sigma_rate: np.ndarray
    sigma_accel: np.ndarray


class ControlStep(NamedTuple):
    """One control step's command and status.

    Attributes
    ----------
    u : (n_u,) thruster forces [N] then joint torques [N m].
    tau : (n_z,) generalized force before allocation.
    e, e_dot : (m,) every task component's error and rate, in priority order.
    residual : ``||B u - tau||``. saturated : actuators at or beyond a limit.
    inside : whether u is within the limits.
    sigma, sigma_dot : the actuation index and its rate ``J_sigma zeta`` [5.14].
    """

    u: np.ndarray
    tau: np.ndarray
    e: np.ndarray
    e_dot: np.ndarray
    residual: float
    saturated: int
    inside: bool
    sigma: float
    sigma_dot: float


@kernel
def task_stack(plan: ControlPlan, ev: ModelEvaluation, zeta: np.ndarray, q: np.ndarray,
               qd: np.ndarray, refs: StepReferences
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every task's ``(e, e_dot, J, h)`` stacked in priority order [6.8]-[6.19], [5.14].

    ``ev``: the controller model's evaluation at the state whose parts are ``zeta``,
    ``q``, ``qd``.
    """
    n_z = zeta.shape[0]
    k = plan.kinds.shape[0]
    m = plan.offsets[k]
    e_all = np.empty(m)
    e_dot_all = np.empty(m)
    jac = np.zeros((m, n_z))
    h = np.empty(m)
    for i in range(k):
        a, z = plan.offsets[i], plan.offsets[i + 1]
        if plan.kinds[i] == HEAD:
            e, e_dot, jac_i, h_i = head_terms(ev.head_position, ev.head_rotation, ev.J_h,
                                              ev.J_h_dot, zeta, refs.head_value,
                                              refs.head_rate, refs.head_accel)
            e_all[a:z] = e
            e_dot_all[a:z] = e_dot
            jac[a:z] = jac_i
            h[a:z] = h_i
        elif plan.kinds[i] == JOINTS:
            joint_terms(q, qd, refs.joint_value, refs.joint_rate, refs.joint_accel,
                        jac[a:z], e_all[a:z], e_dot_all[a:z], h[a:z])
        else:
            e_s, e_dot_s, h_s = sigma_terms(ev.sigma, ev.J_sigma, ev.J_sigma_dot, zeta,
                                            refs.sigma_value[0], refs.sigma_rate[0],
                                            refs.sigma_accel[0])
            e_all[a] = e_s
            e_dot_all[a] = e_dot_s
            h[a] = h_s
            jac[a] = ev.J_sigma
    return e_all, e_dot_all, jac, h


@kernel
def model_terms(ev: ModelEvaluation, jac: np.ndarray, offsets: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """``(M_x, J M^-1 (C zeta + D zeta + g))`` of the stacked tasks: a model-based law's.

    ``M_x`` (m, m) block diagonal, each task's inertia [3.13]
    (:func:`~eely_osf_controller.operational_space.task_inertias`).
    """
    minv, lam = task_inertias(ev.M, jac, offsets)
    jmn = matvec(jac, matvec(minv, ev.c + ev.d + ev.g))        # J M^-1 (C zeta + D zeta + g)
    return lam, jmn


@kernel
def law_force(plan: ControlPlan, states: np.ndarray, e: np.ndarray, e_dot: np.ndarray,
              h: np.ndarray, lam: np.ndarray, jmn: np.ndarray, dt: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """``(f (m,), states after the step)`` of the plan's built-in law on every task row.

    ``states`` (n_s, m): the law's states at step k (PID: the integral; STA: alpha, v;
    GSTA: z; :attr:`ControlLaw.states <eely_osf_controller.laws.ControlLaw.states>`), not
    written: the states of step k + 1 come back. ``lam``, ``jmn``: :func:`model_terms`'s
    (the PID's; the sliding-mode laws take none).
    """
    g = plan.gains
    after = states.copy()
    if plan.law == PID:                                                     # [8.1]
        kp, kd, ki = g[0], g[1], g[2]
        f, integral = pid_force(e, e_dot, h, lam, jmn, states[0], kp, kd, ki, dt)
        after[0] = integral
    elif plan.law == STA:                                                   # [4.5]-[4.9]
        alpha_m, eps1, omega1, lambda1, gamma1 = g[0], g[1], g[2], g[3], g[4]
        f, alpha, v = sta_force(e + e_dot, states[0], states[1], alpha_m, eps1, omega1,
                                lambda1, gamma1, dt)                        # s [4.3]
        after[0] = alpha
        after[1] = v
    else:                                                                   # [4.11]
        k1, k2, beta = g[0], g[1], g[2]
        f, z = gsta_force(e + e_dot, states[0], k1, k2, beta, dt)          # s [4.3]
        after[0] = z
    return f, after


@kernel
def torque_and_allocation(plan: ControlPlan, active: ActivePattern, mass: np.ndarray,
                          b: np.ndarray, jac: np.ndarray, f: np.ndarray, zeta: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray, float, int, bool]:
    """``(u, tau, residual, saturated, inside)`` from the stacked task forces ``f`` [3.18].

    The active tasks' torques ``N_{<i} (J_i^T f_i - N_i K_dis,i zeta)`` (only the
    projectors they use are formed:
    :func:`~eely_osf_controller.operational_space.needed_torque_parts`), summed in
    priority order, then the DLS allocation and its report; ``mass`` (n_z, n_z) M,
    ``b`` (n_z, n_u) B of the controller's model.
    """
    n_z = zeta.shape[0]
    if active.code == ALL:
        parts = needed_torque_parts(mass, jac, plan.offsets, f, plan.k_dis, zeta)
    elif active.code == NONE:
        parts = np.zeros((1, n_z))
    else:
        jac_on = np.ascontiguousarray(jac[active.rows])
        parts = needed_torque_parts(mass, jac_on, active.splits, f[active.rows],
                                    active.k_dis, zeta)
    tau = sum_parts(parts)
    u = unconstrained(b, tau, plan.damping, plan.threshold, False, plan.no_map)
    residual, n_sat, inside = allocation_report(b, u, tau, plan.lower, plan.upper)
    return u, tau, residual, n_sat, inside


@inline_kernel
def control_parts(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(zeta, q, q_dot)`` of a state ``x = [t_b p_b q nu_b q_dot]``."""
    n_q = (x.shape[0] - POSE_SIZE - TWIST_SIZE) // 2
    z0 = POSE_SIZE + n_q
    return x[z0:], x[POSE_SIZE:z0], x[z0 + TWIST_SIZE:]


@kernel
def plan_step(plan: ControlPlan, active: ActivePattern, states: np.ndarray,
              ev: ModelEvaluation, x: np.ndarray, refs: StepReferences, dt: float
              ) -> tuple[ControlStep, np.ndarray]:
    """:func:`control_step` on named records (the form a kernel calls)."""
    zeta, q, qd = control_parts(x)
    e, e_dot, jac, h = task_stack(plan, ev, zeta, q, qd, refs)
    if plan.law == PID:
        lam, jmn = model_terms(ev, jac, plan.offsets)
    else:
        lam, jmn = np.zeros((0, 0)), np.zeros(0)
    f, after = law_force(plan, states, e, e_dot, h, lam, jmn, dt)
    u, tau, residual, n_sat, inside = torque_and_allocation(plan, active, ev.M, ev.B, jac, f,
                                                            zeta)
    return (ControlStep(u, tau, e, e_dot, residual, n_sat, inside, ev.sigma,
                        np.dot(ev.J_sigma, zeta)), after)


@kernel
def control_step(plan: tuple[Any, ...], active: tuple[Any, ...], states: np.ndarray,
                 ev: tuple[Any, ...], x: np.ndarray, refs: tuple[Any, ...], dt: float
                 ) -> tuple[ControlStep, np.ndarray]:
    """One control step of a built-in law: ``(ControlStep, the law's states after it)``.

    Parameters
    ----------
    plan : a :class:`ControlPlan`, as a tuple.
    active : an :class:`ActivePattern`, as a tuple.
    states : (n_s, m) the law's states at this step (not written).
    ev : a :class:`~eely_model.model.ModelEvaluation` at ``x`` (the controller's model),
        as a tuple; the model-based PID needs its rates and bias terms.
    x : (n_x,) the measured state.
    refs : a :class:`StepReferences`, as a tuple.
    dt : the step [s] (the law's explicit Euler step).
    """
    return plan_step(ControlPlan(*plan), ActivePattern(*active), states,
                     ModelEvaluation(*ev), x, StepReferences(*refs), dt)


@kernel
def staged_terms(plan: tuple[Any, ...], ev: tuple[Any, ...], x: np.ndarray,
                 refs: tuple[Any, ...], uses_model: bool
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                            np.ndarray]:
    """Stage 1 for a law outside the kernels: ``(e, e_dot, J, h, M_x, J M^-1 (C zeta + ...))``.

    :func:`task_stack` and, for a law with ``uses_model``, :func:`model_terms` (else both
    empty); the records as :func:`control_step` takes them.
    """
    p = ControlPlan(*plan)
    e_v = ModelEvaluation(*ev)
    zeta, q, qd = control_parts(x)
    e, e_dot, jac, h = task_stack(p, e_v, zeta, q, qd, StepReferences(*refs))
    if uses_model:
        lam, jmn = model_terms(e_v, jac, p.offsets)
    else:
        lam, jmn = np.zeros((0, 0)), np.zeros(0)
    return e, e_dot, jac, h, lam, jmn


@kernel
def staged_torque(plan: tuple[Any, ...], active: tuple[Any, ...], ev: tuple[Any, ...],
                  jac: np.ndarray, f: np.ndarray, x: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, float, int, bool, float]:
    """Stage 3 for a law outside the kernels: :func:`torque_and_allocation`, sigma_dot.

    ``(u, tau, residual, saturated, inside, sigma_dot)`` from the law's forces ``f`` (m,);
    the records as :func:`control_step` takes them.
    """
    e_v = ModelEvaluation(*ev)
    zeta = control_parts(x)[0]
    u, tau, residual, n_sat, inside = torque_and_allocation(
        ControlPlan(*plan), ActivePattern(*active), e_v.M, e_v.B, jac, f, zeta)
    return u, tau, residual, n_sat, inside, np.dot(e_v.J_sigma, zeta)
