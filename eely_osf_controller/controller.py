"""The operational-space task-priority controller (SPEC 2-4): one call per control step.

``OSFController.step`` takes the measured state, the filtered references and which tasks
are active, and returns the actuator command ``u`` (7 thruster forces [N], then 8 joint
torques [N m]) after damped least-squares allocation. It evaluates its own model (a
separate instance from the plant's, so that parameter errors can be injected) once per
step, or reuses an evaluation given to it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from eely_model import ConstantCurrent, EelyModel, ModelEvaluation, load_model
from eely_model.scenario import AllocationOptions, Scenario, seconds
from eely_osf_controller.allocation import (
    STATUS_EXCEEDS,
    STATUS_INSIDE,
    AllocationResult,
    Allocator,
    consistent_force_map,
)
from eely_osf_controller.errors import ControllerError
from eely_osf_controller.fused import (
    KIND_CODES,
    LAW_CODES,
    law_step,
    supervised_law_step,
)
from eely_osf_controller.gains import Gains
from eely_osf_controller.laws import LAW_CLASSES, LAWS, ControlLaw, LawInputs
from eely_osf_controller.operational_space import (
    blend_set_based,
    compose_torque_parts,
    operational_space,
    sum_parts,
)
from eely_osf_controller.supervisor import (
    MODE_ACTIVE,
    MODE_FREE,
    SetBasedSupervisor,
    SupervisorOutput,
)
from eely_osf_controller.tasks import (
    TaskSpec,
    TaskTerms,
    head_task_terms,
    joint_jacobian,
    joint_task_terms,
    sigma_task_terms,
)
from eely_reference.filter import FilterOutput
from eely_reference.orientation import orientation_reference

_EMPTY = np.zeros(0)
_NO_ROWS = np.zeros(0, dtype=np.int64)
_NO_REF = (_EMPTY, _EMPTY, _EMPTY)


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


class _SupervisedPlan(NamedTuple):
    """:meth:`OSFController.supervised_step`'s kernel arguments fixed for a controller.

    ``law``: the law's code and gains ``g0 .. g4``; ``rest``: the pattern while the
    set-based task is off, ``k_dis`` and the allocation's arguments; ``off``: the active
    flags then; ``cuts``: the parts of the kernel's one array (:func:`_cuts`). The law's
    state is not kept: :meth:`OSFController._law_states` reads it on every call.
    """

    packed: tuple[np.ndarray, np.ndarray]
    kinds: np.ndarray
    offsets: np.ndarray
    law: tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    rest: tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float, np.ndarray,
                np.ndarray, np.ndarray]
    off: tuple[bool, ...]
    cuts: tuple[slice, ...]


def _cuts(n_u: int, n_z: int, n_e: int) -> tuple[slice, ...]:
    """The slices of :func:`.fused.supervised_law_step`'s one array.

    ``u``, ``tau``, ``e``, ``e_dot``, then the sigma reference's value, rate and
    acceleration (each (1,), as :class:`~eely_reference.filter.FilterOutput` holds them).
    """
    ends = np.cumsum([n_u, n_z, n_e, n_e, 1, 1, 1]).tolist()
    return tuple(slice(a, b) for a, b in zip([0, *ends[:-1]], ends, strict=True))


class OSFController:
    """Task-priority operational-space controller with a PID, STA or GSTA task law.

    Parameters
    ----------
    model : the controller's model of the vehicle.
    tasks : task specifications, highest priority first.
    law : ``pid``, ``sta`` or ``gsta``.
    gains : validated gains (:func:`eely_osf_controller.gains.load_gains`).
    period : nominal control period [s], the ``dt`` of the first step.
    allocation_damping : lambda of the DLS allocation (default: the model's, 0.0071).
    allocation : the allocation's options (default: the study's DLS with fixed damping);
        the limits come from the model's parameters (``actuator_limits``).
    """

    def __init__(self, model: EelyModel, tasks: Sequence[TaskSpec], law: str, gains: Gains,
                 period: float, allocation_damping: float | None = None,
                 allocation: AllocationOptions | None = None) -> None:
        if law not in LAWS:
            raise ControllerError(f"controller: must be one of {', '.join(LAWS)}, got {law!r}")
        if not tasks:
            raise ControllerError("tasks: at least one task is needed")
        kinds = [t.kind for t in tasks]
        if len(set(kinds)) != len(kinds):
            raise ControllerError(f"tasks: each kind may appear once, got {kinds}")
        if not (np.isfinite(period) and period > 0.0):
            raise ControllerError(f"period: must be in (0, inf) s, got {period}")
        self.model = model
        self.tasks = tuple(tasks)
        self.law_name = law
        self.period = float(period)
        n_q = model.n_joints
        self.n_q = n_q
        self.allocator = Allocator.from_parameters(
            AllocationOptions() if allocation is None else allocation, model.params,
            allocation_damping)
        self._set_based = next((i for i, t in enumerate(tasks) if t.set_based), None)
        self.smooth = False
        """Whether the set-based task is activated smoothly (SPEC 13): then the callers pass
        the supervisor's activation to :meth:`step`."""
        sizes = [t.size(n_q) for t in self.tasks]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.components: tuple[str, ...] = tuple(c for t in self.tasks for c in t.components(n_q))
        per_task = [gains.for_task(law, t.kind, m) for t, m in zip(self.tasks, sizes,
                                                                   strict=True)]
        stacked = {name: np.concatenate([g[name] for g in per_task]) for name in per_task[0]}
        self.k_dis = np.array([g["k_dis"][0] if "k_dis" in g else 0.0 for g in per_task])
        stacked.pop("k_dis", None)
        law_cls = LAW_CLASSES[law]
        self.law: ControlLaw = law_cls(stacked)
        self._patterns: dict[tuple[bool, ...], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._supervised_plan: _SupervisedPlan | None = None
        self._switched: dict[tuple[bool, ...], tuple[int, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._needed = {False: tuple(t.kind for t in self.tasks),
                        True: tuple(t.kind for t in self.tasks if not t.set_based)}
        """The kinds whose reference the caller hands (supervised: all but the set-based)."""
        self._last_ns: int | None = None
        self._j_q = joint_jacobian(n_q)
        self._layout = model.layout
        self._all_on = (True,) * len(self.tasks)
        self._set_based_off = tuple(not t.set_based for t in self.tasks)
        """The active flags while the supervisor holds the set-based task off (mode 1)."""
        self._kinds = np.array([KIND_CODES[t.kind] for t in self.tasks], dtype=np.int64)
        self.fused = law in LAW_CODES and self.allocator.method == "dls" \
            and not self.allocator.adaptive
        """Whether a switched step goes through one compiled call (:func:`.fused.law_step`):
        every law with the fixed-damping DLS allocation. Set it False for the general path
        (the same results, bit for bit)."""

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

    def reset(self) -> None:
        """Zero the law's integrator states and forget the last stamp."""
        self.law.reset()
        self._last_ns = None

    def warm_up(self, x0: np.ndarray) -> None:
        """One step at ``x0`` on zero references, then :meth:`reset`.

        Loads, or compiles, every kernel of the controller: its model evaluation and its
        law's step.
        """
        sizes = {"head": 6, "joints": self.n_q, "sigma": 1}
        refs = {s.kind: FilterOutput(np.zeros(sizes[s.kind]), np.zeros(sizes[s.kind]),
                                     np.zeros(sizes[s.kind])) for s in self.tasks}
        self.step(0, x0, refs, None, self.evaluate(x0))
        self.reset()

    def evaluate(self, x: np.ndarray, t: float = 0.0) -> ModelEvaluation:
        """The controller model's evaluation at ``x`` (shareable with the supervisor).

        Only the PID law needs the bias terms and Jacobian rates; for STA and GSTA they
        are skipped (:meth:`EelyModel.evaluate` with ``rates=False``).
        """
        return self.model.evaluate(x, t, rates=self.law.uses_model)

    def _pattern(self, active: tuple[bool, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, splits, k_dis) of a pattern of active tasks (cached)."""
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

    def task_terms(self, x: np.ndarray, ev: ModelEvaluation,
                   references: Mapping[str, FilterOutput]) -> list[TaskTerms]:
        """Terms of every task in the priority list at state ``x``."""
        lay = self._layout
        q, zeta, qd = x[lay.q], x[lay.zeta], x[lay.q_dot]
        out: list[TaskTerms] = []
        for task in self.tasks:
            ref = references.get(task.kind)
            if ref is None:
                raise ControllerError(f"references: no reference for the {task.kind} task")
            if task.kind == "head":
                p_d, w_d, w_dot_d = orientation_reference(ref.value[3:6], ref.rate[3:6],
                                                          ref.accel[3:6])
                out.append(TaskTerms(*head_task_terms(
                    ev.head_position, ev.head_rotation, ev.J_h, ev.J_h_dot, zeta,
                    ref.value[0:3], ref.rate[0:3], ref.accel[0:3], p_d, w_d, w_dot_d)))
            elif task.kind == "joints":
                out.append(joint_task_terms(q, qd, ref.value, ref.rate, ref.accel, self._j_q))
            else:
                out.append(sigma_task_terms(ev.sigma, ev.J_sigma, ev.J_sigma_dot, zeta,
                                            float(ref.value[0]), float(ref.rate[0]),
                                            float(ref.accel[0])))
        return out

    def step(self, stamp_ns: int, x: np.ndarray, references: Mapping[str, FilterOutput],
             active: Sequence[bool] | None = None, evaluation: ModelEvaluation | None = None,
             t: float | None = None, activation: float | None = None) -> ControlOutput:
        """Command for the state ``x`` stamped ``stamp_ns``.

        Parameters
        ----------
        stamp_ns : the state's stamp [ns]; ``dt`` is the difference to the previous step's
            (the nominal period on the first step). Stamps must increase strictly.
        x : (n_x,) measured state.
        references : task kind -> filtered reference (head: ``[x y z roll pitch yaw]``).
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
        if act is None and self.fused:
            return self._fused_step(stamp_ns, x, references, flags, ev, dt)
        terms = self.task_terms(x, ev, references)
        zeta = x[self._layout.zeta]
        e_all = np.concatenate([tt.e for tt in terms])
        e_dot_all = np.concatenate([tt.e_dot for tt in terms])
        sigma_dot = float(ev.J_sigma @ zeta)
        # The law runs on every task every step (integrators of a task switched off by the
        # supervisor keep tracking its reference); only the active tasks' forces are applied.
        all_rows, all_splits, _ = self._pattern(self._all_on)
        jac = np.ascontiguousarray(np.concatenate([tt.J for tt in terms]))
        h = np.concatenate([tt.h for tt in terms])
        if self.law.uses_model:                    # PID: M_x of every task for [8.1]
            minv, lam, own, aug = operational_space(ev.M, jac, all_splits)
            jmn = jac @ (minv @ (ev.c + ev.d + ev.g))
        else:                                      # STA/GSTA: no model in f_x
            lam = jmn = _EMPTY
        force = self.law.force(LawInputs(all_rows, e_all, e_dot_all, h, lam, jmn, dt))
        if act is not None and act > 0.0:
            parts = self._blended(ev, jac, force, zeta, flags, act)
        elif all(flags):
            if not self.law.uses_model:
                minv, lam, own, aug = operational_space(ev.M, jac, all_splits)
            parts = compose_torque_parts(jac, all_splits, force, own, aug, self.k_dis, zeta)
        elif not any(flags):
            parts = np.zeros((1, self.model.n_zeta))
        else:
            rows, splits, k_dis = self._pattern(flags)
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
        self._last_ns = stamp_ns
        return ControlOutput(res.u, tau, e_all, e_dot_all, flags, ev.sigma, sigma_dot, res)

    def _dt(self, stamp_ns: int) -> float:
        """``dt`` [s] of a step stamped ``stamp_ns`` (the period on the first)."""
        if self._last_ns is None:
            return self.period
        if stamp_ns <= self._last_ns:
            raise ControllerError(f"stamp: must increase strictly, got {stamp_ns} ns "
                                  f"after {self._last_ns} ns")
        return seconds(stamp_ns - self._last_ns)

    def fuses_with(self, supervisor: SetBasedSupervisor) -> bool:
        """Whether :meth:`supervised_step` can drive this controller with ``supervisor``.

        Any law on the compiled path (:attr:`fused`), the set-based task switched (not
        blended) by a supervisor that switches.
        """
        return (self.fused and not self.smooth
                and not supervisor.smooth and self._set_based is not None)

    def supervised_step(self, stamp_ns: int, x: np.ndarray,
                        references: Mapping[str, FilterOutput],
                        supervisor: SetBasedSupervisor, restart: bool,
                        t: float | None = None) -> tuple[ControlOutput, SupervisorOutput]:
        """The supervisor's step, then :meth:`step`, at the state ``x``, in one call.

        Equal bit for bit to :meth:`evaluate`, :meth:`SupervisorLoop.step
        <eely_osf_controller.loop.SupervisorLoop.step>` (``restart``: its first step, the
        filter started at this sigma) and :meth:`step` with the supervisor's mode and
        reference, in that order, as the in-process runner called them and the nodes do
        (:func:`.fused.supervised_law_step`); ``supervisor`` is advanced as its own
        step advances it. Only where :meth:`fuses_with` holds.

        Parameters
        ----------
        references : the scheduled tasks' references (the sigma reference comes from the
            supervisor). Other parameters as :meth:`step`'s.
        """
        if not self.fuses_with(supervisor):
            raise ControllerError("supervised_step: needs the compiled path (the fixed-damping "
                                  "DLS allocation) and a switched set-based task")
        dt = self._dt(stamp_ns)
        model = self.model
        xs = np.ascontiguousarray(x, dtype=float)
        if xs.shape != (model.n_state,):
            model.checked_state(xs)                      # raises, naming the shape
        v_c, v_c_dot = model.current_arrays(seconds(stamp_ns) if t is None else t)
        plan = self._supervised_plan
        if plan is None:
            plan = self._supervised_plan = self._make_supervised_plan()
        hv, hr, ha, jv, jr, ja = self._scheduled_references(references, supervised=True)
        s0, s1 = self._law_states()              # read every call: reset() replaces them
        filt = supervisor.filter
        floats, ints = plan.packed
        code, g0, g1, g2, g3, g4 = plan.law
        pattern, rows, splits, k_dis, k_all, damping, threshold, lower, upper, no_map = plan.rest
        (finite, out, residual, n_sat, inside, sigma_dot, sigma, free, setpoint,
         sigma_rate) = supervised_law_step(
            floats, ints, xs, v_c, v_c_dot, bool(restart), filt.state, filt.omega, filt.lam,
            filt.delta, supervisor.h, supervisor.sigma_min, supervisor.sigma_max, plan.kinds,
            plan.offsets, hv, hr, ha, jv, jr, ja, code, g0, g1, g2, g3, g4, s0, s1, dt, pattern,
            rows, splits, k_dis, k_all, damping, threshold, lower, upper, no_map)
        if not finite:                           # nothing was computed: say what is wrong
            model.checked_state(xs)
        self._last_ns = stamp_ns
        supervisor.mode = MODE_FREE if free else MODE_ACTIVE
        c_u, c_tau, c_e, c_e_dot, c_ref, c_rate, c_accel = plan.cuts     # out's parts
        u = out[c_u]
        e, e_dot = out[c_e], out[c_e_dot]
        result = AllocationResult(u, residual, n_sat, STATUS_INSIDE if inside else STATUS_EXCEEDS,
                                  1.0)
        reference = FilterOutput(out[c_ref], out[c_rate], out[c_accel])
        tau = out[c_tau]
        return (ControlOutput(u, tau, e, e_dot, plan.off if free else self._all_on, sigma,
                              sigma_dot, result),
                SupervisorOutput(supervisor.mode, setpoint, reference, sigma, sigma_rate,
                                 0.0 if free else 1.0))

    def supervised_arguments(self, supervisor: SetBasedSupervisor
                             ) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
        """What :meth:`supervised_step` hands its kernel besides the step's own values.

        ``(before, after)``: :func:`.fused.supervised_law_step`'s arguments from
        ``floats`` to ``offsets`` without ``x`` and ``restart``, and from ``law`` to
        ``no_map`` without ``dt``, the same objects :meth:`supervised_step` passes (the
        law's and the supervisor's states are advanced in place). For a caller that calls
        that kernel from its own (the in-process runner's blocks of steps), which then
        reports the steps with :meth:`supervised_done`. Only where :meth:`fuses_with`
        holds and the controller model's current is constant.
        """
        if not self.fuses_with(supervisor) or not self.model.constant_current:
            raise ControllerError("supervised_arguments: needs the compiled path (the "
                                  "fixed-damping DLS allocation), a switched set-based task "
                                  "and a constant current in the controller's model")
        plan = self._supervised_plan
        if plan is None:
            plan = self._supervised_plan = self._make_supervised_plan()
        v_c, v_c_dot = self.model.current_arrays(0.0)
        filt = supervisor.filter
        s0, s1 = self._law_states()
        return ((*plan.packed, v_c, v_c_dot, filt.state, filt.omega, filt.lam, filt.delta,
                 supervisor.h, supervisor.sigma_min, supervisor.sigma_max, plan.kinds,
                 plan.offsets),
                (*plan.law[:6], s0, s1, *plan.rest))

    def unsupervised_arguments(self) -> tuple[Any, ...]:
        """What :meth:`step` hands its kernel without a set-based task, but the step's own.

        The arguments of :func:`.fused.law_step` and of the evaluation before it:
        ``(floats, ints, v_c, v_c_dot, kinds, offsets, sigma_task, law, g0 .. g4, st0, st1,
        pattern, rows, splits, k_dis, k_dis_all, damping, threshold, lower, upper,
        no_map)``: the controller model packed and its current, the tasks, whether an
        equality sigma task takes the ``sigma`` reference, the law's code, gains and
        states (advanced in place), every task on, the allocation; the same objects
        :meth:`step` passes. For a caller that calls that kernel (after the model's
        evaluation at ``x``, as :meth:`evaluate`) from its own: the in-process runner's
        blocks of steps, which then report the last step's stamp with :meth:`unsupervised_done`.
        Only on the compiled path (:attr:`fused`), without a set-based task and with a
        constant current in the controller's model.
        """
        if not self.fused or self._set_based is not None or not self.model.constant_current:
            raise ControllerError("unsupervised_arguments: needs the compiled path (the "
                                  "fixed-damping DLS allocation), no set-based task and a "
                                  "constant current in the controller's model")
        pattern, rows, splits, k_dis = self._switched_pattern(self._all_on)
        gains, s0, s1 = self._law_arguments()
        alloc = self.allocator
        n_z = self.model.n_zeta
        return (*self.model.packed, *self.model.current_arrays(0.0), self._kinds,
                self.offsets, "sigma" in self._needed[False], LAW_CODES[self.law_name],
                *gains, s0, s1, pattern, rows, splits, k_dis, self.k_dis, alloc.damping,
                alloc.threshold, alloc.lower, alloc.upper, alloc.no_map(n_z))

    def unsupervised_done(self, stamp_ns: int) -> None:
        """After the kernel of :meth:`unsupervised_arguments` ran up to the step ``stamp_ns``.

        The controller is left as :meth:`step` of that step leaves it.
        """
        self._last_ns = stamp_ns

    def supervised_done(self, stamp_ns: int, supervisor: SetBasedSupervisor,
                        free: bool) -> None:
        """After the kernel of :meth:`supervised_arguments` ran up to the step ``stamp_ns``.

        The controller and ``supervisor`` are left as :meth:`supervised_step` of that step
        leaves them (``free``: its switch decision).
        """
        self._last_ns = stamp_ns
        supervisor.mode = MODE_FREE if free else MODE_ACTIVE

    def _make_supervised_plan(self) -> _SupervisedPlan:
        """What :meth:`supervised_step` hands its kernel that is fixed for the controller.

        Made on the first call and kept: the tasks, the law and its gains, the allocator and
        the model do not change after construction (the law's state does, and is read on
        every call).
        """
        off = self._set_based_off
        pattern_off, rows, splits, k_dis = self._switched_pattern(off)
        (g0, g1, g2, g3, g4), _, _ = self._law_arguments()
        alloc = self.allocator
        return _SupervisedPlan(
            packed=self.model.packed, kinds=self._kinds, offsets=self.offsets,
            law=(LAW_CODES[self.law_name], g0, g1, g2, g3, g4),
            rest=(pattern_off, rows, splits, k_dis, self.k_dis, alloc.damping,
                  alloc.threshold, alloc.lower, alloc.upper, alloc.no_map(self.model.n_zeta)),
            off=off, cuts=_cuts(self.model.n_inputs, self.model.n_zeta,
                                int(self.offsets[-1])))

    def _scheduled_references(self, references: Mapping[str, FilterOutput], supervised: bool
                              ) -> tuple[np.ndarray, ...]:
        """The head's and joints' reference arrays as the compiled steps take them.

        ``(head value, rate, accel, joints value, rate, accel)``, empty for a kind not in
        the list, after checking that every task has its reference. ``supervised``: the
        set-based task's reference comes from the supervisor, not from ``references``.
        """
        for kind in self._needed[supervised]:
            if kind not in references:
                raise ControllerError(f"references: no reference for the {kind} task")
        head = references.get("head")
        joints = references.get("joints")
        hv, hr, ha = _NO_REF if head is None else head          # (value, rate, accel)
        jv, jr, ja = _NO_REF if joints is None else joints
        return hv, hr, ha, jv, jr, ja

    def _switched_pattern(self, flags: tuple[bool, ...]
                          ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """``(pattern, rows, splits, k_dis)`` of the compiled steps for the active ``flags``.

        0 every task active, 1 none, 2 those of :meth:`_pattern` (the arrays are empty
        for 0 and 1).
        """
        got = self._switched.get(flags)
        if got is None:
            if all(flags):
                got = (0, _NO_ROWS, _NO_ROWS, _EMPTY)
            elif not any(flags):
                got = (1, _NO_ROWS, _NO_ROWS, _EMPTY)
            else:
                got = (2, *self._pattern(flags))
            self._switched[flags] = got
        return got

    def _law_arguments(self) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
        """The law's gains ``g0 .. g4`` and states ``st0``, ``st1``.

        As the compiled steps take them: PID k_p, k_d, k_i and the integral; STA alpha_m,
        eps1, omega1, lambda1, gamma1 and alpha, v; GSTA k1, k2, beta and z.
        """
        g = self.law.gains
        if self.law_name == "pid":
            gains = (g["kp"], g["kd"], g["ki"], _EMPTY, _EMPTY)
        elif self.law_name == "sta":
            gains = (g["alpha_m"], g["eps1"], g["omega1"], g["lambda1"], g["gamma1"])
        else:
            gains = (g["k1"], g["k2"], g["beta"], _EMPTY, _EMPTY)
        return (gains, *self._law_states())

    def _law_states(self) -> tuple[np.ndarray, np.ndarray]:
        """The law's states ``st0``, ``st1``: PID integral; STA alpha, v; GSTA z (or empty).

        Read from the law on every call: :meth:`reset` gives it new arrays.
        """
        st = self.law.state
        if self.law_name == "sta":
            return st["alpha"], st["v"]
        return st["integral" if self.law_name == "pid" else "z"], _EMPTY

    def _fused_step(self, stamp_ns: int, x: np.ndarray, references: Mapping[str, FilterOutput],
                    flags: tuple[bool, ...], ev: ModelEvaluation, dt: float) -> ControlOutput:
        """:meth:`step`'s switched path in one compiled call (:func:`.fused.law_step`).

        The PID's model terms are the evaluation's ``C zeta + D zeta + g``.
        """
        lay = self._layout
        zeta = x[lay.zeta]
        hv, hr, ha, jv, jr, ja = self._scheduled_references(references, supervised=False)
        sig = references.get("sigma")
        pattern, rows, splits, k_dis = self._switched_pattern(flags)
        sv, sr, sa = ((float(sig.value[0]), float(sig.rate[0]), float(sig.accel[0]))
                      if sig is not None else (0.0, 0.0, 0.0))
        model = (self._kinds, self.offsets, zeta, x[lay.q], x[lay.q_dot], ev.head_position,
                 ev.head_rotation, ev.J_h, ev.J_h_dot, ev.sigma, ev.J_sigma)
        refs = (hv, hr, ha, jv, jr, ja, sv, sr, sa)
        alloc = self.allocator
        allocation = (self.k_dis, ev.B, alloc.damping, alloc.threshold, alloc.lower,
                      alloc.upper, alloc.no_map(ev.B.shape[0]))
        bias = ev.c + ev.d + ev.g if self.law.uses_model else _EMPTY
        gains, s0, s1 = self._law_arguments()
        u, tau, e, e_dot, residual, n_sat, inside, sigma_dot = law_step(
            *model, ev.J_sigma_dot, sig is not None, *refs, LAW_CODES[self.law_name],
            gains[0], gains[1], gains[2], gains[3], gains[4], s0, s1, dt, ev.M, bias, pattern,
            rows, splits, k_dis, *allocation)
        self._last_ns = stamp_ns
        result = AllocationResult(u, residual, n_sat, STATUS_INSIDE if inside else STATUS_EXCEEDS,
                                  1.0)
        return ControlOutput(u, tau, e, e_dot, flags, ev.sigma, sigma_dot, result)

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
            rows, splits, k_dis = self._pattern(rest)
            jac_on = np.ascontiguousarray(jac[rows])
            _, _, own_on, aug_on = operational_space(ev.M, jac_on, splits)
            parts_e = compose_torque_parts(jac_on, splits, force[rows], own_on, aug_on, k_dis,
                                           zeta)
        else:
            parts_e = np.zeros((0, jac.shape[1]))
        return blend_set_based(tau_s, proj_s, parts_e, activation)


def task_specs(scenario: Scenario) -> tuple[TaskSpec, ...]:
    """The controller's task list of a scenario, highest priority first."""
    return tuple(TaskSpec(t.kind, t.set_based) for t in scenario.tasks)
