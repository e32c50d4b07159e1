"""Operational-space tasks [ch. 6] (SPEC 2, SPEC 14): coordinate error, Jacobian and drift.

A task kind is a :class:`TaskKind` subclass registered under its name in the entry-point
group ``eely.tasks`` (:mod:`eely_osf_controller.plugins`); the study's three kinds
(:class:`HeadTask`, :class:`JointsTask`, :class:`SigmaTask`) are registered that way too.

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

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import numpy as np

from eely_model.jit import kernel
from eely_model.layout import layout
from eely_model.lie import quat_multiply, quat_to_rot, rot_to_quat, skew
from eely_osf_controller.errors import ControllerError
from eely_reference.filter import FilterOutput
from eely_reference.orientation import orientation_reference

if TYPE_CHECKING:
    from eely_model import ModelEvaluation

CHANNELS = ("head", "joints", "sigma")
"""The reference channels (SPEC 5): what a scheduled task's set-points are filtered as."""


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
    kind : an installed task kind (``head``, ``joints``, ``sigma`` or a plugin's).
    set_based : the task is switched on and off by the set-based supervisor.
    options : the kind's options, as (name, value) pairs (the scenario's ``options``).
    channel : the reference channel of a scheduled task (default: its kind's
        :attr:`TaskKind.channel`); unused for a set-based one.
    """

    kind: str
    set_based: bool = False
    options: tuple[tuple[str, Any], ...] = ()
    channel: str = ""

    def task(self, n_joints: int, field: str = "tasks") -> TaskKind:
        """The task kind's object for a vehicle of ``n_joints`` joints.

        Raises :class:`ControllerError` naming ``field`` for a kind that is not installed
        or options it refuses.
        """
        from eely_osf_controller import plugins

        cls = plugins.task_class(self.kind, f"{field}.kind")
        return cls(n_joints, dict(self.options), field)

    def components(self, n_joints: int) -> tuple[str, ...]:
        """Names of the task's components, in order (errors topics and metrics)."""
        return self.task(n_joints).components

    def reference_key(self, n_joints: int) -> str:
        """Where the task's reference is in a step's references.

        A scheduled task's: its channel (``head``, ``joints``, ``sigma``); a set-based
        one's: its (one) component's name, the supervisor's reference of it (``sigma``
        for the actuation index).
        """
        if self.set_based:
            return self.task(n_joints).components[0]
        if self.channel:
            return self.channel
        from eely_osf_controller import plugins

        return str(plugins.task_class(self.kind, "kind").channel)

    def size(self, n_joints: int) -> int:
        """Task dimension m."""
        return len(self.components(n_joints))


class TaskKind:
    """Base class of a task kind (SPEC 14).

    A subclass sets the class attributes and implements :meth:`terms`; registered under
    its :attr:`name` in the entry-point group ``eely.tasks``, it can appear in a scenario's
    task list like a built-in kind (``kind: NAME``, its ``options``), switched by the
    set-based supervisor if it is scalar (``set_based: {lower, upper}``).

    Parameters
    ----------
    n_joints : the vehicle's joints n_q (the state layout follows, :attr:`layout`).
    options : the scenario entry's ``options`` (a subclass checks them in
        :meth:`configure`).
    field : the scenario field of the task, for error messages (``tasks[1]``).

    Attributes
    ----------
    name : the kind's name (its entry point's).
    channel : the reference channel a scheduled task of this kind takes (``head``,
        ``joints`` or ``sigma``: its set-points are that channel's, filtered with its
        constants, SPEC 5); also the filter constants of its set-based reference.
    unit : the unit of the task's coordinate in a scenario file: ``m``, ``deg`` (radians
        inside: set-based bounds are converted) or ``-``.
    default_gains : law name -> gain -> value, for laws whose own
        :attr:`~eely_osf_controller.laws.ControlLaw.default_gains` do not know this kind.
    measured_from_state : whether :meth:`measure` needs the state alone (then a supervisor
        that has no evaluation of the model at hand does not make one).
    components : the component names (errors topics and metrics), in order.
    """

    name: ClassVar[str] = ""
    channel: ClassVar[str] = "sigma"
    unit: ClassVar[str] = "-"
    default_gains: ClassVar[Mapping[str, Mapping[str, Any]]] = {}
    measured_from_state: ClassVar[bool] = False

    def __init__(self, n_joints: int, options: Mapping[str, Any] | None = None,
                 field: str = "tasks") -> None:
        self.n_joints = int(n_joints)
        self.layout = layout(self.n_joints)
        self.field = field
        self.options = dict(options or {})
        self.components: tuple[str, ...] = self.configure(self.options)

    @property
    def size(self) -> int:
        """Task dimension m."""
        return len(self.components)

    def configure(self, options: Mapping[str, Any]) -> tuple[str, ...]:
        """Check the scenario's ``options`` and return the component names.

        The base takes no options. Raise :class:`ControllerError` naming
        ``f"{self.field}.options.NAME"`` for a bad one.
        """
        self.no_options(options)
        return ()

    def no_options(self, options: Mapping[str, Any], allowed: tuple[str, ...] = ()) -> None:
        """Raise :class:`ControllerError` for an option not in ``allowed``."""
        for key in options:
            if key not in allowed:
                raise ControllerError(f"{self.field}.options.{key}: unknown option of the "
                                      f"{self.name} task; allowed: "
                                      f"{', '.join(allowed) or 'none'}")

    def reference(self, channel: FilterOutput) -> FilterOutput:
        """The task's own reference (size,) from its channel's (default: all of it)."""
        return channel

    def terms(self, x: np.ndarray, ev: ModelEvaluation, ref: FilterOutput) -> TaskTerms:
        """``(e, e_dot, J, h)`` at the state ``x`` (n_x,) for the reference ``ref``.

        ``ev`` is the controller model's evaluation at ``x``; ``ref`` the task's filtered
        reference (value, rate, accel), each (size,). ``J`` is (size, n_z) with
        ``e_dd = J zeta_dot + h``.
        """
        raise NotImplementedError

    def measure(self, x: np.ndarray, ev: ModelEvaluation | None) -> tuple[float, float]:
        """``(value, rate)`` of a scalar task's coordinate at ``x`` (set-based tasks).

        What the set-based supervisor decides on. ``ev``: the controller model's
        evaluation at ``x`` when at hand (None in a supervisor that has none). The default
        takes them from :meth:`terms` on a zero reference.
        """
        if ev is None:
            raise ControllerError(f"{self.field}: the {self.name} task needs the model's "
                                  "evaluation to be measured")
        zero = np.zeros(1)
        t = self.terms(x, ev, FilterOutput(zero, zero, zero))
        return float(t.e[0]), float(t.e_dot[0])


def task_declaration_error(name: str, cls: type[TaskKind]) -> str:
    """Why ``cls`` cannot be the task kind registered as ``name`` ('' if it can)."""
    if cls.name != name:
        return f"its name attribute is {cls.name!r}, its entry point's {name!r}"
    if cls.terms is TaskKind.terms:
        return "it does not implement terms(x, ev, ref)"
    if cls.channel not in CHANNELS:
        return f"channel: must be one of {', '.join(CHANNELS)}, got {cls.channel!r}"
    if cls.unit not in ("m", "deg", "-"):
        return f"unit: must be one of m, deg, -, got {cls.unit!r}"
    if not isinstance(cls.default_gains, Mapping):
        return f"default_gains: must be a mapping of law -> gains, got {cls.default_gains!r}"
    return ""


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


@kernel
def head_terms(t_h: np.ndarray, r_h: np.ndarray, j_h: np.ndarray, j_h_dot: np.ndarray,
               zeta: np.ndarray, value: np.ndarray, rate: np.ndarray, accel: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`head_task_terms` for the filtered ``[x y z roll pitch yaw]`` reference.

    ``value``, ``rate``, ``accel`` (6,): position [m] and ZYX angles [rad], their rates
    and accelerations; the orientation reference is built with ZYX kinematics (SPEC 5).
    """
    p_d, w_d, w_dot_d = orientation_reference(value[3:6], rate[3:6], accel[3:6])
    return head_task_terms(t_h, r_h, j_h, j_h_dot, zeta, value[0:3], rate[0:3], accel[0:3],
                           p_d, w_d, w_dot_d)


@kernel
def joint_terms(q: np.ndarray, qd: np.ndarray, value: np.ndarray, rate: np.ndarray,
                accel: np.ndarray, jac: np.ndarray, e: np.ndarray, e_dot: np.ndarray,
                h: np.ndarray) -> None:
    """Joint task [6.19] into ``e``, ``e_dot``, ``h`` (n_q,) and ``jac`` (n_q, n_z).

    ``e = q - q_d``, ``J = [0 I]``, ``h = -q_dd_d`` (angles in rad); ``jac`` must hold
    zeros (its identity block is written).
    """
    n_q = q.shape[0]
    for j in range(n_q):
        e[j] = q[j] - value[j]
        e_dot[j] = qd[j] - rate[j]
        jac[j, 6 + j] = 1.0
        h[j] = -accel[j]


@kernel
def sigma_terms(sigma: float, j_sigma: np.ndarray, j_sigma_dot: np.ndarray,
                zeta: np.ndarray, value: float, rate: float, accel: float
                ) -> tuple[float, float, float]:
    """Actuation-index task [5.14], [5.15]: ``(e, e_dot, h)``; ``J = J_sigma`` (1, n_z).

    ``e = sigma - sigma_d``, ``e_dot = J_sigma zeta - sigma_d_dot``, ``h = J_sigma_dot zeta
    - sigma_dd_d``; the products are the BLAS dot numpy's ``J @ zeta`` calls.
    """
    return (sigma - value, np.dot(j_sigma, zeta) - rate, np.dot(j_sigma_dot, zeta) - accel)


class HeadTask(TaskKind):
    """End-effector pose [6.12]: head position and the error quaternion's vector part."""

    name = "head"
    channel = "head"
    unit = "m"

    def configure(self, options: Mapping[str, Any]) -> tuple[str, ...]:  # noqa: D102
        self.no_options(options)
        return ("x", "y", "z", "ex", "ey", "ez")

    def terms(self, x: np.ndarray, ev: ModelEvaluation,  # noqa: D102
              ref: FilterOutput) -> TaskTerms:
        return TaskTerms(*head_terms(ev.head_position, ev.head_rotation, ev.J_h, ev.J_h_dot,
                                     x[self.layout.zeta], ref.value, ref.rate, ref.accel))


class JointsTask(TaskKind):
    """Joint angles [6.19]: every joint's angle against its reference."""

    name = "joints"
    channel = "joints"
    unit = "deg"

    def configure(self, options: Mapping[str, Any]) -> tuple[str, ...]:  # noqa: D102
        self.no_options(options)
        self._jac = joint_jacobian(self.n_joints)
        return tuple(f"q{i + 1}" for i in range(self.n_joints))

    def terms(self, x: np.ndarray, ev: ModelEvaluation,  # noqa: D102
              ref: FilterOutput) -> TaskTerms:
        n = self.n_joints
        e, e_dot, h = np.empty(n), np.empty(n), np.empty(n)
        jac = np.zeros((n, self.layout.n_zeta))
        joint_terms(x[self.layout.q], x[self.layout.q_dot], ref.value, ref.rate, ref.accel,
                    jac, e, e_dot, h)
        return TaskTerms(e, e_dot, jac, h)


class SigmaTask(TaskKind):
    """Actuation index [5.1], [5.14]: sigma = det(B B^T) of the controller's model."""

    name = "sigma"
    channel = "sigma"
    unit = "-"

    def configure(self, options: Mapping[str, Any]) -> tuple[str, ...]:  # noqa: D102
        self.no_options(options)
        return ("sigma",)

    def terms(self, x: np.ndarray, ev: ModelEvaluation,  # noqa: D102
              ref: FilterOutput) -> TaskTerms:
        e, e_dot, h = sigma_terms(ev.sigma, ev.J_sigma, ev.J_sigma_dot, x[self.layout.zeta],
                                  ref.value[0], ref.rate[0], ref.accel[0])
        return TaskTerms(np.array([e]), np.array([e_dot]), ev.J_sigma.reshape(1, -1),
                         np.array([h]))

    def measure(self, x: np.ndarray, ev: ModelEvaluation | None  # noqa: D102
                ) -> tuple[float, float]:
        raise ControllerError("the sigma task is measured by its supervisor's own model "
                              "(SupervisorLoop)")
