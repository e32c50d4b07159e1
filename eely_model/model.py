"""The public face of the vehicle model: :class:`EelyModel` and :func:`load_model`.

State vector (SPEC 1, [2.9]), n_q joints, n_z = 6 + n_q, n_x = 7 + n_q + n_z::

    x = [t_b (3), p_b (4), q (n_q), nu_b (6), q_dot (n_q)]

* ``t_b`` base (tail-tip) position in the inertial NED frame [m];
* ``p_b`` base unit quaternion ``[w, x, y, z]`` (base -> inertial);
* ``q`` joint angles [rad];
* ``nu_b = [v_b; omega_b]`` base body twist in the base frame [m/s, rad/s];
* ``q_dot`` joint rates [rad/s].

``zeta = [nu_b; q_dot]`` (n_z,). Inputs ``u = [thruster forces (n_t) [N]; joint torques
(n_q) [N m]]`` map to generalized forces by ``tau = B(q) u``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from math import isfinite
from pathlib import Path
from typing import NamedTuple

import numpy as np

from eely_model.actuation import (
    actuation_derivatives,
    actuation_index_terms,
    actuation_matrix_from_jacobians,
    damped_least_squares,
)
from eely_model.arrays import KernelModel, build_kernel_model, pack_kernel_model
from eely_model.dynamics import (
    dynamics_at_state_packed,
    mass_matrix_crba,
    state_derivative_packed,
)
from eely_model.errors import StateError
from eely_model.evaluation import evaluate_all_packed, index_and_gradient_packed, indices_packed
from eely_model.integrators import (
    STAGE_TIMES,
    checked_plant_step,
    held_plant_step_packed,
    plant_step_packed,
)
from eely_model.kinematics import (
    chain_placements,
    head_pose_of_state,
    link_jacobian_rates,
    link_jacobians,
    link_velocities,
)
from eely_model.layout import layout
from eely_model.lie import quat_to_rot, rot_to_quat
from eely_model.linalg import all_finite
from eely_model.parameters import ModelParameters, load_parameters

CurrentFunction = Callable[[float], tuple[np.ndarray, np.ndarray]]
"""``t [s] -> (v_c, v_c_dot)``: ocean current and its rate, inertial frame [m/s, m/s^2]."""


@dataclass(frozen=True)
class ConstantCurrent:
    """A constant, irrotational ocean current ``velocity`` (inertial NED frame) [m/s]."""

    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(v_c, 0)`` at any time ``t`` [s]."""
        return np.asarray(self.velocity, dtype=float), np.zeros(3)


class ModelEvaluation(NamedTuple):
    """Everything a controller needs at one state (see :meth:`EelyModel.evaluate`).

    A named tuple, built on every step (cheaper to build than a frozen dataclass).

    Attributes
    ----------
    M : (n_z, n_z) mass matrix.
    c, d, g : (n_z,) ``C(q, zeta) zeta``, ``D(q, zeta) zeta``, ``g(eta_b, q)`` [N, N m].
    B : (n_z, n_u) actuation matrix.
    sigma : actuation index ``det(B B^T)`` [-].
    J_sigma, J_sigma_dot : (n_z,) its Jacobian row and the row's time derivative.
    J_h, J_h_dot : (6, n_z) head body-twist Jacobian and its time derivative.
    head_position : (3,) inertial [m]; head_rotation : (3, 3) head -> inertial.
    """

    M: np.ndarray
    c: np.ndarray
    d: np.ndarray
    g: np.ndarray
    B: np.ndarray
    sigma: float
    J_sigma: np.ndarray
    J_sigma_dot: np.ndarray
    J_h: np.ndarray
    J_h_dot: np.ndarray
    head_position: np.ndarray
    head_rotation: np.ndarray


class EelyModel:
    """Articulated hydrodynamic model of a floating-base serial chain with thrusters.

    Built once from validated :class:`~eely_model.parameters.ModelParameters`; every
    method is a pure function of its arguments (the model holds no state).

    Parameters
    ----------
    params : ModelParameters
    current : callable, optional
        ``t -> (v_c, v_c_dot)``; defaults to the constant current of the parameter file.
    """

    def __init__(self, params: ModelParameters, current: CurrentFunction | None = None) -> None:
        self.params = params
        self.kernel: KernelModel = build_kernel_model(params)
        self._packed = pack_kernel_model(self.kernel)     # what the per-step calls take
        self.current: CurrentFunction = (current if current is not None
                                         else ConstantCurrent(params.environment.current))
        self._still: tuple[np.ndarray, np.ndarray] | None = None
        if isinstance(self.current, ConstantCurrent):
            v_c, v_c_dot = self.current(0.0)
            self._still = (np.ascontiguousarray(v_c, dtype=float).reshape(3),
                           np.ascontiguousarray(v_c_dot, dtype=float).reshape(3))
        self._still_stages = (None if self._still is None else
                              (np.tile(self._still[0], (3, 1)), np.tile(self._still[1], (3, 1))))
        self.n_links = params.n_links
        self.n_joints = params.n_joints
        self.n_thrusters = params.n_thrusters
        self.layout = layout(self.n_joints)
        """Where each part of the state lives (:class:`~eely_model.layout.StateLayout`)."""
        self.n_zeta = self.layout.n_zeta
        self.n_inputs = self.n_thrusters + self.n_joints
        self.n_state = self.layout.n_x
        self.joint_names = tuple(j.name for j in params.joints)
        self.thruster_names = tuple(t.name for t in params.thrusters)

    def with_current(self, current: CurrentFunction | None) -> EelyModel:
        """A model with the same parameters and another ocean current (None: still water)."""
        return EelyModel(self.params, current if current is not None else ConstantCurrent())

    def __repr__(self) -> str:
        return (f"EelyModel(n_links={self.n_links}, n_joints={self.n_joints}, "
                f"n_thrusters={self.n_thrusters}, source={self.params.source!r})")

    # ------------------------------------------------------------------ state helpers

    def make_state(self, base_position: np.ndarray, base_quaternion: np.ndarray, q: np.ndarray,
                   nu_b: np.ndarray | None = None, qdot: np.ndarray | None = None) -> np.ndarray:
        """Assemble ``x`` (n_x,) from its parts (twist and rates default to rest)."""
        lay = self.layout
        x = lay.zeros()
        x[lay.t_b] = self._vec(base_position, 3, "base_position")
        x[lay.p_b] = self._quat(base_quaternion, "base_quaternion")
        x[lay.q] = self._vec(q, self.n_joints, "q")
        if nu_b is not None:
            x[lay.nu_b] = self._vec(nu_b, 6, "nu_b")
        if qdot is not None:
            x[lay.q_dot] = self._vec(qdot, self.n_joints, "qdot")
        return x

    def split_state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray, np.ndarray]:
        """``(t_b, p_b, q, nu_b, q_dot)`` views of ``x``."""
        x = self._state(x)
        lay = self.layout
        return x[lay.t_b], x[lay.p_b], x[lay.q], x[lay.nu_b], x[lay.q_dot]

    # ------------------------------------------------------------------ kinematics

    def link_placements(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link frames in the base frame: rotations (n, 3, 3) and origins (n, 3) [m]."""
        r_rel, p_rel, _ = chain_placements(self._vec(q, self.n_joints, "q"), self.kernel.axes,
                                           self.kernel.lengths)
        return r_rel, p_rel

    def link_poses(self, base_position: np.ndarray, base_quaternion: np.ndarray,
                   q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link frames in the inertial frame: origins (n, 3) [m] and rotations (n, 3, 3)."""
        rot_b = quat_to_rot(self._quat(base_quaternion, "base_quaternion"))
        r_rel, p_rel = self.link_placements(q)
        t_b = self._vec(base_position, 3, "base_position")
        return t_b + p_rel @ rot_b.T, np.einsum("ab,nbc->nac", rot_b, r_rel)

    def head_pose(self, base_position: np.ndarray, base_quaternion: np.ndarray,
                  q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Head (end-effector) frame at joint n_q: inertial position [m] and quaternion."""
        positions, rotations = self.link_poses(base_position, base_quaternion, q)
        return positions[-1], rot_to_quat(np.ascontiguousarray(rotations[-1]))

    def head_pose_of_state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Head position [m] and quaternion [w, x, y, z] of a full state ``x`` (fast path)."""
        return head_pose_of_state(self._state(x), self.kernel.axes, self.kernel.lengths)

    def base_pose_from_head(self, q: np.ndarray, head_position: np.ndarray,
                            head_quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inverse placement: the base pose that puts the head at the given pose.

        ``T_h = T_b T_rel(q)``, so ``R_b = R_h R_rel^T`` and ``t_b = t_h - R_b p_rel``.
        """
        r_rel, p_rel = self.link_placements(q)
        rot_h = quat_to_rot(self._quat(head_quaternion, "head_quaternion"))
        rot_b = rot_h @ r_rel[-1].T
        t_b = self._vec(head_position, 3, "head_position") - rot_b @ p_rel[-1]
        return t_b, rot_to_quat(np.ascontiguousarray(rot_b))

    def link_jacobians(self, q: np.ndarray) -> np.ndarray:
        """``J_i`` (n, 6, n_z): ``nu_i = J_i zeta`` in link i's frame [2.11]."""
        _, _, r_joint = chain_placements(self._vec(q, self.n_joints, "q"), self.kernel.axes,
                                         self.kernel.lengths)
        return link_jacobians(r_joint, self.kernel.axes, self.kernel.lengths)

    def link_jacobian_rates(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """``J_dot_i`` (n, 6, n_z) [2.12]."""
        km = self.kernel
        qd = self._vec(qdot, self.n_joints, "qdot")
        _, _, r_joint = chain_placements(self._vec(q, self.n_joints, "q"), km.axes, km.lengths)
        jac = link_jacobians(r_joint, km.axes, km.lengths)
        return link_jacobian_rates(r_joint, km.axes, km.lengths, jac, qd)

    def head_jacobian(self, q: np.ndarray) -> np.ndarray:
        """``J_h`` (6, n_z): head body twist (head frame) from ``zeta``."""
        return self.link_jacobians(q)[-1]

    def head_jacobian_rate(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """``J_h_dot`` (6, n_z)."""
        return self.link_jacobian_rates(q, qdot)[-1]

    def link_twists(self, q: np.ndarray, zeta: np.ndarray) -> np.ndarray:
        """Body twists ``nu_i`` (n, 6) of every link in its frame [m/s, rad/s]."""
        km = self.kernel
        z = self._vec(zeta, self.n_zeta, "zeta")
        _, _, r_joint = chain_placements(self._vec(q, self.n_joints, "q"), km.axes, km.lengths)
        nu, _ = link_velocities(r_joint, km.axes, km.lengths, z[:6].copy(), z[6:].copy())
        return nu

    # ------------------------------------------------------------------ dynamics

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)`` (n_z, n_z), symmetric positive definite (rigid-body + added mass)."""
        km = self.kernel
        _, _, r_joint = chain_placements(self._vec(q, self.n_joints, "q"), km.axes, km.lengths)
        return mass_matrix_crba(km, r_joint, link_jacobians(r_joint, km.axes, km.lengths))

    def dynamics(self, x: np.ndarray, t: float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(M, C zeta, D zeta, g)`` at state ``x`` and time ``t`` (for the current)."""
        v_c, v_c_dot = self._current(t)
        return dynamics_at_state_packed(*self._packed, self._state(x), v_c, v_c_dot)

    def forward_dynamics(self, x: np.ndarray, u: np.ndarray, t: float = 0.0) -> np.ndarray:
        """``zeta_dot = M^-1 (B u - C zeta - D zeta - g)`` (n_z,)."""
        return self.rhs(t, x, u)[self.layout.zeta]

    def rhs(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State derivative ``x_dot = f(t, x, u)`` (n_x,) with the input ``u`` (n_u,)."""
        v_c, v_c_dot = self._current(t)
        return state_derivative_packed(*self._packed, self._state(x),
                                       self._vec(u, self.n_inputs, "u"), v_c, v_c_dot)

    def step(self, t: float, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
        """One Bogacki-Shampine step of length ``h`` [s] from ``t`` with ``u`` held.

        The base quaternion is renormalised after the step (SPEC 1).
        """
        if not (_finite(h) and h > 0.0):
            raise StateError(f"h: step must be a finite number > 0 s, got {h!r}")
        v_c, v_c_dot = self.stage_currents(t, h)
        return plant_step_packed(*self._packed, self._state(x),
                                 self._vec(u, self.n_inputs, "u"), float(h), v_c, v_c_dot)

    def step_within(self, t: float, x: np.ndarray, u: np.ndarray, h: float,
                    bounds: np.ndarray) -> tuple[np.ndarray, bool]:
        """:meth:`step`, and whether the new state is within ``bounds``, in one call.

        ``(x_next, within)``: ``within`` is whether ``|x_next_i| <= bounds_i`` for every
        entry (False for a non-finite one); ``bounds`` (n_x,) float. The checks of ``x``
        and ``u`` are those of :meth:`step` (:class:`StateError`), made in the same
        compiled call (:func:`~eely_model.integrators.checked_plant_step`).
        """
        if not (_finite(h) and h > 0.0):
            raise StateError(f"h: step must be a finite number > 0 s, got {h!r}")
        v_c, v_c_dot = self.stage_currents(t, h)
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(u, dtype=float)
        if x.shape != (self.n_state,) or u.shape != (self.n_inputs,):
            self._state(x)                          # raises, naming the shape
            self._vec(u, self.n_inputs, "u")
        status, x_next, within = checked_plant_step(*self._packed, x, u, float(h), v_c,
                                                    v_c_dot, bounds)
        if status == 1:                              # nothing was stepped: say what is wrong
            self._state(x)
        if status == 2:
            self._vec(u, self.n_inputs, "u")
        return x_next, within

    def stage_currents(self, t: float, h: float) -> tuple[np.ndarray, np.ndarray]:
        """The current and its rate (3, 3) at the stage times ``t + (0, 1/2, 3/4) h``.

        Inertial frame [m/s], [m/s^2]: what :meth:`step` integrates in. For a constant
        current, the same arrays on every call.
        """
        if self._still_stages is not None:
            return self._still_stages
        v_c = np.empty((3, 3))
        v_c_dot = np.empty((3, 3))
        for k, frac in enumerate(STAGE_TIMES):
            v_c[k], v_c_dot[k] = self._current(t + frac * h)
        return v_c, v_c_dot

    def step_in_current(self, x: np.ndarray, u: np.ndarray, h: float, v_c: np.ndarray,
                        v_c_dot: np.ndarray) -> np.ndarray:
        """:meth:`step` in a given current (the model's own is not used).

        ``v_c``, ``v_c_dot`` (3, 3): the current and its rate at the stage times
        ``t + (0, 1/2, 3/4) h`` (inertial frame [m/s], [m/s^2]).
        """
        if not (_finite(h) and h > 0.0):
            raise StateError(f"h: step must be a finite number > 0 s, got {h!r}")
        return plant_step_packed(*self._packed, self._state(x),
                                 self._vec(u, self.n_inputs, "u"), float(h),
                                 np.ascontiguousarray(v_c, dtype=float),
                                 np.ascontiguousarray(v_c_dot, dtype=float))

    def step_held(self, x: np.ndarray, u: np.ndarray, h: float, v_c: np.ndarray,
                  v_c_dot: np.ndarray, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step_in_current` with ``joints`` (0-based) held by a brake.

        Returns the next state and the input applied: ``u`` with the held joints' torques
        replaced by the brake's, those that make their accelerations zero at the step's
        start (held over the step).
        """
        if not (_finite(h) and h > 0.0):
            raise StateError(f"h: step must be a finite number > 0 s, got {h!r}")
        return held_plant_step_packed(*self._packed, self._state(x),
                                      self._vec(u, self.n_inputs, "u"), float(h),
                                      np.ascontiguousarray(v_c, dtype=float),
                                      np.ascontiguousarray(v_c_dot, dtype=float),
                                      np.ascontiguousarray(joints, dtype=np.int64))

    def kinetic_energy(self, x: np.ndarray) -> float:
        """``T = 1/2 zeta^T M(q) zeta`` [J]."""
        _, _, q, nu_b, qd = self.split_state(x)
        zeta = np.concatenate([nu_b, qd])
        return 0.5 * float(zeta @ self.mass_matrix(q) @ zeta)

    def potential_energy(self, x: np.ndarray) -> float:
        """Gravity + buoyancy potential ``sum_i (-W_i z_g,i + B_i z_b,i)`` [J] (z down, NED)."""
        t_b, p_b, q, _, _ = self.split_state(x)
        positions, rotations = self.link_poses(t_b, p_b, q)
        km = self.kernel
        z_g = positions[:, 2] + np.einsum("nk,nk->n", rotations[:, 2, :], km.r_g)
        z_b = positions[:, 2] + np.einsum("nk,nk->n", rotations[:, 2, :], km.r_b)
        return float(np.sum(-km.weight * z_g + km.buoyancy * z_b))

    def momentum(self, x: np.ndarray) -> np.ndarray:
        """Total spatial momentum ``[linear; angular about the origin]`` (6,), inertial frame.

        Each link's body momentum ``h_i = M_i nu_i`` is moved to the inertial frame,
        ``[R h_v; R h_w + t x R h_v]``, and summed. Conserved for a free chain in vacuum.
        """
        t_b, p_b, q, nu_b, qd = self.split_state(x)
        positions, rotations = self.link_poses(t_b, p_b, q)
        nu = self.link_twists(q, np.concatenate([nu_b, qd]))
        total = np.zeros(6)
        for i in range(self.n_links):
            h = self.kernel.mass[i] @ nu[i]
            lin = rotations[i] @ h[:3]
            total[:3] += lin
            total[3:] += rotations[i] @ h[3:] + np.cross(positions[i], lin)
        return total

    # ------------------------------------------------------------------ actuation

    def actuation_matrix(self, q: np.ndarray) -> np.ndarray:
        """Full ``B(q)`` (n_z, n_t + n_q) of SPEC 1 (thruster columns carry joint torques)."""
        return actuation_matrix_from_jacobians(self.kernel, self.link_jacobians(q))

    def actuation_derivatives(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``dB/dq`` (n_q, n_z, n_u) and ``d2B/dq2`` (n_q, n_q, n_z, n_u), closed form."""
        db_t, d2b_t = actuation_derivatives(self.kernel, self.link_jacobians(q))
        n_q, n_t = self.n_joints, self.n_thrusters
        db = np.zeros((n_q, self.n_zeta, self.n_inputs))
        d2b = np.zeros((n_q, n_q, self.n_zeta, self.n_inputs))
        db[..., :n_t] = db_t
        d2b[..., :n_t] = d2b_t
        return db, d2b

    def actuation_index(self, q: np.ndarray) -> float:
        """``sigma = det(B B^T)`` [5.1] (>= 0; 0 where rank B < n_z)."""
        b = self.actuation_matrix(q)
        return float(np.linalg.det(b @ b.T))

    def _index_terms(self, q: np.ndarray, directions: np.ndarray
                     ) -> tuple[float, np.ndarray, np.ndarray]:
        jac = self.link_jacobians(q)
        b = actuation_matrix_from_jacobians(self.kernel, jac)
        db, d2b = actuation_derivatives(self.kernel, jac)
        return actuation_index_terms(b, db, d2b, np.ascontiguousarray(directions, dtype=float))

    def index_and_gradient(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """``(sigma, d sigma/dq)`` from the joint angles ``q`` (n_q,) in one kernel call.

        Equal bit for bit to :meth:`evaluate`'s ``sigma`` and ``J_sigma[6:]``; since
        ``J_sigma = [0_{1x6}, d sigma/dq]`` [5.14], ``sigma_dot = (d sigma/dq) q_dot``
        needs the joint state alone.
        """
        sigma, grad = index_and_gradient_packed(*self._packed, self._vec(q, self.n_joints, "q"))
        return float(sigma), grad

    def indices(self, qs: np.ndarray) -> np.ndarray:
        """Sigma (n,) [5.1] at each row of the joint angles ``qs`` (n, n_q), in one call.

        Each equal to :meth:`index_and_gradient`'s at that row.
        """
        qs = np.ascontiguousarray(qs, dtype=float)
        if qs.ndim != 2 or qs.shape[1] != self.n_joints:
            raise StateError(f"qs: expected shape (n, {self.n_joints}), got {qs.shape}")
        if not all_finite(qs.reshape(-1)):
            raise StateError("qs: every entry must be finite")
        return indices_packed(*self._packed, qs)

    def actuation_index_jacobian(self, q: np.ndarray) -> np.ndarray:
        """``J_sigma = [0_{1x6}, d sigma/dq]`` (n_z,) [5.14]."""
        _, grad, _ = self._index_terms(q, np.zeros((self.n_joints, 1)))
        return np.concatenate([np.zeros(6), grad])

    def actuation_index_hessian(self, q: np.ndarray) -> np.ndarray:
        """Hessian of sigma in q (n_q, n_q) [5.15]."""
        _, _, hess = self._index_terms(q, np.eye(self.n_joints))
        return 0.5 * (hess + hess.T)

    def actuation_index_jacobian_rate(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """``J_sigma_dot = [0_{1x6}, (H q_dot)^T]`` (n_z,) [5.28]."""
        qd = self._vec(qdot, self.n_joints, "qdot")
        _, _, hv = self._index_terms(q, qd.reshape(-1, 1))
        return np.concatenate([np.zeros(6), hv[:, 0]])

    def allocate(self, q: np.ndarray, tau: np.ndarray, damping: float | None = None) -> np.ndarray:
        """Damped least-squares allocation ``u = B^T (B B^T + lambda^2 I)^-1 tau`` (n_u,)."""
        lam = self.params.allocation_damping if damping is None else float(damping)
        return damped_least_squares(self.actuation_matrix(q),
                                    self._vec(tau, self.n_zeta, "tau"), lam)

    # ------------------------------------------------------------------ fused

    def evaluate(self, x: np.ndarray, t: float = 0.0, rates: bool = True) -> ModelEvaluation:
        """All controller-side terms at state ``x`` in one kernel call.

        ``rates=False`` skips what only a model-based law needs (``C zeta``, ``D zeta``,
        ``g``, ``J_sigma_dot``, ``J_h_dot`` come back as zeros): the sliding-mode laws use it.
        """
        v_c, v_c_dot = self._current(t)
        out = evaluate_all_packed(*self._packed, self._state(x), v_c, v_c_dot, bool(rates))
        return ModelEvaluation(*out)            # the kernel's order; sigma a float

    # ------------------------------------------------------------------ validation

    @property
    def constant_current(self) -> bool:
        """Whether the current is constant.

        Then :meth:`current_arrays` and :meth:`stage_currents` give the same arrays at
        every time.
        """
        return self._still_stages is not None

    @property
    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """The packed kernel model ``(floats, ints)`` the per-step kernels take.

        Built by :func:`~eely_model.arrays.pack_kernel_model`; for a caller that calls
        :func:`~eely_model.integrators.plant_step_packed` from its own kernel.
        """
        return self._packed

    def checked_state(self, x: np.ndarray) -> np.ndarray:
        """``x`` as a contiguous float (n_x,) array; :class:`StateError` if not finite."""
        return self._state(x)

    def checked_input(self, u: np.ndarray) -> np.ndarray:
        """``u`` as a contiguous float (n_u,) array; :class:`StateError` if not finite."""
        return self._vec(u, self.n_inputs, "u")

    def current_arrays(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The current ``(v_c, v_c_dot)`` at ``t`` [s] as (3,) float arrays [m/s, m/s^2].

        What :meth:`evaluate` hands its kernel (for a constant current, the same arrays on
        every call): for a caller that calls the evaluation from its own kernel.
        """
        return self._current(t)

    def _current(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if self._still is not None:          # a constant current: the same arrays every call
            return self._still
        v_c, v_c_dot = self.current(t)
        return (np.ascontiguousarray(v_c, dtype=float).reshape(3),
                np.ascontiguousarray(v_c_dot, dtype=float).reshape(3))

    def _state(self, x: np.ndarray) -> np.ndarray:
        return self._vec(x, self.n_state, "x")

    @staticmethod
    def _vec(v: np.ndarray, n: int, name: str) -> np.ndarray:
        a = np.ascontiguousarray(v, dtype=float)
        if a.shape != (n,):
            raise StateError(f"{name}: expected shape ({n},), got {a.shape}")
        if not all_finite(a):                 # on every call: one compiled loop
            raise StateError(f"{name}: every entry must be finite, got {a}")
        return a

    @classmethod
    def _quat(cls, v: np.ndarray, name: str) -> np.ndarray:
        a = cls._vec(v, 4, name)
        norm = float(np.linalg.norm(a))
        if not 0.5 < norm < 2.0:
            raise StateError(f"{name}: quaternion [w, x, y, z] must have norm near 1 "
                             f"(0.5, 2), got {norm:g}")
        return a / norm


def load_model(path: str | Path | None = None, current: CurrentFunction | None = None
               ) -> EelyModel:
    """Load a parameter file (default: the shipped Eely file) and build the model."""
    return EelyModel(load_parameters(path), current=current)


def _finite(h: float) -> bool:
    """Whether the step ``h`` is finite (``math.isfinite``; numpy's ufunc for an array).

    A float takes ``math.isfinite``: a scalar ufunc would cost more on every step.
    """
    return isfinite(h) if isinstance(h, float | int) else bool(np.all(np.isfinite(h)))
