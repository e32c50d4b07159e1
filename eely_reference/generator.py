"""The reference generator: set-point schedules through third-order filters (SPEC 5, 7)."""

from __future__ import annotations

from collections.abc import Mapping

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
            if task.kind == "sigma":
                if sigma0 is None:
                    raise ReferenceError("sigma0", "an equality sigma task needs the initial "
                                         "sigma")
                start = np.array([sigma0])
            else:
                start = initial[task.kind]
            schedules[task.kind] = SetpointSchedule(start, task.setpoints,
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

    def step(self, t: float) -> dict[str, FilterOutput]:
        """References at time ``t`` [s]; then advance every filter by ``h`` toward ``r(t)``."""
        out: dict[str, FilterOutput] = {}
        for name, filt in self.filters.items():
            out[name] = filt.output_and_advance(self.schedules[name](t), self.h)
        return out
