"""Task-space control laws (SPEC 4, SPEC 14): the public law API and the study's laws.

A law is a :class:`ControlLaw` subclass: it works on the stacked components of the tasks
and keeps its integrator state (PID integral; STA ``alpha`` and ``v``; GSTA ``z``)
explicitly, per component of every task in the priority list, in :attr:`ControlLaw.state`.
``reset()`` zeroes it. A step reads the state at step k, returns the force and writes the
state of step k+1 (explicit Euler over ``dt``). The controller runs the law on every task
at every step, so the integrators of a task that the supervisor has switched off keep
tracking its (filtered) reference; only the forces of active tasks are applied.

A law declares its gains (:attr:`ControlLaw.gain_ranges`, :attr:`ControlLaw.default_gains`)
and is registered under its name in the entry-point group ``eely.laws``
(:mod:`eely_osf_controller.plugins`); the study's three laws are registered that way too.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, NamedTuple

import numpy as np

from eely_model.jit import kernel
from eely_model.linalg import matvec


@kernel
def sta_force(s: np.ndarray, alpha: np.ndarray, v: np.ndarray, alpha_m: np.ndarray,
              eps1: np.ndarray, omega1: np.ndarray, lambda1: np.ndarray, gamma1: np.ndarray,
              dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Adaptive super-twisting [4.5]-[4.9], per component.

    ``f = -alpha |s|^(1/2) sgn(s) + v``, ``v_dot = -beta sgn(s)``,
    ``alpha_dot = omega1 sqrt(gamma1 / 2)`` while ``|s| > alpha_m`` (else 0),
    ``beta = 2 eps1 alpha + lambda1 + 4 eps1^2``.

    Returns ``(f, alpha_next, v_next)``, each (m,).
    """
    m = s.shape[0]
    f = np.empty(m)
    alpha_next = np.empty(m)
    v_next = np.empty(m)
    for i in range(m):
        sg = np.sign(s[i])
        f[i] = -alpha[i] * np.sqrt(abs(s[i])) * sg + v[i]                       # [4.5]
        beta = 2.0 * eps1[i] * alpha[i] + lambda1[i] + 4.0 * eps1[i] ** 2       # [4.9]
        v_next[i] = v[i] - dt * beta * sg                                       # [4.6]
        rate = omega1[i] * np.sqrt(0.5 * gamma1[i]) if abs(s[i]) > alpha_m[i] else 0.0
        alpha_next[i] = alpha[i] + dt * rate                                    # [4.8]
    return f, alpha_next, v_next


@kernel
def gsta_phi(s: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Moreno's ``phi1 = |s|^(1/2) sgn(s) + beta s`` and ``phi2 = phi1' phi1`` [4.11]."""
    m = s.shape[0]
    phi1 = np.empty(m)
    phi2 = np.empty(m)
    for i in range(m):
        sg = np.sign(s[i])
        r = np.sqrt(abs(s[i]))
        phi1[i] = r * sg + beta[i] * s[i]
        phi2[i] = 0.5 * sg + 1.5 * beta[i] * r * sg + beta[i] ** 2 * s[i]
    return phi1, phi2


@kernel
def gsta_force(s: np.ndarray, z: np.ndarray, k1: np.ndarray, k2: np.ndarray,
               beta: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalized super-twisting [4.11]: ``f = -k1 phi1(s) + z``, ``z_dot = -k2 phi2(s)``."""
    phi1, phi2 = gsta_phi(s, beta)
    return -k1 * phi1 + z, z - dt * k2 * phi2


@kernel
def pid_force(e: np.ndarray, e_dot: np.ndarray, h: np.ndarray, lam: np.ndarray,
              jmn: np.ndarray, integral: np.ndarray, kp: np.ndarray, kd: np.ndarray,
              ki: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """PID with model compensation [8.1]: ``(f, integral_next)``, each (m,).

    ``f = M_x (a - h + jmn)``, ``a = -(K_p e + K_d e_dot + K_i int e dt)``, the integral
    advanced by ``dt e`` (explicit Euler); the products are numpy's BLAS
    (:func:`~eely_model.linalg.matvec`), so a caller outside a kernel gets the same bits.
    """
    m = e.shape[0]
    w = np.empty(m)
    integral_next = np.empty(m)
    for i in range(m):
        a = -(kp[i] * e[i] + kd[i] * e_dot[i] + ki[i] * integral[i])
        w[i] = a - h[i] + jmn[i]
        integral_next[i] = integral[i] + dt * e[i]
    return matvec(lam, w), integral_next                                     # [8.1]


class LawInputs(NamedTuple):
    """What a law sees of the tasks at one step (stacked components, m rows).

    Attributes
    ----------
    rows : (m,) int indices of these components in the law's full state (every task's
        components, in priority order: :attr:`OSFController.components
        <eely_osf_controller.controller.OSFController.components>`).
    e, e_dot : (m,) task errors ``x - x_d`` and their rates (m, rad-vector part, rad,
        unitless, per component).
    h : (m,) drifts: ``e_dd = J zeta_dot + h`` (:mod:`eely_osf_controller.tasks`).
    lam : (m, m) block-diagonal task inertia M_x [3.13] (laws with ``uses_model``; else
        empty).
    jmn : (m,) ``J M^-1 (C zeta + D zeta + g)`` (laws with ``uses_model``; else empty).
    dt : step [s].
    limited : whether the previous step's command was not delivered whole: the DLS answer
        beyond an actuator's limit (the actuators clip it), or the constrained
        allocation's torques scaled or its fallback (:attr:`OSFController.limited
        <eely_osf_controller.controller.OSFController.limited>`). An anti-windup law stops
        its integrators growing while it holds (:mod:`eely_osf_controller.robust_laws`).
    acc : (m,) the reference accelerations' part of ``-h`` (``h`` with the references'
        accelerations zeroed is ``h + acc``), for a law with
        :attr:`ControlLaw.uses_reference_acceleration`; else empty.
    """

    rows: np.ndarray
    e: np.ndarray
    e_dot: np.ndarray
    h: np.ndarray
    lam: np.ndarray
    jmn: np.ndarray
    dt: float
    limited: bool = False
    acc: np.ndarray = np.zeros(0)


GAIN_RANGES = ("[0, inf)", "(0, inf)", "[0, 1]")
"""The ranges a gain may declare in :attr:`ControlLaw.gain_ranges`."""

GainValue = float | Sequence[float]
"""A gain: a scalar for every component of a task, or one value per component."""


class ControlLaw:
    """Base class of a task-space control law (SPEC 14): explicit per-component state.

    A subclass sets the class attributes below and implements :meth:`force`; registered
    under its :attr:`name` in the entry-point group ``eely.laws``, it runs wherever a
    built-in law does (``eely sim --controller NAME``, the controller node, campaigns).

    Parameters
    ----------
    gains : gain name -> (m_all,) per-component values for every task of the priority
        list, stacked in priority order (from :attr:`default_gains` and the gains file).

    Attributes
    ----------
    name : the law's name (its entry point's).
    state_names : the per-component integrator states, each (m_all,), zeroed by
        :meth:`reset`.
    uses_model : whether :meth:`force` needs ``inp.lam`` (M_x) and ``inp.jmn``.
    uses_reference_acceleration : whether :meth:`force` needs ``inp.acc`` (an instance
        may set it from its gains; the controller then computes the task terms a second
        time, and the in-process runner takes the per-step path).
    gain_ranges : gain name -> a range of :data:`GAIN_RANGES`. A gain named ``k_dis``
        is the controller's: the null-space damping ``-N_x K_dis zeta`` of each task
        (a scalar per task), added to the task's torque.
    default_gains : task kind -> gain -> a scalar or one value per component (the shape
        of a gains file's ``law:`` entry), so that the law runs with no gains file.
    state : state name -> (m_all,) array (views of one array: a step writes in place).
    """

    name: ClassVar[str] = ""
    state_names: ClassVar[tuple[str, ...]] = ()
    uses_model: ClassVar[bool] = False
    uses_reference_acceleration: bool = False
    gain_ranges: ClassVar[Mapping[str, str]] = {}
    default_gains: ClassVar[Mapping[str, Mapping[str, GainValue]]] = {}

    def __init__(self, gains: Mapping[str, np.ndarray]) -> None:
        self.gains = {k: np.ascontiguousarray(v, dtype=float) for k, v in gains.items()}
        sizes = {v.size for v in self.gains.values()}
        self.size = sizes.pop() if len(sizes) == 1 else 0
        self.states = np.zeros((len(self.state_names), self.size))
        """Every state, one row each in :attr:`state_names` order."""
        self.state: dict[str, np.ndarray] = {k: self.states[i]
                                             for i, k in enumerate(self.state_names)}
        self.reset()

    def reset(self) -> None:
        """Zero every integrator state (alpha starts at 0 [SPEC 4])."""
        self.states[:] = 0.0

    def force(self, inp: LawInputs) -> np.ndarray:
        """Task forces f (m,) of the rows ``inp.rows`` at step k.

        Reads ``state[...][inp.rows]`` at step k and writes it for step k + 1.
        """
        raise NotImplementedError


def law_declaration_error(name: str, cls: type[ControlLaw]) -> str:
    """Why ``cls`` cannot be the law registered as ``name`` ('' if it can).

    Checks the class attributes of :class:`ControlLaw`: the name, the states, the gains'
    ranges and the default gains (every task entry complete, every value in its range).
    """
    from eely_osf_controller.errors import GainsError
    from eely_osf_controller.gains import gain_value

    if cls.name != name:
        return f"its name attribute is {cls.name!r}, its entry point's {name!r}"
    if cls.force is ControlLaw.force:
        return "it does not implement force(inp)"
    if not (isinstance(cls.state_names, tuple)
            and all(isinstance(s, str) and s for s in cls.state_names)):
        return f"state_names: must be a tuple of names, got {cls.state_names!r}"
    if not isinstance(cls.gain_ranges, Mapping):
        return f"gain_ranges: must be a mapping of gain -> range, got {cls.gain_ranges!r}"
    for gain, bound in cls.gain_ranges.items():
        if bound not in GAIN_RANGES:
            return f"gain_ranges.{gain}: must be one of {', '.join(GAIN_RANGES)}, got {bound!r}"
    if not isinstance(cls.default_gains, Mapping):
        return f"default_gains: must be a mapping of task kind -> gains, got " \
               f"{cls.default_gains!r}"
    for kind, entry in cls.default_gains.items():
        if not isinstance(entry, Mapping):
            return f"default_gains.{kind}: must be a mapping of gains, got {entry!r}"
        for gain in entry:
            if gain not in cls.gain_ranges:
                return f"default_gains.{kind}.{gain}: not a gain of gain_ranges " \
                       f"({', '.join(cls.gain_ranges)})"
        for gain, bound in cls.gain_ranges.items():
            if gain not in entry:
                return f"default_gains.{kind}.{gain}: missing"
            try:
                gain_value(entry[gain], f"default_gains.{kind}.{gain}", bound)
            except GainsError as exc:
                return str(exc)
    return ""


class PidLaw(ControlLaw):
    """PID with model compensation [8.1]-[8.5].

    ``f_x = M_x (x_dd_d - K_p e - K_d e_dot - K_i int e dt) + c_x + d_x + g_x``, which with the
    drift ``h = J_dot zeta - x_dd_d`` is ``f_x = M_x (a - h + J M^-1 (C zeta + D zeta + g))``;
    the task's torque adds Khatib's null-space damping ``-N_x K_dis zeta`` (SPEC 4).
    """

    name = "pid"
    state_names = ("integral",)
    uses_model = True
    gain_ranges = {"kp": "[0, inf)", "kd": "[0, inf)", "ki": "[0, inf)", "k_dis": "[0, inf)"}
    default_gains = {                                   # SPEC 4, the study's table
        "head": {"kp": 400.0, "kd": 20.0, "ki": 30.0, "k_dis": 4.0},
        "joints": {"kp": 25.0, "kd": 2.5, "ki": 0.5, "k_dis": 4.0},
        "sigma": {"kp": 30.0, "kd": 2.0, "ki": 2.0, "k_dis": 4.0},
    }

    def force(self, inp: LawInputs) -> np.ndarray:  # noqa: D102
        g = self.gains
        r = inp.rows
        f, integral = pid_force(inp.e, inp.e_dot, inp.h, inp.lam, inp.jmn,
                                self.state["integral"][r], g["kp"][r], g["kd"][r], g["ki"][r],
                                inp.dt)                                          # [8.1]
        self.state["integral"][r] = integral
        return f


class StaLaw(ControlLaw):
    """Super-twisting with adaptive gains [4.5]-[4.9] on ``s = e + e_dot`` [4.3]."""

    name = "sta"
    state_names = ("alpha", "v")
    gain_ranges = {"alpha_m": "(0, inf)", "eps1": "[0, inf)", "omega1": "[0, inf)",
                   "lambda1": "[0, inf)", "gamma1": "[0, inf)"}
    default_gains = {                                   # SPEC 4 (gamma1: a decision)
        "head": {"alpha_m": 0.005, "eps1": 0.0001, "omega1": 8.0, "lambda1": 0.1,
                 "gamma1": 1.0},
        "joints": {"alpha_m": 0.005, "eps1": 0.0001, "omega1": 3.5, "lambda1": 0.1,
                   "gamma1": 1.0},
        "sigma": {"alpha_m": 0.005, "eps1": 0.0001, "omega1": 20.0, "lambda1": 2.0,
                  "gamma1": 2.0},
    }

    def force(self, inp: LawInputs) -> np.ndarray:  # noqa: D102
        g = self.gains
        r = inp.rows
        f, alpha, v = sta_force(inp.e + inp.e_dot, self.state["alpha"][r], self.state["v"][r],
                                g["alpha_m"][r], g["eps1"][r], g["omega1"][r],
                                g["lambda1"][r], g["gamma1"][r], inp.dt)
        self.state["alpha"][r] = alpha
        self.state["v"][r] = v
        return f


class GstaLaw(ControlLaw):
    """Generalized super-twisting [4.11] on ``s = e + e_dot`` [4.3]."""

    name = "gsta"
    state_names = ("z",)
    gain_ranges = {"k1": "[0, inf)", "k2": "[0, inf)", "beta": "[0, inf)"}
    default_gains = {                                   # SPEC 4, the study's table
        "head": {"k1": 7.0, "k2": 0.06, "beta": 15.0},
        "joints": {"k1": 0.5, "k2": 2.0, "beta": 15.0},
        "sigma": {"k1": 5.0, "k2": 0.2, "beta": 20.0},
    }

    def force(self, inp: LawInputs) -> np.ndarray:  # noqa: D102
        g = self.gains
        r = inp.rows
        f, z = gsta_force(inp.e + inp.e_dot, self.state["z"][r], g["k1"][r], g["k2"][r],
                          g["beta"][r], inp.dt)
        self.state["z"][r] = z
        return f


def describe_gains(cls: type[ControlLaw]) -> dict[str, Any]:
    """A law's gains as a gains file writes them: ``{law: default_gains}`` (JSON-ready)."""
    return {cls.name: {kind: {g: (list(v) if isinstance(v, Sequence) else v)
                              for g, v in entry.items()}
                       for kind, entry in cls.default_gains.items()}}
