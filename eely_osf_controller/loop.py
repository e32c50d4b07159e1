"""The controller side of the lockstep loop: pure, stamp-driven objects.

Both run paths drive these: the in-process runner calls them in order every step, the
supervisor and controller nodes call them from their message callbacks. Nodes only decode,
call and publish.

- :class:`SupervisorLoop`: the supervisor's step from a joint state alone (sigma depends
  on q only and ``J_sigma = [0, d sigma/dq]`` [5.14]); its filter starts at the first
  measured sigma.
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
from eely_osf_controller.supervisor import (
    MODE_ACTIVE,
    SetBasedSupervisor,
    SupervisorOutput,
    index_rate,
)
from eely_osf_controller.tasks import TaskSpec
from eely_reference.filter import FilterOutput

SWEEP_EVERY = 64
"""In lockstep, inputs of stamps already past are swept every this many steps."""


def active_mask(specs: Sequence[TaskSpec], mode: int | None) -> list[bool] | None:
    """Per task, whether it is in the hierarchy (None: every task, no set-based task).

    The set-based task takes part in mode 2 (:data:`MODE_ACTIVE`) only.
    """
    if mode is None:
        return None
    return [mode == MODE_ACTIVE if s.set_based else True for s in specs]


class SupervisorLoop:
    """The set-based supervisor driven by joint states (module docstring).

    Parameters
    ----------
    supervisor : the supervisor (bounds, filter).
    model : the controller's model, for sigma and its gradient.
    """

    def __init__(self, supervisor: SetBasedSupervisor, model: EelyModel) -> None:
        self.supervisor = supervisor
        self.model = model
        self.first = True

    def reset(self) -> None:
        """Back to the start: the next joint state restarts the filter."""
        self.supervisor.reset()
        self.first = True

    def step(self, q: np.ndarray, q_dot: np.ndarray,
             index: tuple[float, np.ndarray] | None = None) -> SupervisorOutput:
        """Mode and filtered sigma reference for the joint state ``(q, q_dot)``.

        ``index``: ``(sigma, d sigma/dq)`` at ``q`` if already computed (the runner takes
        them from the controller's evaluation, equal bit for bit to
        ``EelyModel.index_and_gradient``, which is used otherwise).
        """
        sigma, grad = self.model.index_and_gradient(q) if index is None else index
        if self.first:                     # the filter starts at the first measured sigma
            self.supervisor.reset(sigma)
            self.first = False
        return self.supervisor.step(sigma, index_rate(grad, q_dot))

    def stepped(self, free: bool) -> None:
        """After switched steps made outside :meth:`step` (a block of steps).

        ``free``: the last one's decision.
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
    references : task kind -> filtered reference.
    mode : the supervisor's mode (None without a set-based task).
    activation : the set-based task's activation A in [0, 1] (None without one).
    """

    stamp_ns: int
    x: np.ndarray
    evaluation: ModelEvaluation
    references: dict[str, FilterOutput]
    mode: int | None
    activation: float | None = None


class InputSync:
    """Pairs the controller's inputs by stamp (module docstring).

    Parameters
    ----------
    reference_kinds : the kinds whose reference comes from the reference generator.
    supervised : whether a supervisor decision (mode and sigma reference) is needed.
    lockstep : every input of a stamp is awaited (simulation); else the latest is used.
    """

    def __init__(self, reference_kinds: Sequence[str], supervised: bool,
                 lockstep: bool = True) -> None:
        self.lockstep = lockstep
        self.supervised = supervised
        self.states: dict[int, tuple[np.ndarray, ModelEvaluation]] = {}
        self.refs: dict[str, dict[int, FilterOutput]] = {k: {} for k in reference_kinds}
        if supervised:
            self.refs["sigma"] = {}
        self.modes: dict[int, tuple[int, float]] = {}
        self.last_ns: int | None = None
        """Stamp of the last inputs handed out."""
        self._taken = 0

    def add_state(self, stamp_ns: int, x: np.ndarray, evaluation: ModelEvaluation) -> None:
        """A validated state and the controller model's evaluation at it."""
        self.states[stamp_ns] = (x, evaluation)

    def add_reference(self, kind: str, stamp_ns: int, ref: FilterOutput) -> None:
        """The reference of one task for a stamp."""
        self.refs[kind][stamp_ns] = ref

    def add_supervisor(self, stamp_ns: int, mode: int, ref: FilterOutput,
                       activation: float | None = None) -> None:
        """The supervisor's mode, sigma reference and activation (default: the switch's)."""
        self.modes[stamp_ns] = (mode, float(mode == MODE_ACTIVE) if activation is None
                                else float(activation))
        self.refs["sigma"][stamp_ns] = ref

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
