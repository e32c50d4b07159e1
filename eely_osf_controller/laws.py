"""Task-space control laws (SPEC 4): PID with compensation, adaptive STA, GSTA.

Every law works on the stacked components of the active tasks and keeps its integrator
state (PID integral; STA ``alpha`` and ``v``; GSTA ``z``) explicitly, per component of
every task in the priority list, in :attr:`ControlLaw.state`. ``reset()`` zeroes it. A
step reads the state at step k, returns the force and writes the state of step k+1
(explicit Euler over ``dt``). The controller runs the law on every task at every step, so
the integrators of a task that the supervisor has switched off keep tracking its (filtered)
reference; only the forces of active tasks are applied.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from eely_model.jit import kernel
from eely_model.linalg import matvec

LAWS = ("pid", "sta", "gsta")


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
    advanced by ``dt e`` (explicit Euler): :meth:`PidLaw.force`'s operations in its order,
    its products numpy's BLAS (:func:`~eely_model.linalg.matvec`), so its bits.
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
    """What a law sees of the active tasks at one step (stacked components, m rows).

    Attributes
    ----------
    rows : (m,) int indices of these components in the law's full state.
    e, e_dot, h : (m,) errors, error rates and drifts (see :mod:`eely_osf_controller.tasks`).
    lam : (m, m) block-diagonal task inertia M_x.
    jmn : (m,) ``J M^-1 (C zeta + D zeta + g)`` (the PID compensation's model terms).
    dt : step [s].
    """

    rows: np.ndarray
    e: np.ndarray
    e_dot: np.ndarray
    h: np.ndarray
    lam: np.ndarray
    jmn: np.ndarray
    dt: float


class ControlLaw:
    """Base class: explicit per-component state over all tasks of the priority list.

    Parameters
    ----------
    gains : name -> (m_all,) per-component gain arrays for every task, stacked.
    """

    name = ""
    state_names: tuple[str, ...] = ()
    uses_model = False

    def __init__(self, gains: dict[str, np.ndarray]) -> None:
        self.gains = {k: np.ascontiguousarray(v, dtype=float) for k, v in gains.items()}
        sizes = {v.size for v in self.gains.values()}
        self.size = sizes.pop() if len(sizes) == 1 else 0
        self.state: dict[str, np.ndarray] = {}
        self.reset()

    def reset(self) -> None:
        """Zero every integrator state (alpha starts at 0 [SPEC 4])."""
        self.state = {k: np.zeros(self.size) for k in self.state_names}

    def force(self, inp: LawInputs) -> np.ndarray:
        """Task forces (m,) at step k; advances the rows' state to step k+1."""
        raise NotImplementedError


class PidLaw(ControlLaw):
    """PID with model compensation [8.1]-[8.5].

    ``f_x = M_x (x_dd_d - K_p e - K_d e_dot - K_i int e dt) + c_x + d_x + g_x``, which with the
    drift ``h = J_dot zeta - x_dd_d`` is ``f_x = M_x (a - h + J M^-1 (C zeta + D zeta + g))``.
    """

    name = "pid"
    state_names = ("integral",)
    uses_model = True

    def force(self, inp: LawInputs) -> np.ndarray:  # noqa: D102
        g = self.gains
        r = inp.rows
        integral = self.state["integral"][r]
        a = -(g["kp"][r] * inp.e + g["kd"][r] * inp.e_dot + g["ki"][r] * integral)
        f: np.ndarray = inp.lam @ (a - inp.h + inp.jmn)                         # [8.1]
        self.state["integral"][r] = integral + inp.dt * inp.e
        return f


class StaLaw(ControlLaw):
    """Super-twisting with adaptive gains [4.5]-[4.9] on ``s = e + e_dot`` [4.3]."""

    name = "sta"
    state_names = ("alpha", "v")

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

    def force(self, inp: LawInputs) -> np.ndarray:  # noqa: D102
        g = self.gains
        r = inp.rows
        f, z = gsta_force(inp.e + inp.e_dot, self.state["z"][r], g["k1"][r], g["k2"][r],
                          g["beta"][r], inp.dt)
        self.state["z"][r] = z
        return f


LAW_CLASSES: dict[str, type[ControlLaw]] = {"pid": PidLaw, "sta": StaLaw, "gsta": GstaLaw}
