"""The simulator side of the lockstep loop: step gating, timeout policy, divergence.

:class:`LockstepPlant` is pure and stamp-driven. The state of step k (stamp ``k h``) waits
for the command stamped k: :meth:`LockstepPlant.command` takes it (a command for any other
stamp is refused with the reason), integrates to k + 1 and says whether the run goes on.
When no valid command came in time (the node measures the wall time),
:meth:`LockstepPlant.timeout` applies the policy: ``hold`` the last valid command, or
``zero``. A run ends after its steps, or when the state diverges (:func:`diverged`). The
simulator node and the in-process runner both drive this object.
"""

from __future__ import annotations

import functools

import numpy as np

from eely_model.layout import StateLayout
from eely_model.linalg import all_within
from eely_sim_node.plant import Plant, PlantSample

SANE_LIMITS = {"position_m": 1e3, "velocity": 50.0, "joint_rate_rad_s": 50.0}
"""A state beyond these is a divergence: |t_b| [m], |nu_b| [m/s, rad/s], |q_dot| [rad/s]."""

FOREIGN_STOP_EXIT = 4
"""Exit status of a simulator that stopped the run for a foreign publisher."""
DIVERGED_EXIT = 5
"""Exit status of a simulator whose run diverged (it ends at once, its last state sane)."""
TIMEOUT_POLICIES = ("hold", "zero")
"""What a step without a valid command applies: the last valid command, or none."""


def diverged(x: np.ndarray, lay: StateLayout, limits: np.ndarray | None = None) -> str | None:
    """Why a state counts as diverged (None if it is sane).

    ``limits``: :func:`sane_limits` of ``lay`` if already at hand.
    """
    limits = sane_limits(lay) if limits is None else limits
    if all_within(np.ascontiguousarray(x, dtype=float), limits):  # fast path; False for NaN
        return None
    if not np.all(np.isfinite(x)):
        return "non-finite state"
    if np.max(np.abs(x[lay.t_b])) > SANE_LIMITS["position_m"]:
        return f"base position beyond {SANE_LIMITS['position_m']:g} m"
    if np.max(np.abs(x[lay.nu_b])) > SANE_LIMITS["velocity"]:
        return f"base velocity beyond {SANE_LIMITS['velocity']:g}"
    if np.max(np.abs(x[lay.q_dot])) > SANE_LIMITS["joint_rate_rad_s"]:
        return f"joint rate beyond {SANE_LIMITS['joint_rate_rad_s']:g} rad/s"
    return None  # pragma: no cover - the fast path and these checks agree


@functools.lru_cache(maxsize=4)
def sane_limits(lay: StateLayout) -> np.ndarray:
    """Per-entry bounds (n_x,) of a sane state (:data:`SANE_LIMITS`; inf elsewhere)."""
    lim = np.full(lay.n_x, np.inf)
    lim[lay.t_b] = SANE_LIMITS["position_m"]
    lim[lay.nu_b] = SANE_LIMITS["velocity"]
    lim[lay.q_dot] = SANE_LIMITS["joint_rate_rad_s"]
    lim.flags.writeable = False
    return lim


class LockstepPlant:
    """A plant stepped by stamped commands (module docstring).

    Parameters
    ----------
    plant : the plant (its step count is the loop's position).
    steps : steps to run.
    policy : ``hold`` or ``zero`` (:data:`TIMEOUT_POLICIES`).

    Attributes
    ----------
    applied : (n_u,) the command applied over the last step (zero before the first).
    last_valid : (n_u,) the last valid command received.
    timeouts : steps taken without a valid command.
    finished : the run is over (``reason`` says why if it diverged).
    """

    def __init__(self, plant: Plant, steps: int, policy: str = "hold") -> None:
        if policy not in TIMEOUT_POLICIES:
            raise ValueError(f"timeout_policy: must be one of {', '.join(TIMEOUT_POLICIES)}, "
                             f"got {policy!r}")
        if steps < 1:
            raise ValueError(f"steps: must be at least 1, got {steps}")
        self.plant = plant
        self.steps = int(steps)
        self.policy = policy
        n_u = plant.model.n_inputs
        self.applied = np.zeros(n_u)
        self.last_valid = np.zeros(n_u)
        self.timeouts = 0
        self.finished = False
        self.reason = ""
        self._status_sent: tuple[int, int, int] | None = None
        self._layout = plant.model.layout
        self._limits = sane_limits(self._layout)
        plant.bounds = self._limits           # the step checks its state against them

    @property
    def awaited_ns(self) -> int:
        """Stamp [ns] of the state whose command is awaited."""
        return self.plant.stamp_ns

    def sample(self) -> PlantSample:
        """The state to publish (step k)."""
        return self.plant.sample()

    def refusal(self, stamp_ns: int) -> str | None:
        """Why a command stamped ``stamp_ns`` cannot be applied now (None: it can)."""
        if self.finished:
            return "the run is over"
        if stamp_ns != self.awaited_ns:
            return (f"header.stamp: {stamp_ns} ns does not answer the awaited state stamp "
                    f"{self.awaited_ns} ns")
        return None

    def command(self, stamp_ns: int, u: np.ndarray) -> bool:
        """Apply the valid command ``u`` stamped ``stamp_ns``; whether the run goes on.

        Raises ``ValueError`` with :meth:`refusal`'s reason for a command that does not
        answer the awaited state.
        """
        why = self.refusal(stamp_ns)
        if why is not None:
            raise ValueError(why)
        self.last_valid = u
        return self._advance(u)

    def timeout(self) -> bool:
        """No valid command in time: apply the policy; whether the run goes on."""
        self.timeouts += 1
        return self._advance(self.last_valid if self.policy == "hold"
                             else np.zeros_like(self.last_valid))

    def commanded(self, u: np.ndarray) -> None:
        """After valid commands applied without :meth:`command`; ``u`` the last.

        The plant was stepped by its record (:meth:`Plant.record
        <eely_sim_node.plant.Plant.record>`), every step within the sane limits; the loop
        is left as :meth:`command` leaves it.
        """
        self.applied = self.last_valid = u
        self.finished = self.plant.k >= self.steps

    def _advance(self, u: np.ndarray) -> bool:
        plant = self.plant
        plant.advance(u)
        self.applied = u
        why = (None if plant.within and plant.bounds is self._limits    # checked in the step
               else diverged(plant.x, self._layout, self._limits))
        if why is not None:
            self.reason = f"{why} at t = {plant.k * plant.h:.3f} s"
        self.finished = why is not None or plant.k >= self.steps
        return not self.finished

    def status_due(self, rejected: int, final: bool = False, foreign_publishers: int = 0
                   ) -> tuple[int, int, int] | None:
        """``(command_timeouts, rejected_commands, foreign_publishers)`` if changed since sent.

        The status goes out at the first step, whenever a count changes and, with
        ``final``, at the end.
        """
        counts = (self.timeouts, int(rejected), int(foreign_publishers))
        if final or counts != self._status_sent:
            self._status_sent = counts
            return counts
        return None
