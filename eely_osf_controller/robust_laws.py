"""Laws for the imperfect world (SPEC 14): anti-windup, a filtered rate, falling gains.

They are registered as built-ins in ``eely.laws`` beside the study's three. Each is its
study family's law with these changes (``pid_aw`` with ``tau_d = 0`` and ``gsta_aw`` are
the study's laws bit for bit while no command is limited):

- **Anti-windup by conditional integration** (Astrom and Hagglund, *Advanced PID
  Control*, ISA 2006, sec. 3.5; for the super-twisting's integral state, the same idea as
  Seeber and Reichhartinger, "Conditioned super-twisting algorithm for systems with
  saturated control action", Automatica 116, 2020): while the previous step's command was
  not delivered whole (:attr:`LawInputs.limited <eely_osf_controller.laws.LawInputs>`),
  an integrator component is held wherever its update would grow its magnitude; it may
  still shrink. The PID's integral, the STA's ``v`` and adaptive gain ``alpha``, the
  GSTA's ``z``.
- ``pid_aw``: a first-order low-pass on the error rate, time constant ``tau_d`` [s]
  (0: the raw rate, as the study's PID), ``e_dot_f <- e_dot_f + dt / (tau_d + dt)
  (e_dot - e_dot_f)``, started at the first step's rate; and the reference-acceleration
  feedforward weighted per task by ``ff`` in [0, 1] (1, the study: ``f_x = M_x (x_dd_d +
  a - ...)``; 0: a PID without it, ``x_dd_d`` left out of the drift ``h``); and a lead
  that compensates a first-order lag of the actuators, time constant ``t_act`` [s] (0, the
  study: none): the force passes through ``(1 + t_act s) / (1 + tau_c s)``, which cancels
  the actuators' ``1 / (1 + t_act s)`` and leaves the faster ``1 / (1 + tau_c s)``
  (a lead compensator: Franklin, Powell and Emami-Naeini, *Feedback Control of Dynamic
  Systems*, 7th ed., 2015, sec. 6.7). The loop's bandwidth stays the study's: without it,
  a thruster lag of 0.1 s against the head's ``K_p`` (20 rad/s) is unstable.
- ``sta_aw``: the adaptation of Shtessel, Taleb and Plestan, "A novel adaptive-gain
  supertwisting sliding mode controller", Automatica 48(5), 2012, eq. (13): ``alpha``
  rises at ``omega1 sqrt(gamma1 / 2)`` while ``|s| > mu`` and falls otherwise, at
  ``fall`` times that rate (their law: ``fall = 1``), down to ``alpha_min``. The study's
  law [4.8] only rises (``fall = 0``; its ``alpha_m`` is this ``mu``), so sensor noise that
  crosses ``mu`` winds the gain up for good; here the gain follows the sliding variable's
  real excursions. ``mu`` is sized from the noise of ``s = e + e_dot`` (a few of its
  standard deviations): on pure noise below it the gain stays at its floor.
- ``gsta_aw``: the GSTA with the anti-windup alone.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from eely_osf_controller.laws import ControlLaw, LawInputs, gsta_phi, pid_force


def _low_pass(prev: np.ndarray, u: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    """One backward-Euler step of ``tau y' + y = u`` from ``prev``."""
    return prev + dt / (tau + dt) * (u - prev)


def _held(grows: np.ndarray, limited: bool) -> np.ndarray:
    """The components to hold: those whose update grows them, while the command is limited."""
    return grows if limited else np.zeros(grows.shape, dtype=bool)


class PidAwLaw(ControlLaw):
    """PID with model compensation [8.1], conditional integration and a filtered rate.

    ``f_x = M_x (a - h_w + J M^-1 (C zeta + D zeta + g))``, ``a = -(K_p e + K_d e_dot_f +
    K_i int e dt)``, ``h_w = h + (1 - ff) acc`` (``acc``: the references' accelerations,
    :class:`LawInputs`); the integral is held while limited where ``e`` and it share a
    sign. With ``t_act > 0`` the law returns the lead ``y + t_act (y - y_prev) / dt`` of
    ``y``, ``f_x`` low-passed with time constant ``tau_c`` (``y <- y + dt / (tau_c + dt)
    (f_x - y)``, started at the first step's force): ``(1 + t_act s) / (1 + tau_c s)``
    discretised backwards.
    """

    name = "pid_aw"
    state_names = ("integral", "e_dot_f", "primed", "f_lp")
    uses_model = True
    gain_ranges = {"kp": "[0, inf)", "kd": "[0, inf)", "ki": "[0, inf)", "k_dis": "[0, inf)",
                   "tau_d": "[0, inf)", "ff": "[0, 1]", "t_act": "[0, inf)",
                   "tau_c": "[0, inf)"}
    default_gains = {
        "head": {"kp": 400.0, "kd": 20.0, "ki": 30.0, "k_dis": 4.0, "tau_d": 0.02, "ff": 1.0,
                 "t_act": 0.0, "tau_c": 0.02},
        "joints": {"kp": 25.0, "kd": 2.5, "ki": 0.5, "k_dis": 4.0, "tau_d": 0.02, "ff": 1.0,
                   "t_act": 0.0, "tau_c": 0.02},
        "sigma": {"kp": 30.0, "kd": 2.0, "ki": 2.0, "k_dis": 4.0, "tau_d": 0.02, "ff": 1.0,
                  "t_act": 0.0, "tau_c": 0.02},
    }

    def __init__(self, gains: Mapping[str, np.ndarray]) -> None:
        super().__init__(gains)
        self.uses_reference_acceleration = bool(np.any(self.gains["ff"] != 1.0))
        self.compensates_lag = bool(np.any(self.gains["t_act"] > 0.0))

    def force(self, inp: LawInputs) -> np.ndarray:  # noqa: D102
        g, r, st = self.gains, inp.rows, self.state
        h = inp.h
        if self.uses_reference_acceleration:
            h = h + (1.0 - g["ff"][r]) * inp.acc
        tau_d = g["tau_d"][r]
        prev = st["e_dot_f"][r]
        primed = st["primed"][r] != 0.0
        smooth = _low_pass(prev, inp.e_dot, tau_d, inp.dt)
        rate = np.where((tau_d > 0.0) & primed, smooth, inp.e_dot)
        st["e_dot_f"][r] = rate
        st["primed"][r] = 1.0
        integral = st["integral"][r]
        f, integral_next = pid_force(inp.e, rate, h, inp.lam, inp.jmn, integral,
                                     g["kp"][r], g["kd"][r], g["ki"][r], inp.dt)   # [8.1]
        held = _held(inp.e * integral >= 0.0, inp.limited)
        st["integral"][r] = np.where(held, integral, integral_next)
        if not self.compensates_lag:
            return f
        y_prev = np.where(primed, st["f_lp"][r], f)
        y = _low_pass(y_prev, f, g["tau_c"][r], inp.dt)
        st["f_lp"][r] = y
        return y + g["t_act"][r] * (y - y_prev) / inp.dt


class StaAwLaw(ControlLaw):
    """Adaptive super-twisting on ``s = e + e_dot`` [4.3] whose gain falls back.

    ``f = -alpha |s|^(1/2) sgn(s) + v`` [4.5], ``v_dot = -beta sgn(s)`` [4.6], ``beta =
    2 eps1 alpha + lambda1 + 4 eps1^2`` [4.9]; ``alpha_dot = omega1 sqrt(gamma1 / 2)``
    while ``|s| > mu``, ``-fall omega1 sqrt(gamma1 / 2)`` otherwise, ``alpha >=
    alpha_min`` (Shtessel et al. 2012, eq. 13); conditional integration of ``v`` and
    ``alpha`` while limited.
    """

    name = "sta_aw"
    state_names = ("alpha", "v")
    gain_ranges = {"mu": "(0, inf)", "fall": "[0, 1]", "alpha_min": "[0, inf)",
                   "eps1": "[0, inf)", "omega1": "[0, inf)", "lambda1": "[0, inf)",
                   "gamma1": "[0, inf)"}
    default_gains = {
        "head": {"mu": 0.005, "fall": 0.02, "alpha_min": 0.0, "eps1": 0.0001, "omega1": 8.0,
                 "lambda1": 0.1, "gamma1": 1.0},
        "joints": {"mu": 0.005, "fall": 0.02, "alpha_min": 0.0, "eps1": 0.0001,
                   "omega1": 3.5, "lambda1": 0.1, "gamma1": 1.0},
        "sigma": {"mu": 0.005, "fall": 0.02, "alpha_min": 0.0, "eps1": 0.0001, "omega1": 20.0,
                  "lambda1": 2.0, "gamma1": 2.0},
    }

    def force(self, inp: LawInputs) -> np.ndarray:  # noqa: D102
        g, r, st = self.gains, inp.rows, self.state
        s = inp.e + inp.e_dot                                                    # [4.3]
        sg = np.sign(s)
        alpha, v = st["alpha"][r], st["v"][r]
        eps1 = g["eps1"][r]
        f = -alpha * np.sqrt(np.abs(s)) * sg + v                                 # [4.5]
        beta = 2.0 * eps1 * alpha + g["lambda1"][r] + 4.0 * eps1 ** 2            # [4.9]
        v_next = v - inp.dt * beta * sg                                          # [4.6]
        step = inp.dt * g["omega1"][r] * np.sqrt(0.5 * g["gamma1"][r])
        rises = np.abs(s) > g["mu"][r]
        alpha_next = np.where(rises, alpha + step,
                              np.maximum(alpha - g["fall"][r] * step, g["alpha_min"][r]))
        st["v"][r] = np.where(_held(-sg * v >= 0.0, inp.limited), v, v_next)
        st["alpha"][r] = np.where(_held(rises, inp.limited), alpha, alpha_next)
        return f


class GstaAwLaw(ControlLaw):
    """Generalized super-twisting [4.11] with conditional integration of ``z``.

    ``f = -k1 phi1(s) + z``, ``z_dot = -k2 phi2(s)``; ``z`` held while limited where its
    update grows it.
    """

    name = "gsta_aw"
    state_names = ("z",)
    gain_ranges = {"k1": "[0, inf)", "k2": "[0, inf)", "beta": "[0, inf)"}
    default_gains = {
        "head": {"k1": 7.0, "k2": 0.06, "beta": 15.0},
        "joints": {"k1": 0.5, "k2": 2.0, "beta": 15.0},
        "sigma": {"k1": 5.0, "k2": 0.2, "beta": 20.0},
    }

    def force(self, inp: LawInputs) -> np.ndarray:  # noqa: D102
        g, r, st = self.gains, inp.rows, self.state
        phi1, phi2 = gsta_phi(inp.e + inp.e_dot, g["beta"][r])                   # [4.11]
        z = st["z"][r]
        f = -g["k1"][r] * phi1 + z
        z_next = z - inp.dt * g["k2"][r] * phi2
        st["z"][r] = np.where(_held(-phi2 * z >= 0.0, inp.limited), z, z_next)
        return f
