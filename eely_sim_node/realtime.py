"""The simulator as the vehicle's driver: steps on the wall clock, never waits (pure).

A real Eely driver samples the vehicle at the control rate on its own clock and applies the
newest command it has; nothing waits for the controller. :class:`RealtimeLoop` does that
with the simulated plant: step k is taken at its instant ``t_0 + k h`` on the wall clock
(late instants are caught up at once, step by step, so that simulated and wall time stay
together), with the command that answers the state of step k - 1 if it has arrived, else
the newest one received (the step *holds*, counted as a command timeout of the ``hold``
policy). States are stamped ``k h`` on the driver's clock (from 0 at the first state), so
the run's stamps are those of a lockstep run.

Per step it records the latency from the state's instant to the arrival of the command
stamped with it, whether the step held, whether an answer came at all, and how late the
driver itself took the step: :data:`~eely_msgs_py.topics.SIM_TIMING_NAMES`, handed out in
step order once :data:`~eely_msgs_py.topics.TIMING_WINDOW_STEPS` later steps have been taken
(an answer later than that counts as none), the rest at the end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eely_msgs_py.topics import TIMING_WINDOW_STEPS
from eely_sim_node.lockstep import LockstepPlant


@dataclass(frozen=True)
class StepTiming:
    """What the driver recorded of one step (``/eely/sim/timing``).

    Attributes
    ----------
    stamp_ns : stamp of the step's state [ns] (``k h``).
    latency_s : from the state's instant to the arrival of its answer [s] (0 if none).
    held : the step after it applied an older command (the answer was not there).
    answered : an answer arrived (within the window).
    tick_delay_s : how late the driver took the step after its instant [s].
    """

    stamp_ns: int
    latency_s: float
    held: bool
    answered: bool
    tick_delay_s: float


class RealtimeLoop:
    """A lockstep plant driven by the wall clock (module docstring).

    Parameters
    ----------
    loop : the plant's lockstep loop (its ``hold`` policy applies the newest command).
    window : steps an answer may take before its step is recorded as unanswered.
    """

    def __init__(self, loop: LockstepPlant, window: int = TIMING_WINDOW_STEPS) -> None:
        if window < 1:
            raise ValueError(f"window: must be at least 1 step, got {window}")
        self.loop = loop
        loop.policy = "hold"
        self.h_ns = loop.plant.h_ns
        self.window = int(window)
        self.origin_ns: int | None = None
        """Wall time [ns] of the first state's instant (None before the start)."""
        self.newest_ns = -1
        """Stamp of the newest command received [ns] (-1: none yet)."""
        self._arrived: dict[int, int] = {}          # stamp -> wall arrival [ns]
        self._taken: dict[int, tuple[bool, int]] = {}   # stamp -> (held, tick delay [ns])
        self._next_out = 0                          # the next stamp to hand out

    def start(self, wall_ns: int) -> None:
        """The first state (stamp 0) is sampled now (``wall_ns``, monotonic [ns])."""
        self.origin_ns = int(wall_ns)

    def instant_ns(self, stamp_ns: int) -> int:
        """Wall instant [ns] of the state stamped ``stamp_ns``."""
        if self.origin_ns is None:
            raise ValueError("the driver has not started")
        return self.origin_ns + stamp_ns

    def refusal(self, stamp_ns: int) -> str | None:
        """Why a command stamped ``stamp_ns`` answers no state sent (None: it answers one)."""
        if self.loop.finished:
            return "the run is over"
        sent = self.loop.awaited_ns
        if stamp_ns < 0 or stamp_ns > sent or stamp_ns % self.h_ns:
            return (f"header.stamp: {stamp_ns} ns answers no state sent (stamps 0 to {sent} "
                    f"ns in steps of {self.h_ns} ns)")
        return None

    def command(self, stamp_ns: int, u: np.ndarray, wall_ns: int) -> None:
        """A valid command answering the state ``stamp_ns`` arrived at ``wall_ns``.

        Its arrival is recorded (the first answer of a stamp counts); the newest command by
        stamp is what a step without its own answer applies. Raises ``ValueError`` with
        :meth:`refusal`'s reason for a stamp of no state sent.
        """
        why = self.refusal(stamp_ns)
        if why is not None:
            raise ValueError(why)
        if stamp_ns >= self._next_out:
            self._arrived.setdefault(stamp_ns, int(wall_ns))
        if stamp_ns > self.newest_ns:
            self.newest_ns = stamp_ns
            self.loop.last_valid = u

    def due(self, wall_ns: int) -> bool:
        """Whether the next step's instant has come."""
        return (self.origin_ns is not None and not self.loop.finished
                and wall_ns >= self.instant_ns(self.loop.awaited_ns + self.h_ns))

    def step(self, wall_ns: int) -> bool:
        """Take the next step now (``wall_ns``); whether the run goes on.

        With the answer of the current state if it has arrived, else the newest command
        (the step holds).
        """
        stamp = self.loop.awaited_ns
        delay = int(wall_ns) - self.instant_ns(stamp + self.h_ns)
        if self.newest_ns == stamp:
            self._taken[stamp] = (False, delay)
            return self.loop.command(stamp, self.loop.last_valid)
        self._taken[stamp] = (True, delay)
        return self.loop.timeout()

    def timings(self, final: bool = False) -> list[StepTiming]:
        """The steps' records due, in step order (``final``: every step taken)."""
        out = []
        upto = self.loop.awaited_ns - (0 if final else self.window * self.h_ns)
        while self._next_out < upto and self._next_out in self._taken:
            s = self._next_out
            held, delay = self._taken.pop(s)
            at = self._arrived.pop(s, None)
            lat = (at - self.instant_ns(s)) / 1e9 if at is not None else 0.0
            out.append(StepTiming(s, lat, held, at is not None, delay / 1e9))
            self._next_out = s + self.h_ns
        return out
