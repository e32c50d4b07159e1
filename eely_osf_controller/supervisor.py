"""Set-based actuation-index supervisor [5.5], [12.3]-[12.7] (SPEC 6).

The feasible set is ``D = {sigma_min <= sigma <= sigma_max}`` (``sigma_max = inf`` by
default). The task may stay inactive (mode 1) while ``(sigma, sigma_dot)`` lies in the
extended tangent cone ``T_{R,D}`` [5.30]; outside it the actuation-index task is inserted
at the top of the hierarchy (mode 2). Mode 1: the set-point is the measured sigma and
``tau = tau_e``; mode 2: the set-point is the violated bound and
``tau = tau_sigma + N_sigma tau_e``. The set-point passes through the reference filter in
both modes, so that the reference is continuous at a switch.

Smooth activation (SPEC 13, iCAT of Simetti and Casalino 2016): instead of the switch the
task has an activation ``A`` in [0, 1], 1 at or below sigma_min, 0 at or above
``sigma_min + Delta`` and ``1/2 (1 + cos(pi (sigma - sigma_min) / Delta))`` between
(mirrored below sigma_max), optionally times a bell in sigma_dot that lets go while sigma
rises (1 for ``sigma_dot <= 0``, 0 for ``sigma_dot >= rho``). The controller blends the
task's torque and projector with A (``tau = A tau_sigma + (I - A J^T J_bar^T) tau_e``), so
the commanded torque is continuous. While A > 0 (mode 2) the set-point is the band's inner
edge ``sigma_min + Delta``; at A = 0 (mode 1) it is the measured sigma.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from eely_model.jit import kernel
from eely_model.linalg import dot
from eely_model.scenario import ACTIVATIONS, Scenario
from eely_osf_controller.errors import GainsError
from eely_reference.filter import FilterOutput, ThirdOrderFilter, filter_output_and_step

MODE_FREE = 1
MODE_ACTIVE = 2


def cosine_bell(x: float, width: float) -> float:
    """1 for ``x <= 0``, 0 for ``x >= width``, ``1/2 (1 + cos(pi x / width))`` between (C^1)."""
    if x <= 0.0:
        return 1.0
    if x >= width:
        return 0.0
    return 0.5 * (1.0 + math.cos(math.pi * x / width))


def smooth_activation(value: float, rate: float, lower: float, upper: float, band: float,
                      release_rate: float = 0.0) -> float:
    """A in [0, 1] of the set ``[lower, upper]`` over bands of width ``band`` (SPEC 13).

    ``release_rate`` rho > 0 multiplies each side's activation by a bell in the rate
    pointing back into the set (``sigma_dot`` at the lower bound, ``-sigma_dot`` at the
    upper one), 0 once it reaches rho.
    """
    low = cosine_bell(value - lower, band)
    high = cosine_bell(upper - value, band) if math.isfinite(upper) else 0.0
    if release_rate > 0.0:
        low *= cosine_bell(rate, release_rate)
        high *= cosine_bell(-rate, release_rate)
    return max(low, high)


def index_rate(grad: np.ndarray, q_dot: np.ndarray) -> float:
    """``sigma_dot = J_sigma zeta = (d sigma/dq) q_dot`` [5.14] [1/s].

    ``J_sigma``'s base part is zero, so the rate needs the joint state alone; every run path
    computes it with this one function, so that their decisions agree bit for bit.
    """
    return dot(np.ascontiguousarray(grad, dtype=float), np.ascontiguousarray(q_dot, dtype=float))


@kernel
def in_extended_tangent_cone(value: float, rate: float, lower: float, upper: float) -> bool:
    """Whether ``(value, rate)`` lies in the extended tangent cone of ``[lower, upper]``.

    True inside the set, at or below ``lower`` while ``rate >= 0`` and at or above ``upper``
    while ``rate <= 0``; False otherwise. (The study's Algorithm 2 returns True in the last
    branch, which is wrong for an upper bound [SPEC 6].)
    """
    if lower < value < upper:
        return True
    if value <= lower:
        return rate >= 0.0
    return rate <= 0.0


@kernel
def switch_decision(value: float, rate: float, lower: float, upper: float, hysteresis: float,
                    was_free: bool) -> tuple[bool, float]:
    """``(free, edge)`` of the switch (SPEC 6), with a hysteresis band ``hysteresis`` [-].

    ``hysteresis`` 0 (the study): ``free`` while :func:`in_extended_tangent_cone` holds;
    ``edge`` the bound the set-point goes to when not (``lower`` at or below it, else
    ``upper``). ``hysteresis`` b > 0: a free task becomes active on the same condition, but
    its set-point is ``lower + b`` (``upper - b``), inside the set, and an active task is
    released only once the value is back past ``lower + b / 2`` (``upper - b / 2``); so
    noise on the value and its rate at the bound does not toggle the mode (``was_free``:
    the previous step's decision).
    """
    if hysteresis == 0.0 or was_free:
        free = in_extended_tangent_cone(value, rate, lower, upper)
    else:
        free = lower + 0.5 * hysteresis <= value <= upper - 0.5 * hysteresis
    low_side = value <= lower if hysteresis == 0.0 else value - lower <= upper - value
    return free, (lower + hysteresis if low_side else upper - hysteresis)


class SwitchPlan(NamedTuple):
    """What the switched supervisor's step takes that is fixed (:func:`switched_step`).

    Attributes
    ----------
    lower, upper : the feasible set's bounds (``upper`` may be inf).
    omega : (1,) the reference filter's natural frequency [rad/s].
    lam, delta : its damping constants (SPEC 5). h : the control step [s].
    hysteresis : b [-] of :func:`switch_decision` (0: the study's switch).
    """

    lower: float
    upper: float
    omega: np.ndarray
    lam: float
    delta: float
    h: float
    hysteresis: float


@kernel
def switched_step(plan: SwitchPlan, state: np.ndarray, value: float, rate: float,
                  was_free: bool) -> tuple[bool, float, np.ndarray, np.ndarray]:
    """One step of the switched supervisor: ``(free, setpoint, reference, state after)``.

    The switch (:func:`switch_decision`), then the reference filter's output at ``state``
    (3, 1) and its step toward the set-point (the measured value while free, else the
    violated bound). ``reference`` (3, 1): the filtered value, rate and acceleration.
    ``was_free``: the previous step's decision (read with a hysteresis only).
    """
    free, edge = switch_decision(value, rate, plan.lower, plan.upper, plan.hysteresis,
                                 was_free)                                   # SPEC 6
    setpoint = value if free else edge
    r = np.empty(1)
    r[0] = setpoint
    v, d, a, after = filter_output_and_step(state, r, plan.omega, plan.lam, plan.delta,
                                            plan.h)
    ref = np.empty((3, 1))
    ref[0] = v
    ref[1] = d
    ref[2] = a
    return free, setpoint, ref, after


class SupervisorOutput(NamedTuple):
    """Supervisor decision at one step.

    Attributes
    ----------
    mode : 1 (task inactive) or 2 (task active).
    setpoint : the set-point fed to the filter this step [-].
    reference : the filtered sigma reference (value, rate, accel), each (1,).
    sigma, sigma_dot : the measurements it decided on.
    activation : A in [0, 1] (the switch: 1 in mode 2, 0 in mode 1).
    """

    mode: int
    setpoint: float
    reference: FilterOutput
    sigma: float
    sigma_dot: float
    activation: float


class SetBasedSupervisor:
    """Switches the actuation-index task on the extended tangent cone (SPEC 6).

    Parameters
    ----------
    sigma_min, sigma_max : bounds of the feasible set of the task's coordinate (sigma for
        the actuation index; either may be infinite, not both).
    omega, lam, delta : constants of the sigma reference filter (SPEC 5: 0.75, 1, 1).
    sigma0 : initial measured sigma (the filter starts there, at rest).
    h : control step [s].
    activation : ``switch`` (the study) or ``smooth`` (module docstring).
    band : Delta [-] of the smooth activation.
    release_rate : rho [1/s] of its rate bell (0: none).
    hysteresis : b [-] of the switch (:func:`switch_decision`; 0: the study's); with the
        smooth activation, an active task is released only once sigma is b beyond the
        band (its activation is unchanged: 0 from the band's edge on).
    """

    def __init__(self, sigma_min: float, sigma0: float, h: float, omega: float = 0.75,
                 lam: float = 1.0, delta: float = 1.0, sigma_max: float = math.inf,
                 activation: str = "switch", band: float = 0.05,
                 release_rate: float = 0.0, hysteresis: float = 0.0) -> None:
        if math.isnan(sigma_min) or sigma_min == math.inf:
            raise GainsError("sigma_min", f"must be a number or -inf, got {sigma_min}")
        if not sigma_max > sigma_min or (math.isinf(sigma_min) and math.isinf(sigma_max)):
            raise GainsError("sigma_max", f"must be in (sigma_min, inf] (with one bound "
                             f"finite), got {sigma_max}")
        if activation not in ACTIVATIONS:
            raise GainsError("activation", f"must be one of {', '.join(ACTIVATIONS)}, got "
                             f"{activation!r}")
        if not (math.isfinite(band) and band > 0.0):
            raise GainsError("band", f"must be in (0, inf), got {band}")
        if not (math.isfinite(release_rate) and release_rate >= 0.0):
            raise GainsError("release_rate", f"must be in [0, inf), got {release_rate}")
        if not (math.isfinite(hysteresis) and 0.0 <= hysteresis < sigma_max - sigma_min):
            raise GainsError("hysteresis", f"must be in [0, {sigma_max - sigma_min:g}) (the "
                             f"set's width), got {hysteresis}")
        self.smooth = activation == "smooth"
        self.band = float(band)
        self.hysteresis = float(hysteresis)
        self.release_rate = float(release_rate)
        self.sigma_min = float(sigma_min)
        self.sigma_max = float(sigma_max)
        self.h = float(h)
        self.sigma0 = float(sigma0)
        self.filter = ThirdOrderFilter(np.array([omega]), np.array([sigma0]), lam, delta)
        self.mode = MODE_FREE
        self.plan = SwitchPlan(self.sigma_min, self.sigma_max, self.filter.omega,
                               self.filter.lam, self.filter.delta, self.h, float(hysteresis))
        """The switch's constants (:func:`switched_step`)."""

    @classmethod
    def from_scenario(cls, scenario: Scenario, sigma0: float) -> SetBasedSupervisor:
        """The supervisor of a scenario's set-based task (bounds and filter constants).

        Its bounds are the task's tightened by its ``margin``, its switch the task's
        ``hysteresis`` (:class:`~eely_model.scenario.ScenarioTask`). ``sigma0`` is the
        initial measured sigma. Raises ``GainsError`` naming ``tasks`` if the scenario has
        no set-based task.
        """
        task = scenario.set_based_task
        if task is None:
            raise GainsError("tasks", f"scenario {scenario.id} has no set-based task, so it "
                             "needs no supervisor")
        ref = scenario.reference
        return cls(task.sigma_min + task.margin, sigma0, scenario.step, ref.omega_sigma,
                   ref.lam, ref.delta, task.sigma_max - task.margin, task.activation, task.band,
                   task.release_rate, task.hysteresis)

    def reset(self, sigma0: float | None = None) -> None:
        """Back to mode 1 with the filter at rest at ``sigma0`` (default: the initial one)."""
        if sigma0 is not None:
            self.sigma0 = float(sigma0)
        self.filter.reset(np.array([self.sigma0]))
        self.mode = MODE_FREE

    def step(self, sigma: float, sigma_dot: float) -> SupervisorOutput:
        """Decide the mode at this step, output the reference, advance the filter by h."""
        if self.smooth:
            act = smooth_activation(sigma, sigma_dot, self.sigma_min, self.sigma_max,
                                    self.band, self.release_rate)
            free = act == 0.0
            if free and self.mode == MODE_ACTIVE and self.hysteresis > 0.0:
                b = self.band + self.hysteresis            # released b beyond the band
                free = self.sigma_min + b <= sigma <= self.sigma_max - b
            lower_side = sigma - self.sigma_min <= self.sigma_max - sigma
            edge = (self.sigma_min + self.band if lower_side else self.sigma_max - self.band)
            self.mode = MODE_FREE if free else MODE_ACTIVE
            setpoint = float(sigma) if free else edge
            ref = self.filter.output_and_advance(np.array([setpoint]), self.h)
            return SupervisorOutput(self.mode, setpoint, ref, float(sigma), float(sigma_dot),
                                    act)
        free, setpoint, out, self.filter.state = switched_step(
            self.plan, self.filter.state, float(sigma), float(sigma_dot),
            self.mode == MODE_FREE)
        self.stepped(free)
        return SupervisorOutput(self.mode, setpoint, FilterOutput(out[0], out[1], out[2]),
                                float(sigma), float(sigma_dot), 0.0 if free else 1.0)

    def stepped(self, free: bool) -> None:
        """The mode after a switched step that left the set-based task ``free`` (or not)."""
        self.mode = MODE_FREE if free else MODE_ACTIVE
