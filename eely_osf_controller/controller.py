"""The operational-space task-priority controller (SPEC 2-4): one call per control step.

``OSFController.step`` takes the measured state, the filtered references and which tasks
are active, and returns the actuator command ``u`` (7 thruster forces [N], then 8 joint
torques [N m]) after allocation. It evaluates its own model (a separate instance from the
plant's, so that parameter errors can be injected) once per step, or reuses an evaluation
given to it. The law is any installed one and the tasks any installed kinds
(:mod:`eely_osf_controller.plugins`).

A step goes one of three ways (:attr:`OSFController.path`), with the same results:

- ``compiled``: a built-in law on built-in task kinds, switched, with the DLS allocation of
  fixed damping: one call of :func:`~eely_osf_controller.step.control_step`;
- ``staged``: another law on built-in task kinds (same conditions): the compiled step's
  first and last stages around the law's own ``force``;
- ``general``: anything else (a plugin task kind, the smooth activation, the adaptive and
  constrained allocations): each task's :meth:`~eely_osf_controller.tasks.TaskKind.terms`,
  the law's ``force`` and the operational-space kernels, in Python. It is also the oracle
  the tests hold the compiled step against.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from eely_model import ConstantCurrent, EelyModel, ModelEvaluation, load_model
from eely_model.scenario import AllocationOptions, Scenario, seconds
from eely_osf_controller import plugins
from eely_osf_controller.allocation import (
    STATUS_EXCEEDS,
    STATUS_FALLBACK,
    STATUS_INSIDE,
    STATUS_SCALED,
    AllocationResult,
    Allocator,
    consistent_force_map,
)
from eely_osf_controller.errors import ControllerError
from eely_osf_controller.gains import Gains
from eely_osf_controller.laws import ControlLaw, GstaLaw, LawInputs, PidLaw, StaLaw
from eely_osf_controller.operational_space import (
    blend_set_based,
    compose_torque_parts,
    operational_space,
    sum_parts,
)
from eely_osf_controller.step import (
    ALL,
    GSTA,
    HEAD,
    JOINTS,
    NONE,
    PID,
    SIGMA,
    SOME,
    STA,
    ActivePattern,
    ControlPlan,
    StepReferences,
    control_step,
    staged_terms,
    staged_torque,
)
from eely_osf_controller.tasks import HeadTask, JointsTask, SigmaTask, TaskKind, TaskSpec
from eely_reference.filter import FilterOutput

_EMPTY = np.zeros(0)
_NO_ROWS = np.zeros(0, dtype=np.int64)

BUILT_IN_KINDS: dict[type[TaskKind], int] = {HeadTask: HEAD, JointsTask: JOINTS,
                                             SigmaTask: SIGMA}
"""The task kinds the compiled step knows, by exact class, and their codes."""
BUILT_IN_LAWS: dict[type[ControlLaw], tuple[int, tuple[str, ...]]] = {
    PidLaw: (PID, ("kp", "kd", "ki")),
    StaLaw: (STA, ("alpha_m", "eps1", "omega1", "lambda1", "gamma1")),
    GstaLaw: (GSTA, ("k1", "k2", "beta")),
}
"""The laws the compiled step knows, by exact class: code and the gains' row order."""
LIMITED_STATUSES = frozenset({STATUS_EXCEEDS, STATUS_SCALED, STATUS_FALLBACK})
"""The allocation statuses of a command not delivered whole (:attr:`OSFController.limited`)."""
PATHS = ("compiled", "staged", "general")
"""The ways a step can go (module docstring)."""


class ControlOutput(NamedTuple):
    """One control step's result.

    Attributes
    ----------
    u : (n_u,) thruster forces [N] then joint torques [N m].
    tau : (n_z,) generalized force requested before allocation.
    e, e_dot : (m_all,) errors and rates of every task component (active or not), in the
        order of :attr:`OSFController.components` (m, rad-vector part, rad, unitless).
    active : (k,) which tasks took part in the hierarchy.
    sigma, sigma_dot : actuation index and its rate at this state (controller's model).
    allocation : the allocation's residual, saturated actuators, status and scale.
    """

    u: np.ndarray
    tau: np.ndarray
    e: np.ndarray
    e_dot: np.ndarray
    active: tuple[bool, ...]
    sigma: float
    sigma_dot: float
    allocation: AllocationResult


class OSFController:
    """Task-priority operational-space controller with any installed task law.

    Parameters
    ----------
    model : the controller's model of the vehicle.
    tasks : task specifications, highest priority first.
    law : the name of an installed law (``pid``, ``sta``, ``gsta`` or a plugin's).
    gains : validated gains (:func:`eely_osf_controller.gains.load_gains`).
    period : nominal control period [s], the ``dt`` of the first step.
    allocation_damping : lambda of the DLS allocation (default: the model's, 0.0071).
    allocation : the allocation's options (default: the study's DLS with fixed damping);
        the limits come from the model's parameters (``actuator_limits``).

    Attributes
    ----------
    kinds : the task kinds' objects, in priority order.
    plan : the compiled step's constants (None on the general path).
    path : ``compiled``, ``staged`` or ``general`` (module docstring); a test may set
        ``general`` to run the oracle.
    limited : whether the last step's command was not delivered whole (its allocation's
        status in :data:`LIMITED_STATUSES`): the law's next :class:`LawInputs` says so.
    """

    def __init__(self, model: EelyModel, tasks: Sequence[TaskSpec], law: str, gains: Gains,
                 period: float, allocation_damping: float | None = None,
                 allocation: AllocationOptions | None = None) -> None:
        law_cls: type[ControlLaw] = plugins.law_class(law)
        if not tasks:
            raise ControllerError("tasks: at least one task is needed")
        if not (np.isfinite(period) and period > 0.0):
            raise ControllerError(f"period: must be in (0, inf) s, got {period}")
        self.model = model
        self.tasks = tuple(tasks)
        self.law_name = law
        self.period = float(period)
        n_q = model.n_joints
        self.n_q = n_q
        self.kinds: tuple[TaskKind, ...] = tuple(
            spec.task(n_q, f"tasks[{i}]") for i, spec in enumerate(self.tasks))
        self.components: tuple[str, ...] = tuple(c for k in self.kinds for c in k.components)
        if len(set(self.components)) != len(self.components):
            raise ControllerError(f"tasks: every component must be unique, got "
                                  f"{list(self.components)}")
        for i, (spec, kind) in enumerate(zip(self.tasks, self.kinds, strict=True)):
            if spec.set_based and kind.size != 1:
                raise ControllerError(f"tasks[{i}].set_based: a set-based task is scalar, the "
                                      f"{spec.kind} task has {kind.size} components")
        self.reference_keys = tuple(spec.reference_key(n_q) for spec in self.tasks)
        """Where each task's reference is in :meth:`step`'s ``references``: a scheduled
        task's channel, a set-based task's component (the supervisor's reference)."""
        self.set_based = tuple(key for spec, key in zip(self.tasks, self.reference_keys,
                                                        strict=True) if spec.set_based)
        """The set-based tasks' names (components), in priority order."""
        self.allocator = Allocator.from_parameters(
            AllocationOptions() if allocation is None else allocation, model.params,
            allocation_damping)
        self._set_based = next((i for i, t in enumerate(tasks) if t.set_based), None)
        self.smooth = False
        """Whether the set-based task is activated smoothly (SPEC 13): then the callers pass
        the supervisor's activation to :meth:`step`."""
        sizes = [k.size for k in self.kinds]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        per_task = [gains.for_task(law, t.kind, m) for t, m in zip(self.tasks, sizes,
                                                                   strict=True)]
        names = law_cls.gain_ranges
        stacked = {name: np.concatenate([g[name] for g in per_task]) for name in names}
        self.k_dis = (np.array([g["k_dis"][0] for g in per_task]) if "k_dis" in stacked
                      else np.zeros(len(self.tasks)))
        stacked.pop("k_dis", None)
        self.law: ControlLaw = law_cls(stacked)
        self._patterns: dict[tuple[bool, ...], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._active: dict[tuple[bool, ...], tuple[Any, ...]] = {}
        self._last_ns: int | None = None
        self.limited = False
        self._layout = model.layout
        self._all_on = (True,) * len(self.tasks)
        self.plan = self._make_plan()
        self._plan_args: tuple[Any, ...] = () if self.plan is None else tuple(self.plan)
        self._all_rows = self.pattern(self._all_on)[0]
        compiled_law = type(self.law) in BUILT_IN_LAWS
        self.path = ("general" if self.plan is None else "compiled" if compiled_law
                     else "staged")

    @classmethod
    def from_scenario(cls, scenario: Scenario, law: str, gains: Gains,
                      model: EelyModel | None = None) -> OSFController:
        """The controller of a scenario's task list with a law and its gains.

        ``model`` (default: the shipped parameters in still water) is the controller's own
        nominal model, a separate instance from the plant's.
        """
        if model is None:
            model = load_model(current=ConstantCurrent())
        ctrl = cls(model, task_specs(scenario), law, gains, scenario.step,
                   allocation=scenario.allocation)
        sb = scenario.set_based_task
        if sb is not None and sb.activation == "smooth":
            if ctrl._set_based != 0:
                raise ControllerError("tasks: the smooth activation needs the set-based task "
                                      "first in the priority list")
            ctrl.smooth = True
        return ctrl

    def _make_plan(self) -> ControlPlan | None:
        """The compiled stages' constants, if they apply (built-in task kinds, fixed DLS)."""
        alloc = self.allocator
        codes = [BUILT_IN_KINDS.get(type(k)) for k in self.kinds]
        if alloc.method != "dls" or alloc.adaptive or any(c is None for c in codes):
            return None
        code, order = BUILT_IN_LAWS.get(type(self.law), (-1, ()))
        gains = np.zeros((5, int(self.offsets[-1])))
        for i, name in enumerate(order):
            gains[i] = self.law.gains[name]
        return ControlPlan(np.array(codes, dtype=np.int64), self.offsets, code, gains,
                           self.k_dis, alloc.damping, alloc.threshold, alloc.lower,
                           alloc.upper, alloc.no_map(self.model.n_zeta))

    def reset(self) -> None:
        """Zero the law's integrator states, forget the last stamp and the last limit."""
        self.law.reset()
        self._last_ns = None
        self.limited = False

    def warm_up(self, x0: np.ndarray) -> None:
        """:meth:`reset`, one step at ``x0`` on zero references, then :meth:`reset` again.

        Loads, or compiles, every kernel of the controller: its model evaluation and its
        step.
        """
        refs = {}
        for task, key in zip(self.tasks, self.reference_keys, strict=True):
            size = 1 if task.set_based else {"head": 6, "joints": self.n_q, "sigma": 1}[key]
            refs[key] = FilterOutput(np.zeros(size), np.zeros(size), np.zeros(size))
        self.reset()
        self.step(0, x0, refs, None, self.evaluate(x0))
        self.reset()

    def evaluate(self, x: np.ndarray, t: float = 0.0) -> ModelEvaluation:
        """The controller model's evaluation at ``x`` (shareable with the supervisor).

        Only a law with ``uses_model`` needs the bias terms and Jacobian rates; for the
        others they are skipped (:meth:`EelyModel.evaluate` with ``rates=False``).
        """
        return self.model.evaluate(x, t, rates=self.law.uses_model)

    def pattern(self, active: tuple[bool, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rows, splits, k_dis)`` of the active tasks: their rows, offsets, damping."""
        got = self._patterns.get(active)
        if got is None:
            rows: list[int] = []
            splits = [0]
            k_dis = []
            for i, on in enumerate(active):
                if on:
                    rows.extend(range(self.offsets[i], self.offsets[i + 1]))
                    splits.append(len(rows))
                    k_dis.append(self.k_dis[i])
            got = (np.array(rows, dtype=np.int64), np.array(splits, dtype=np.int64),
                   np.array(k_dis, dtype=float))
            self._patterns[active] = got
        return got

    def active_pattern(self, active: tuple[bool, ...]) -> ActivePattern:
        """The compiled step's :class:`~eely_osf_controller.step.ActivePattern` of ``active``."""
        return ActivePattern(*self._active_args(active))

    def _active_args(self, active: tuple[bool, ...]) -> tuple[Any, ...]:
        got = self._active.get(active)
        if got is None:
            if all(active):
                got = (ALL, _NO_ROWS, _NO_ROWS, _EMPTY)
            elif not any(active):
                got = (NONE, _NO_ROWS, _NO_ROWS, _EMPTY)
            else:
                got = (SOME, *self.pattern(active))
            self._active[active] = got
        return got

    def step(self, stamp_ns: int, x: np.ndarray, references: Mapping[str, FilterOutput],
             active: Sequence[bool] | None = None, evaluation: ModelEvaluation | None = None,
             t: float | None = None, activation: float | None = None) -> ControlOutput:
        """Command for the state ``x`` stamped ``stamp_ns``.

        Parameters
        ----------
        stamp_ns : the state's stamp [ns]; ``dt`` is the difference to the previous step's
            (the nominal period on the first step). Stamps must increase strictly.
        x : (n_x,) measured state.
        references : :attr:`reference_keys` -> filtered reference: a scheduled task's
            channel's (head: ``[x y z roll pitch yaw]``), a set-based task's the
            supervisor's (its component's name).
        active : per task, whether it is in the hierarchy (default: all).
        evaluation : the controller model's evaluation at ``x``, if already computed.
        t : time [s] for a time-varying current in the controller model (default: stamp).
        activation : A in [0, 1] of the set-based task (smooth activation, SPEC 13): its
            torque and projector are blended with A and ``active`` is not used for it;
            None: the switch (``active`` decides).
        """
        dt = self._dt(stamp_ns)
        time_s = seconds(stamp_ns) if t is None else t
        ev = evaluation if evaluation is not None else self.evaluate(x, time_s)
        flags = tuple(map(bool, active)) if active is not None else self._all_on
        if len(flags) != len(self.tasks):
            raise ControllerError(f"active: expected {len(self.tasks)} flags, got {len(flags)}")
        act = None if activation is None else float(activation)
        if act is not None:
            if self._set_based != 0:
                raise ControllerError("activation: the smooth activation needs the set-based "
                                      "task first in the priority list")
            if not 0.0 <= act <= 1.0:
                raise ControllerError(f"activation: must be in [0, 1], got {act}")
            flags = (act > 0.0,) + flags[1:]
        for spec, key in zip(self.tasks, self.reference_keys, strict=True):
            if key not in references:
                raise ControllerError(f"references: no reference for the {spec.kind} task "
                                      f"({key})")
        if act is None and self.path != "general":
            out = self._stage_step(x, references, flags, ev, dt)
        else:
            out = self._general_step(x, references, flags, ev, dt, act)
        self._last_ns = stamp_ns
        self.limited = out.allocation.status in LIMITED_STATUSES
        return out

    def stepped(self, stamp_ns: int, limited: bool) -> None:
        """After steps made from :attr:`plan` outside :meth:`step` (a block of steps).

        ``stamp_ns``: the last one's stamp, the next ``dt``'s start; ``limited``: whether
        its command was not delivered whole (:attr:`limited`).
        """
        self._last_ns = stamp_ns
        self.limited = limited

    def step_references(self, references: Mapping[str, FilterOutput]) -> StepReferences:
        """The compiled step's references: each channel's (value, rate, accel) or empty."""
        head = references.get("head")
        joints = references.get("joints")
        sigma = references.get("sigma")
        hv, hr, ha = (_EMPTY, _EMPTY, _EMPTY) if head is None else head
        jv, jr, ja = (_EMPTY, _EMPTY, _EMPTY) if joints is None else joints
        sv, sr, sa = (_EMPTY, _EMPTY, _EMPTY) if sigma is None else sigma
        return StepReferences(hv, hr, ha, jv, jr, ja, sv, sr, sa)

    def _stage_step(self, x: np.ndarray, references: Mapping[str, FilterOutput],
                    flags: tuple[bool, ...], ev: ModelEvaluation, dt: float) -> ControlOutput:
        """The compiled step, or its stages around a plugin law's ``force``."""
        xs = self.model.checked_state(x)
        refs = self.step_references(references)
        active = self._active_args(flags)
        if self.path == "compiled":
            out, after = control_step(self._plan_args, active, self.law.states, tuple(ev), xs,
                                      tuple(refs), dt)
            self.law.states[:] = after
            u, tau, e, e_dot, residual, n_sat, inside, sigma, sigma_dot = out
        else:
            ev_args = tuple(ev)
            e, e_dot, jac, h, lam, jmn = staged_terms(self._plan_args, ev_args, xs,
                                                      tuple(refs), self.law.uses_model)
            acc = _EMPTY
            if self.law.uses_reference_acceleration:
                h0 = staged_terms(self._plan_args, ev_args, xs, tuple(_at_rest(refs)),
                                  False)[3]
                acc = h0 - h
            f = self.force(LawInputs(self._all_rows, e, e_dot, h, lam, jmn, dt, self.limited,
                                     acc))
            u, tau, residual, n_sat, inside, sigma_dot = staged_torque(
                self._plan_args, active, ev_args, jac, f, xs)
            sigma = ev.sigma
        result = AllocationResult(u, residual, n_sat, STATUS_INSIDE if inside else STATUS_EXCEEDS,
                                  1.0)
        return ControlOutput(u, tau, e, e_dot, flags, sigma, sigma_dot, result)

    def force(self, inp: LawInputs) -> np.ndarray:
        """The law's force on every row (``inp.rows``), checked: (m,) floats."""
        f = np.ascontiguousarray(self.law.force(inp), dtype=float)
        if f.shape != inp.e.shape:
            raise ControllerError(f"controller: the {self.law_name} law's force must have "
                                  f"shape {inp.e.shape}, got {f.shape}")
        return f

    def _general_step(self, x: np.ndarray, references: Mapping[str, FilterOutput],
                      flags: tuple[bool, ...], ev: ModelEvaluation, dt: float,
                      act: float | None) -> ControlOutput:
        """A step in Python: every task's terms, the law, the operational-space kernels."""
        x = self.model.checked_state(x)
        terms = [kind.terms(x, ev, references[key] if spec.set_based
                            else kind.reference(references[key]))
                 for spec, kind, key in zip(self.tasks, self.kinds, self.reference_keys,
                                            strict=True)]
        zeta = x[self._layout.zeta]
        e_all = np.concatenate([tt.e for tt in terms])
        e_dot_all = np.concatenate([tt.e_dot for tt in terms])
        sigma_dot = float(ev.J_sigma @ zeta)
        # The law runs on every task every step (integrators of a task switched off by the
        # supervisor keep tracking its reference); only the active tasks' forces are applied.
        all_rows, all_splits, _ = self.pattern(self._all_on)
        jac = np.ascontiguousarray(np.concatenate([tt.J for tt in terms]))
        h = np.concatenate([tt.h for tt in terms])
        if self.law.uses_model:                    # M_x of every task for [8.1]
            minv, lam, own, aug = operational_space(ev.M, jac, all_splits)
            jmn = jac @ (minv @ (ev.c + ev.d + ev.g))
        else:                                      # a law without the model in f_x
            lam = jmn = _EMPTY
        acc = _EMPTY
        if self.law.uses_reference_acceleration:
            h0 = np.concatenate([
                kind.terms(x, ev, _at_rest(references[key]) if spec.set_based
                           else kind.reference(_at_rest(references[key]))).h
                for spec, kind, key in zip(self.tasks, self.kinds, self.reference_keys,
                                           strict=True)])
            acc = h0 - h
        force = self.force(LawInputs(all_rows, e_all, e_dot_all, h, lam, jmn, dt,
                                     self.limited, acc))
        if act is not None and act > 0.0:
            parts = self._blended(ev, jac, force, zeta, flags, act)
        elif all(flags):
            if not self.law.uses_model:
                minv, lam, own, aug = operational_space(ev.M, jac, all_splits)
            parts = compose_torque_parts(jac, all_splits, force, own, aug, self.k_dis, zeta)
        elif not any(flags):
            parts = np.zeros((1, self.model.n_zeta))
        else:
            rows, splits, k_dis = self.pattern(flags)
            jac_on = np.ascontiguousarray(jac[rows])
            _, _, own_on, aug_on = operational_space(ev.M, jac_on, splits)
            parts = compose_torque_parts(jac_on, splits, force[rows], own_on, aug_on, k_dis,
                                         zeta)
        tau = sum_parts(parts)
        alloc = self.allocator
        force_map = None
        if alloc.adaptive:     # the list's first task is kept exact (active or not: continuous)
            force_map = consistent_force_map(ev.M, np.ascontiguousarray(
                jac[self.offsets[0]:self.offsets[1]]))
        res = alloc.allocate(ev.B, tau, parts if alloc.needs_parts else None, force_map)
        return ControlOutput(res.u, tau, e_all, e_dot_all, flags, ev.sigma, sigma_dot, res)

    def _dt(self, stamp_ns: int) -> float:
        """``dt`` [s] of a step stamped ``stamp_ns`` (the period on the first)."""
        if self._last_ns is None:
            return self.period
        if stamp_ns <= self._last_ns:
            raise ControllerError(f"stamp: must increase strictly, got {stamp_ns} ns "
                                  f"after {self._last_ns} ns")
        return seconds(stamp_ns - self._last_ns)

    def _blended(self, ev: ModelEvaluation, jac: np.ndarray, force: np.ndarray,
                 zeta: np.ndarray, flags: tuple[bool, ...], activation: float) -> np.ndarray:
        """Torque parts of the smooth activation (SPEC 13): the set-based task first."""
        a, b = self.offsets[0], self.offsets[1]
        jac_s = np.ascontiguousarray(jac[a:b])
        _, _, own_s, _ = operational_space(ev.M, jac_s, np.array([0, b - a], dtype=np.int64))
        proj_s = own_s[0]                                   # N_s [3.17]
        tau_s = jac_s.T @ force[a:b]
        if self.k_dis[0] != 0.0:
            tau_s = tau_s - self.k_dis[0] * (proj_s @ zeta)
        rest = (False,) + flags[1:]
        if any(rest):
            rows, splits, k_dis = self.pattern(rest)
            jac_on = np.ascontiguousarray(jac[rows])
            _, _, own_on, aug_on = operational_space(ev.M, jac_on, splits)
            parts_e = compose_torque_parts(jac_on, splits, force[rows], own_on, aug_on, k_dis,
                                           zeta)
        else:
            parts_e = np.zeros((0, jac.shape[1]))
        return blend_set_based(tau_s, proj_s, parts_e, activation)


def _at_rest(ref: Any) -> Any:
    """A :class:`FilterOutput` or :class:`StepReferences` with its accelerations zeroed."""
    if isinstance(ref, FilterOutput):
        return FilterOutput(ref.value, ref.rate, np.zeros_like(ref.accel))
    return StepReferences(ref.head_value, ref.head_rate, np.zeros_like(ref.head_accel),
                          ref.joint_value, ref.joint_rate, np.zeros_like(ref.joint_accel),
                          ref.sigma_value, ref.sigma_rate, np.zeros_like(ref.sigma_accel))


def task_specs(scenario: Scenario) -> tuple[TaskSpec, ...]:
    """The controller's task list of a scenario, highest priority first."""
    return tuple(TaskSpec(t.kind, t.set_based, t.options, t.channel) for t in scenario.tasks)
