"""The reference generator: set-point schedules through third-order filters (SPEC 5, 7)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from eely_model.scenario import ReferenceParameters, Scenario
from eely_reference.errors import ReferenceError
from eely_reference.filter import FilterOutput, ThirdOrderFilter
from eely_reference.schedule import SetpointSchedule

CHANNEL_SIZES = {"head": 6, "joints": 8, "sigma": 1}
"""Reference channels: head ``[x y z roll pitch yaw]`` [m, rad], joints [rad], sigma [-]."""


class ReferenceGenerator:
    """Set-point schedules filtered per channel; one call per control step.

    Parameters
    ----------
    schedules : channel name -> :class:`SetpointSchedule` (its ``initial`` is the
        coordinate's initial value, where the filter starts at rest).
    params : filter constants.
    h : step [s] over which :meth:`step` advances the filters.
    """

    def __init__(self, schedules: Mapping[str, SetpointSchedule], params: ReferenceParameters,
                 h: float) -> None:
        if not (np.isfinite(h) and h > 0.0):
            raise ReferenceError("step", f"must be in (0, inf) s, got {h}")
        self.h = float(h)
        self.params = params
        self.schedules = dict(schedules)
        self.filters: dict[str, ThirdOrderFilter] = {}
        for name, sched in self.schedules.items():
            omega = params.omega(name, sched.size)
            if sched.size != omega.size:
                raise ReferenceError(f"{name}.setpoints",
                                     f"expected {omega.size} values, got {sched.size}")
            self.filters[name] = ThirdOrderFilter(omega, sched.initial, params.lam,
                                                  params.delta)

    @classmethod
    def from_scenario(cls, scenario: Scenario, sigma0: float | None = None
                      ) -> ReferenceGenerator:
        """The generator of every scheduled task of a scenario (set-based ones excluded).

        Before its first switch a task holds its initial value: the head pose and joint
        angles of the scenario's start, and ``sigma0`` (the initial measured sigma, needed
        only for an equality sigma task).
        """
        initial = {"head": np.concatenate([scenario.head_position, scenario.head_rpy]),
                   "joints": np.array(scenario.q0)}
        schedules = {}
        for task in scenario.tasks:
            if task.set_based:
                continue
            if task.channel == "sigma":
                if sigma0 is None:
                    raise ReferenceError("sigma0", "an equality sigma task needs the initial "
                                         "sigma")
                start = np.array([sigma0])
            else:
                start = initial[task.channel]
            schedules[task.channel] = SetpointSchedule(start, task.setpoints,
                                                       f"tasks[{task.kind}].setpoints")
        return cls(schedules, scenario.reference, scenario.step)

    @property
    def channels(self) -> tuple[str, ...]:
        """Names of the channels this generator produces."""
        return tuple(self.filters)

    def reset(self) -> None:
        """Every filter back to its schedule's initial value, at rest."""
        for name, filt in self.filters.items():
            filt.reset(self.schedules[name].initial)

    def run(self, times: Sequence[float]
            ) -> tuple[list[dict[str, FilterOutput]], dict[str, np.ndarray]]:
        """:meth:`step` at each of ``times`` in turn, in one kernel call per channel.

        Returns the references of each time, bit for bit those of as many calls of
        :meth:`step`, and per channel the filter states (N + 1, 3, n) before each step, then
        after the last (:meth:`restore` goes back to any of them). The references' arrays
        are views of one block per channel: read them, do not write them.
        """
        outputs, states = self.run_arrays(times)
        ts_size = int(np.size(times))
        names = list(outputs)
        make = FilterOutput._make                                # rows as views
        columns = [map(make, zip(out[:, 0], out[:, 1], out[:, 2], strict=True))
                   for out in outputs.values()]
        if not columns:                                          # no scheduled task
            return [{} for _ in range(ts_size)], states
        if len(names) == 1:                                      # one dict per time, cheaply
            name = names[0]
            return [{name: ref} for ref in columns[0]], states
        return [dict(zip(names, row, strict=True)) for row in zip(*columns, strict=True)], states

    def run_arrays(self, times: Sequence[float]
                   ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """:meth:`run` as arrays: per channel outputs (N, 3, n) and states (N + 1, 3, n).

        ``outputs[name][k]`` is the ``(value, rate, accel)`` of the k-th time, bit for bit
        :meth:`run`'s references (one kernel call per channel, no object per time).
        """
        ts = np.array(times, dtype=float).reshape(-1)
        outputs: dict[str, np.ndarray] = {}
        states: dict[str, np.ndarray] = {}
        for name, filt in self.filters.items():
            outputs[name], states[name] = filt.run(self.schedules[name].at(ts), self.h)
        return outputs, states

    def restore(self, states: Mapping[str, np.ndarray]) -> None:
        """Set every channel's filter state (3, n), e.g. one of :meth:`run`'s states."""
        for name, filt in self.filters.items():
            state = np.array(states[name], dtype=float)
            if state.shape != (3, filt.size) or not np.all(np.isfinite(state)):
                raise ReferenceError(f"states[{name}]", f"expected (3, {filt.size}) finite "
                                     f"values, got shape {state.shape}")
            filt.state = state

    def step(self, t: float) -> dict[str, FilterOutput]:
        """References at time ``t`` [s]; then advance every filter by ``h`` toward ``r(t)``."""
        out: dict[str, FilterOutput] = {}
        for name, filt in self.filters.items():
            out[name] = filt.output_and_advance(self.schedules[name](t), self.h)
        return out
