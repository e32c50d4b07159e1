"""The controller side of the lockstep loop: pure, stamp-driven objects.

Both run paths drive these: the in-process runner calls them in order every step, the
supervisor and controller nodes call them from their message callbacks. Nodes only decode,
call and publish.

- :class:`SupervisorLoop`: the set-based supervisor's step of every set-based task from a
  state (the actuation index's sigma depends on q only and ``J_sigma = [0, d sigma/dq]``
  [5.14]; a plugin task measures itself); each filter starts at the first measured value.
- :func:`active_mask`: which tasks take part given the supervisor's mode.
- :class:`InputSync`: pairs the controller's inputs (state, references, supervisor
  decision) by stamp; in lockstep it hands out a stamp once every input of that stamp is
  there, on wall time (a real driver) it answers each state with the latest of the rest.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from eely_model import EelyModel, ModelEvaluation
from eely_model.scenario import Scenario
from eely_osf_controller.errors import GainsError
from eely_osf_controller.supervisor import (
    MODE_ACTIVE,
    SetBasedSupervisor,
    SupervisorOutput,
    index_rate,
)
from eely_osf_controller.tasks import TaskKind, TaskSpec
from eely_reference.filter import FilterOutput

SWEEP_EVERY = 64
"""In lockstep, inputs of stamps already past are swept every this many steps."""


def active_mask(specs: Sequence[TaskSpec], modes: Sequence[int] | int | None
                ) -> list[bool] | None:
    """Per task, whether it is in the hierarchy (None: every task, no set-based task).

    ``modes``: the supervisor's mode of each set-based task, in priority order (one int:
    the one set-based task's); a set-based task takes part in mode 2
    (:data:`MODE_ACTIVE`) only.
    """
    if modes is None:
        return None
    left = iter([modes] if isinstance(modes, int) else modes)
    return [next(left) == MODE_ACTIVE if s.set_based else True for s in specs]


class SetBasedTask(NamedTuple):
    """One set-based task of a supervisor loop.

    Attributes
    ----------
    name : its component's name (``sigma``, a plugin's ``q3_limit``): the key of its
        reference in the controller's references.
    kind : the task kind's object, which measures the task's value and rate
        (:meth:`~eely_osf_controller.tasks.TaskKind.measure`); None for the actuation
        index, measured by the loop's model.
    supervisor : its supervisor (bounds, filter, mode).
    """

    name: str
    kind: TaskKind | None
    supervisor: SetBasedSupervisor


class SupervisorLoop:
    """The set-based supervisor of every set-based task, driven by states (module doc).

    Parameters
    ----------
    supervisor : the actuation index's supervisor (the study's one set-based task), or
        every set-based task in priority order (:class:`SetBasedTask`).
    model : the controller's model, for sigma and its gradient.
    """

    def __init__(self, supervisor: SetBasedSupervisor | Sequence[SetBasedTask],
                 model: EelyModel) -> None:
        if isinstance(supervisor, SetBasedSupervisor):
            supervisor = [SetBasedTask("sigma", None, supervisor)]
        self.tasks = tuple(supervisor)
        if not self.tasks:
            raise GainsError("tasks", "a supervisor loop needs a set-based task")
        self.model = model
        self.first = True

    @classmethod
    def from_scenario(cls, scenario: Scenario, model: EelyModel,
                      sigma0: float = 0.0) -> SupervisorLoop:
        """The supervisor of every set-based task of a scenario.

        ``sigma0``: the initial measured sigma (every filter restarts at the first measured
        value anyway). Raises ``GainsError`` naming ``tasks`` if the scenario has none.
        """
        n_q = model.n_joints
        tasks = []
        for t in scenario.set_based_tasks:
            if t.kind == "sigma":
                tasks.append(SetBasedTask("sigma", None,
                                          SetBasedSupervisor.from_scenario(scenario, sigma0)))
                continue
            spec = TaskSpec(t.kind, True, t.options)
            kind = spec.task(n_q, f"tasks[{scenario.tasks.index(t)}]")
            ref = scenario.reference
            omega = float(ref.omega(kind.channel, n_q)[0])
            tasks.append(SetBasedTask(kind.components[0], kind, SetBasedSupervisor(
                t.lower + t.margin, 0.0, scenario.step, omega, ref.lam, ref.delta,
                t.upper - t.margin)))
        if not tasks:
            raise GainsError("tasks", f"scenario {scenario.id} has no set-based task, so it "
                             "needs no supervisor")
        return cls(tasks, model)

    @property
    def supervisor(self) -> SetBasedSupervisor:
        """The first set-based task's supervisor (the actuation index's in the study)."""
        return self.tasks[0].supervisor

    @property
    def names(self) -> tuple[str, ...]:
        """The set-based tasks' names, in priority order."""
        return tuple(t.name for t in self.tasks)

    def reset(self) -> None:
        """Back to the start: the next state restarts every filter."""
        for t in self.tasks:
            t.supervisor.reset()
        self.first = True

    def step(self, x: np.ndarray, evaluation: ModelEvaluation | None = None
             ) -> tuple[SupervisorOutput, ...]:
        """Each set-based task's mode and filtered reference at the state ``x`` (n_x,).

        ``evaluation``: the controller model's at ``x`` if already computed (the runner's:
        its sigma and gradient are ``EelyModel.index_and_gradient``'s bit for bit, which is
        used otherwise; sigma depends on q alone and ``J_sigma = [0, d sigma/dq]`` [5.14]).
        On the first step every filter starts at the measured value.
        """
        lay = self.model.layout
        if evaluation is None and any(t.kind is not None and not t.kind.measured_from_state
                                      for t in self.tasks):
            evaluation = self.model.evaluate(x, rates=True)
        out = []
        for t in self.tasks:
            if t.kind is None:
                sigma, grad = (self.model.index_and_gradient(x[lay.q]) if evaluation is None
                               else (evaluation.sigma, evaluation.J_sigma[6:]))
                value, rate = sigma, index_rate(grad, x[lay.q_dot])
            else:
                value, rate = t.kind.measure(x, evaluation)
            if self.first:                 # the filter starts at the first measured value
                t.supervisor.reset(value)
            out.append(t.supervisor.step(value, rate))
        self.first = False
        return tuple(out)

    def stepped(self, free: bool) -> None:
        """After switched steps made outside :meth:`step` (a block of steps).

        ``free``: the last one's decision (one set-based task).
        """
        self.first = False
        self.supervisor.stepped(free)


class ControlInputs(NamedTuple):
    """Everything one control step needs, for one stamp.

    Attributes
    ----------
    stamp_ns : the state's stamp [ns].
    x : (n_x,) state.
    evaluation : the controller model's evaluation at x.
    references : channel or set-based task -> filtered reference.
    mode : the supervisor's mode of each set-based task (None without one).
    activation : the first set-based task's activation A in [0, 1] (None without one).
    """

    stamp_ns: int
    x: np.ndarray
    evaluation: ModelEvaluation
    references: dict[str, FilterOutput]
    mode: tuple[int, ...] | None
    activation: float | None = None


class InputSync:
    """Pairs the controller's inputs by stamp (module docstring).

    Parameters
    ----------
    reference_kinds : the kinds whose reference comes from the reference generator.
    supervised : whether a supervisor decision (mode and sigma reference) is needed.
    lockstep : every input of a stamp is awaited (simulation); else the latest is used.
    """

    def __init__(self, reference_kinds: Sequence[str], set_based: Sequence[str] = (),
                 lockstep: bool = True) -> None:
        self.lockstep = lockstep
        self.set_based = tuple(set_based)
        self.supervised = bool(self.set_based)
        self.states: dict[int, tuple[np.ndarray, ModelEvaluation]] = {}
        self.refs: dict[str, dict[int, FilterOutput]] = {k: {} for k in reference_kinds}
        for name in self.set_based:
            self.refs[name] = {}
        self.modes: dict[int, tuple[tuple[int, ...], float]] = {}
        self.last_ns: int | None = None
        """Stamp of the last inputs handed out."""
        self._taken = 0

    def add_state(self, stamp_ns: int, x: np.ndarray, evaluation: ModelEvaluation) -> None:
        """A validated state and the controller model's evaluation at it."""
        self.states[stamp_ns] = (x, evaluation)

    def add_reference(self, kind: str, stamp_ns: int, ref: FilterOutput) -> None:
        """The reference of one task for a stamp."""
        self.refs[kind][stamp_ns] = ref

    def add_supervisor(self, stamp_ns: int, modes: Sequence[int],
                       references: Sequence[FilterOutput],
                       activation: float | None = None) -> None:
        """The supervisor's decision for a stamp: each set-based task's mode and reference.

        In the order of ``set_based``; ``activation``: the first one's (the smooth
        activation's; default: the switch's).
        """
        modes = tuple(modes)
        self.modes[stamp_ns] = (modes, float(modes[0] == MODE_ACTIVE) if activation is None
                                else float(activation))
        for name, ref in zip(self.set_based, references, strict=True):
            self.refs[name][stamp_ns] = ref

    def take(self, stamp_ns: int) -> ControlInputs | None:
        """The inputs of ``stamp_ns`` if complete (then forgotten), else None.

        Off lockstep, the newest state is answered with the newest of every other input.
        """
        if self.lockstep:
            return self._take_exact(stamp_ns)
        if not self.states:
            return None
        if stamp_ns not in self.states:
            stamp_ns = max(self.states)
        refs = {}
        for kind, table in self.refs.items():
            if not table:
                return None
            refs[kind] = table[stamp_ns] if stamp_ns in table else table[max(table)]
        mode = act = None
        if self.supervised:
            if not self.modes:
                return None
            mode, act = (self.modes[stamp_ns] if stamp_ns in self.modes
                         else self.modes[max(self.modes)])
        x, ev = self.states[stamp_ns]
        self.forget(stamp_ns)
        self.last_ns = stamp_ns
        return ControlInputs(stamp_ns, x, ev, refs, mode, act)

    def _take_exact(self, stamp_ns: int) -> ControlInputs | None:
        """Lockstep: every input of exactly ``stamp_ns`` (the hot path: no sweep)."""
        if stamp_ns not in self.states or (self.supervised and stamp_ns not in self.modes):
            return None
        for table in self.refs.values():
            if stamp_ns not in table:
                return None
        x, ev = self.states.pop(stamp_ns)
        refs = {kind: table.pop(stamp_ns) for kind, table in self.refs.items()}
        mode, act = self.modes.pop(stamp_ns) if self.supervised else (None, None)
        self._taken += 1
        if self._taken % SWEEP_EVERY == 0:
            self.forget(stamp_ns)                 # inputs of stamps that never completed
        self.last_ns = stamp_ns
        return ControlInputs(stamp_ns, x, ev, refs, mode, act)

    def forget(self, stamp_ns: int) -> None:
        """Drop inputs up to ``stamp_ns`` (off lockstep the newest of each is kept)."""
        for s in [s for s in self.states if s <= stamp_ns]:
            del self.states[s]
        tables: list[dict[int, Any]] = [self.modes, *self.refs.values()]
        for table in tables:
            keep = None if self.lockstep or not table else max(table)
            for s in [s for s in table if s <= stamp_ns and s != keep]:
                del table[s]
