"""Blocks of closed-loop steps in one compiled call: the in-process runner's loop.

A step of the closed loop is the state estimate (with a filter:
:func:`~eely_osf_controller.estimation.estimate_step`), the controller model's evaluation
(:func:`~eely_model.evaluation.evaluate_all`), the switched supervisor's step
(:func:`~eely_osf_controller.supervisor.switched_step`), the control step
(:func:`~eely_osf_controller.step.control_step`'s), the simulator's check of the command and
the plant's step in its world (:func:`~eely_sim_node.world.plant_step`): the kernels the
nodes and the per-step path call. :func:`closed_loop_block` calls them for up to a block
of steps in a loop, so its steps are the per-step loop's; each object hands it its record
(:meth:`OSFController.plan <eely_osf_controller.controller.OSFController>`, the law's
states, :class:`~eely_osf_controller.supervisor.SwitchPlan`, :meth:`Plant.record
<eely_sim_node.plant.Plant.record>`) and is told afterwards what the steps did.

A step is committed only when it is an ordinary one: a finite state, a command the
simulator accepts, a plant step within the loop's bounds. At any other step the block
stops before it, nothing of it advanced (its estimate undone:
:func:`~eely_osf_controller.estimation.restore_estimate`), and the runner takes that step
on the per-step path, which says what happened (an error, a rejected command, a
divergence). A block also
ends where the plant's record does (a fault due, a new block of the water or of the
sensors).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from eely_bringup.errors import RunError
from eely_model.arrays import unpack_kernel_model
from eely_model.evaluation import evaluate_all
from eely_model.jit import inline_kernel, kernel
from eely_model.layout import POSE_SIZE, TWIST_SIZE
from eely_model.linalg import all_finite, all_within, dot
from eely_model.model import ModelEvaluation
from eely_msgs_py import topics as T
from eely_msgs_py.messages import StepRows, allocation_into, supervisor_into
from eely_osf_controller import OSFController
from eely_osf_controller.allocation import STATUS_EXCEEDS, STATUS_INSIDE
from eely_osf_controller.controller import LIMITED_STATUSES
from eely_osf_controller.estimation import (
    EstimateSnapshot,
    EstimatorBuffers,
    EstimatorPlan,
    EstimatorWork,
    StateEstimator,
    estimate_snapshot,
    estimate_step,
    keep_estimate,
    record_command,
    restore_estimate,
)
from eely_osf_controller.laws import LawInputs
from eely_osf_controller.loop import SupervisorLoop
from eely_osf_controller.step import (
    ActivePattern,
    ControlPlan,
    ControlStep,
    StepReferences,
    control_parts,
    law_force,
    model_terms,
    task_stack,
    torque_and_allocation,
)
from eely_osf_controller.supervisor import MODE_ACTIVE, MODE_FREE, SwitchPlan, switched_step
from eely_sim_node.lockstep import LockstepPlant
from eely_sim_node.world import PlantRecord, named_plant, plain, plant_step


class ControllerRecord(NamedTuple):
    """The controller side of a block: its model, its compiled step's plan and states.

    Attributes
    ----------
    floats, ints : the controller's model packed. v_c, v_c_dot : (3,) its (constant)
        current and rate [m/s, m/s^2]. rates : whether the law needs the model's rates and
        bias terms (``uses_model``).
    plan : the :class:`~eely_osf_controller.step.ControlPlan`.
    all_on, free : the :class:`~eely_osf_controller.step.ActivePattern` with every task on,
        and with the set-based task off (the supervisor's mode 1).
    states : (n_s, m) the law's states, advanced in place by each committed step.
    dt : the control step [s].
    """

    floats: np.ndarray
    ints: np.ndarray
    v_c: np.ndarray
    v_c_dot: np.ndarray
    rates: bool
    plan: ControlPlan
    all_on: ActivePattern
    free: ActivePattern
    states: np.ndarray
    dt: float


class SupervisorRecord(NamedTuple):
    """The switched supervisor of a block (``on`` False: the task list has none).

    ``plan``: its :class:`~eely_osf_controller.supervisor.SwitchPlan`; ``state`` (3, 1) its
    filter's state, advanced in place; ``restart``: the block's first step is the run's
    first, where the filter starts at the measured sigma; ``free``: its decision at the
    step before the block's first (the switch's hysteresis reads it).
    """

    on: bool
    plan: SwitchPlan
    state: np.ndarray
    restart: bool
    free: bool


class EstimatorRecord(NamedTuple):
    """The state estimator of a block (SPEC 15), between the readings and the step.

    Attributes
    ----------
    plan, buffers : its :class:`~eely_osf_controller.estimation.EstimatorPlan` and
        :class:`~eely_osf_controller.estimation.EstimatorBuffers`, advanced in place by each
        committed step.
    work : its :class:`~eely_osf_controller.estimation.EstimatorWork`.
    snapshot : an :class:`~eely_osf_controller.estimation.EstimateSnapshot`, the workspace
        that undoes the estimate of a step the block does not commit.
    low, high : (n_u,) the limits the predictions clip the commands to.
    k0 : the run's index of the block's first step.
    """

    plan: EstimatorPlan
    buffers: EstimatorBuffers
    work: EstimatorWork
    snapshot: EstimateSnapshot
    low: np.ndarray
    high: np.ndarray
    k0: int


class BlockReferences(NamedTuple):
    """The scheduled references of a block's steps: (>= count, 3, n) per channel.

    ``head`` (.., 3, 6), ``joints`` (.., 3, n_q), ``sigma`` (.., 3, 1) for an equality sigma
    task; n = 0 for a channel the task list does not schedule.
    """

    head: np.ndarray
    joints: np.ndarray
    sigma: np.ndarray


class StepStage(NamedTuple):
    """A block step between its law's inputs and its force: preallocated, written per step.

    The first half of a step (:func:`_inputs`: the evaluation, the supervisor's switch,
    the task terms) writes it and the second (:func:`_apply`: the torque, the allocation,
    the command's check, the plant's step) reads it; in between the law makes its force
    (a built-in one in the kernel, another in Python, :meth:`StepBlocks.run`).

    Attributes
    ----------
    mass, b : (n_z, n_z) M and (n_z, n_u) B of the controller's model at the step.
    j_sigma : (n_z,) J_sigma. sigma : (1,) the actuation index.
    e, e_dot, h : (m,) the task errors, rates and drifts; jac : (m, n_z) the Jacobians.
    lam, jmn : (m, m) M_x and (m,) ``J M^-1 (C zeta + D zeta + g)`` (a law with
        ``uses_model``; else zero).
    free, setpoint, sigma_rate : (1,) the supervisor's decision (1.0: free), set-point and
        sigma's rate; reference, filter : (3, 1) the filtered sigma reference and the
        filter's state after the step.
    """

    mass: np.ndarray
    b: np.ndarray
    j_sigma: np.ndarray
    sigma: np.ndarray
    e: np.ndarray
    e_dot: np.ndarray
    h: np.ndarray
    jac: np.ndarray
    lam: np.ndarray
    jmn: np.ndarray
    free: np.ndarray
    setpoint: np.ndarray
    sigma_rate: np.ndarray
    reference: np.ndarray
    filter: np.ndarray


def step_stage(n_z: int, n_u: int, m: int) -> StepStage:
    """A zeroed :class:`StepStage` (n_z generalized velocities, n_u inputs, m task rows)."""
    return StepStage(np.zeros((n_z, n_z)), np.zeros((n_z, n_u)), np.zeros(n_z), np.zeros(1),
                     np.zeros(m), np.zeros(m), np.zeros(m), np.zeros((m, n_z)),
                     np.zeros((m, m)), np.zeros(m), np.ones(1), np.zeros(1), np.zeros(1),
                     np.zeros((3, 1)), np.zeros((3, 1)))


@inline_kernel
def _inputs(c: ControllerRecord, s: SupervisorRecord, refs: BlockReferences, i: int,
            y: np.ndarray, restart: bool, was_free: bool, st: StepStage) -> None:
    """The first half of step i at the measured state ``y``, into ``st``.

    The controller model's evaluation, the supervisor's step on it (sigma's rate
    ``(d sigma/dq) q_dot`` [5.14]; ``restart``: its first, from rest at the measured sigma;
    ``was_free``: its decision at the step before),
    the stacked task terms with the step's references, and for a law with ``uses_model``
    its model terms.
    """
    plan = ControlPlan(*c.plan)
    km = unpack_kernel_model(c.floats, c.ints)
    ev = ModelEvaluation(*evaluate_all(km, y, c.v_c, c.v_c_dot, c.rates))
    zeta, q, qd = control_parts(y)
    sref = refs.sigma[i]
    if s.on:                                 # the supervisor's step on this evaluation
        filt = s.state
        if restart:                          # the filter starts at the first measured sigma
            filt = np.zeros((3, 1))
            filt[0, 0] = ev.sigma
            filt[1, 0] = ev.sigma
        sigma_rate = dot(ev.J_sigma[6:], qd)                                # [5.14]
        free, setpoint, sref, after = switched_step(SwitchPlan(*s.plan), filt, ev.sigma,
                                                    sigma_rate, was_free)
        st.free[0] = 1.0 if free else 0.0
        st.setpoint[0] = setpoint
        st.sigma_rate[0] = sigma_rate
        st.reference[:] = sref
        st.filter[:] = after
    step_refs = StepReferences(refs.head[i, 0], refs.head[i, 1], refs.head[i, 2],
                               refs.joints[i, 0], refs.joints[i, 1], refs.joints[i, 2],
                               sref[0], sref[1], sref[2])
    e, e_dot, jac, h = task_stack(plan, ev, zeta, q, qd, step_refs)
    if c.rates:
        lam, jmn = model_terms(ev, jac, plan.offsets)
        st.lam[:] = lam
        st.jmn[:] = jmn
    st.mass[:] = ev.M
    st.b[:] = ev.B
    st.j_sigma[:] = ev.J_sigma
    st.sigma[0] = ev.sigma
    st.e[:] = e
    st.e_dot[:] = e_dot
    st.h[:] = h
    st.jac[:] = jac


@inline_kernel
def _apply(c: ControllerRecord, s: SupervisorRecord, p: PlantRecord, r: StepRows,
           refs: BlockReferences, st: StepStage, i: int, i0: int, x: np.ndarray,
           y: np.ndarray, seen: np.ndarray, applied: np.ndarray, delivered: np.ndarray,
           command_bounds: np.ndarray, f: np.ndarray) -> tuple[int, np.ndarray]:
    """The second half of step i with the law's forces ``f``: ``(code, plant's output)``.

    The priority composition and the allocation at the state the controller takes
    (``seen``: the reading ``y`` or its estimate), the command's check (code 1 if
    ``|u_j| > command_bounds_j``), the plant's step ``i0 + i`` from the true state ``x``
    (code 2 if it fails or leaves the bounds); at code 0 the supervisor's filter is
    committed and row i of the rows written. The plant's output: :func:`~eely_sim_node.
    world.plant_step`'s ``[x_next; applied; y_next]``.
    """
    plan = ControlPlan(*c.plan)
    free = s.on and st.free[0] != 0.0
    active = ActivePattern(*c.free) if free else ActivePattern(*c.all_on)
    zeta = control_parts(seen)[0]
    u, tau, residual, n_sat, inside = torque_and_allocation(plan, active, st.mass, st.b,
                                                            st.jac, f, zeta)
    out = ControlStep(u, tau, st.e.copy(), st.e_dot.copy(), residual, n_sat, inside,
                      st.sigma[0], np.dot(st.j_sigma, zeta))
    if not all_within(u, command_bounds):
        return 1, u
    status, stepped, within = plant_step(p, i0 + i, x, u)
    if status != 0 or not within:
        return 2, u
    if s.on:
        s.state[:] = st.filter
        supervisor_into(r.supervisor[i], float(MODE_FREE if free else MODE_ACTIVE),
                        st.setpoint[0], st.sigma[0], st.sigma_rate[0], st.reference[0, 0],
                        st.reference[1, 0], st.reference[2, 0], 0.0 if free else 1.0)
    _record_row(r, i, refs, x, y, seen, applied, delivered, out)
    r.delivered[i] = stepped[x.shape[0]:x.shape[0] + u.shape[0]]
    return 0, stepped


@inline_kernel
def _estimated(estimator: tuple[Any, ...], i: int, y: np.ndarray) -> np.ndarray:
    """The estimate of the block's step i from its reading ``y``; it can be undone.

    Empty: the filter refused the step, nothing changed. :func:`_abandoned` undoes it.
    """
    e = EstimatorRecord(*estimator)
    buf = EstimatorBuffers(*e.buffers)
    keep_estimate(buf, EstimateSnapshot(*e.snapshot))
    if estimate_step(EstimatorPlan(*e.plan), buf, EstimatorWork(*e.work), e.k0 + i,
                     y) != 0:
        return np.zeros(0)
    return buf.x.copy()


@inline_kernel
def _abandoned(estimator: tuple[Any, ...]) -> None:
    """The estimate of a step the block does not commit undone."""
    e = EstimatorRecord(*estimator)
    restore_estimate(EstimatorBuffers(*e.buffers), EstimateSnapshot(*e.snapshot))


@inline_kernel
def _commanded(estimator: tuple[Any, ...], u: np.ndarray) -> None:
    """The committed step's command ``u``, for the filter's next prediction."""
    e = EstimatorRecord(*estimator)
    record_command(EstimatorBuffers(*e.buffers), u, e.low, e.high)


@kernel
def closed_loop_block(count: int, controller: tuple[Any, ...], supervisor: tuple[Any, ...],
                      plant: tuple[Any, ...], i0: int, references: tuple[Any, ...],
                      x: np.ndarray, y: np.ndarray, applied: np.ndarray,
                      delivered: np.ndarray, command_bounds: np.ndarray,
                      rows: tuple[Any, ...], stage: tuple[Any, ...],
                      estimator: tuple[Any, ...] | None
                      ) -> tuple[int, np.ndarray, np.ndarray]:
    """Up to ``count`` closed-loop steps of a built-in law: ``(done, x, y)`` after them.

    Step i: with an ``estimator``, its estimate from the reading ``y``
    (:func:`~eely_osf_controller.estimation.estimate_step`); :func:`_inputs` at the state
    the controller takes (the estimate, else ``y``: the evaluation, the supervisor's
    step, the task terms), the law's force (:func:`~eely_osf_controller.step.law_force`),
    then :func:`_apply` (the torque and allocation, the check ``|u_j| <=
    command_bounds_j``, the plant's step ``i0 + i`` of its record from the true state
    ``x``). It is committed (the law's and the filter's states advanced, row i of ``rows``
    written) if ``y`` is finite, the command passes and the new state is within the
    plant's bounds; else the block stops there (``done`` = i), nothing of it advanced
    (the estimate undone). A committed step's command goes to the estimator.

    Parameters
    ----------
    count : steps asked, at most the rows' and the references' length.
    controller, supervisor : a :class:`ControllerRecord` and a :class:`SupervisorRecord`.
    plant, i0 : the plant's record (:meth:`Plant.record
        <eely_sim_node.plant.Plant.record>`) and the offset of the block's first step in it.
    references : a :class:`BlockReferences`.
    x, y : (n_x,) the true state of the first step and its reading.
    applied, delivered : (n_u,) the command applied and what the actuators delivered over
        the step before the first (the joint states' efforts).
    command_bounds : (n_u,) what the simulator accepts.
    rows : a :class:`~eely_msgs_py.messages.StepRows`, written. stage : a
        :class:`StepStage`, the steps' workspace.
    estimator : an :class:`EstimatorRecord`, or None (the controller takes the readings).
        (Records as :func:`~eely_sim_node.world.plain`'s tuples; a None ``estimator``
        compiles a block without the filter's code.)
    """
    c = ControllerRecord(*controller)
    s = SupervisorRecord(*supervisor)
    p = named_plant(plant)
    refs = BlockReferences(*references)
    r = StepRows(*rows)
    st = StepStage(*stage)
    plan = ControlPlan(*c.plan)
    n_x = x.shape[0]
    restart = s.restart
    was_free = s.free
    for i in range(count):
        if not all_finite(y):                # the per-step path says what is wrong
            return i, x, y
        seen = y
        if estimator is not None:
            seen = _estimated(estimator, i, y)
            if seen.shape[0] == 0:
                return i, x, y
        _inputs(c, s, refs, i, seen, restart, was_free, st)
        f, states = law_force(plan, c.states, st.e, st.e_dot, st.h, st.lam, st.jmn, c.dt)
        code, stepped = _apply(c, s, p, r, refs, st, i, i0, x, y, seen, applied, delivered,
                               command_bounds, f)
        if code != 0:
            if estimator is not None:
                _abandoned(estimator)
            return i, x, y
        if estimator is not None:
            _commanded(estimator, r.u[i])
        c.states[:] = states                 # committed: each state advances
        restart = False
        was_free = st.free[0] != 0.0
        applied = r.u[i]
        delivered = r.delivered[i]
        x = stepped[:n_x].copy()
        y = stepped[n_x + applied.shape[0]:].copy()
    return count, x, y


@kernel
def stage_inputs(controller: tuple[Any, ...], supervisor: tuple[Any, ...],
                 references: tuple[Any, ...], i: int, y: np.ndarray,
                 stage: tuple[Any, ...], estimator: tuple[Any, ...] | None) -> np.ndarray:
    """The estimate (with an ``estimator``) and :func:`_inputs` of step i, for a law in Python.

    Returns the state the controller takes, or an empty array if ``y`` is not finite or
    the filter refuses the step (nothing done). The records are those
    :func:`closed_loop_block` takes.
    """
    if not all_finite(y):
        return np.zeros(0)
    seen = y
    if estimator is not None:
        seen = _estimated(estimator, i, y)
        if seen.shape[0] == 0:
            return seen
    s = SupervisorRecord(*supervisor)
    _inputs(ControllerRecord(*controller), s, BlockReferences(*references), i, seen,
            s.restart, s.free, StepStage(*stage))
    return seen


@kernel
def stage_apply(controller: tuple[Any, ...], supervisor: tuple[Any, ...],
                plant: tuple[Any, ...], i0: int, references: tuple[Any, ...], i: int,
                x: np.ndarray, y: np.ndarray, seen: np.ndarray, applied: np.ndarray,
                delivered: np.ndarray, command_bounds: np.ndarray, rows: tuple[Any, ...],
                stage: tuple[Any, ...], f: np.ndarray, estimator: tuple[Any, ...] | None
                ) -> tuple[int, np.ndarray]:
    """:func:`_apply` of step i with a law's forces ``f`` (m,) made in Python.

    ``seen``: :func:`stage_inputs`' state. The records as :func:`closed_loop_block` takes
    them; the estimator gets the committed step's command, or undoes the step's estimate;
    the law's own states are the caller's to keep or put back.
    """
    code, stepped = _apply(ControllerRecord(*controller), SupervisorRecord(*supervisor),
                           named_plant(plant), StepRows(*rows), BlockReferences(*references),
                           StepStage(*stage), i, i0, x, y, seen, applied, delivered,
                           command_bounds, f)
    if estimator is not None:
        if code == 0:
            _commanded(estimator, StepRows(*rows).u[i])
        else:
            _abandoned(estimator)
    return code, stepped


@kernel
def stage_abandon(estimator: tuple[Any, ...]) -> None:
    """The estimate of a step whose law in Python made no force undone."""
    _abandoned(estimator)


@inline_kernel
def _record_row(r: StepRows, i: int, refs: BlockReferences, x: np.ndarray, y: np.ndarray,
                seen: np.ndarray, applied: np.ndarray, delivered: np.ndarray,
                out: ControlStep) -> None:
    """Row i of the rows: the step's states, efforts before it, references and command.

    The states: the true one ``x``, the reading ``y`` and the one the controller took.
    """
    n_t = applied.shape[0] - (x.shape[0] - POSE_SIZE - TWIST_SIZE) // 2
    r.x[i] = y
    r.truth[i] = x
    r.estimate[i] = seen
    r.effort[i] = applied[n_t:]
    r.true_effort[i] = delivered[n_t:]
    if refs.head.shape[2] == r.head_ref.shape[2]:               # the recorded channels
        r.head_ref[i] = refs.head[i]
    if refs.joints.shape[2] == r.joint_ref.shape[2]:
        r.joint_ref[i] = refs.joints[i]
    if refs.sigma.shape[2] == r.sigma_ref.shape[2]:
        r.sigma_ref[i] = refs.sigma[i]
    r.e[i] = out.e
    r.e_dot[i] = out.e_dot
    r.sigma[i] = out.sigma
    r.sigma_dot[i] = out.sigma_dot
    r.u[i] = out.u
    allocation_into(r.allocation[i], out.residual, float(out.saturated),
                    float(STATUS_INSIDE if out.inside else STATUS_EXCEEDS), 1.0)


class StepBlocks:
    """A run's blocks of steps (module docstring): the objects' records and their rows.

    A built-in law's block is one compiled call (:func:`closed_loop_block`). A law in
    Python (a plugin's, :attr:`OSFController.path
    <eely_osf_controller.controller.OSFController.path>` ``staged``) runs the same two
    halves of each step around its ``force`` (:func:`stage_inputs`, :func:`stage_apply`),
    its state put back from a copy at a step the block does not commit (the per-step path
    takes it again: a law keeps its state in :attr:`ControlLaw.state
    <eely_osf_controller.laws.ControlLaw.state>`).

    Parameters
    ----------
    loop, controller : the run's lockstep plant and controller.
    supervisor : its set-based supervisor's loop (switched); None for a task list without
        a set-based task.
    command_bounds : (n_u,) what the simulator accepts of ``|u_i|``.
    rows : the rows the blocks write (their length: the largest block).
    estimator : the run's state estimator (the controller and the supervisor take its
        estimate), or None (they take the readings).
    """

    def __init__(self, loop: LockstepPlant, controller: OSFController,
                 supervisor: SupervisorLoop | None, command_bounds: np.ndarray,
                 rows: StepRows, estimator: StateEstimator | None = None) -> None:
        if not self.applies(controller, supervisor):
            raise RunError("blocks: need the controller's compiled stages (built-in task "
                           "kinds, the fixed-damping DLS allocation), a constant current in "
                           "its model and the actuation index's switch (or no set-based "
                           "task)")
        self.loop = loop
        self.controller = controller
        self.supervisor = supervisor
        self.command_bounds = command_bounds
        self.rows = rows
        self._rows = plain(rows)
        self.steps = rows.x.shape[0]
        model = controller.model
        v_c, v_c_dot = model.current_arrays(0.0)
        plan = controller.plan
        assert plan is not None                          # applies() holds
        off = tuple(not t.set_based for t in controller.tasks)
        self._controller = plain(ControllerRecord(
            *model.packed, v_c, v_c_dot, controller.law.uses_model, plan,
            controller.active_pattern((True,) * len(off)), controller.active_pattern(off),
            controller.law.states, loop.plant.h))
        self._stage = step_stage(model.n_zeta, model.n_inputs, int(controller.offsets[-1]))
        self._stage_args = plain(self._stage)
        self._none = np.zeros((self.steps, 3, 0))     # the references of a channel not listed
        self.estimator = estimator
        self._estimator: tuple[Any, ...] = ()
        if estimator is not None:
            self._estimator = (tuple(estimator.plan), tuple(estimator.buffers),
                               tuple(estimator.work), tuple(estimate_snapshot(estimator.buffers)),
                               estimator.u_min, estimator.u_max)

    @staticmethod
    def applies(controller: OSFController, supervisor: SupervisorLoop | None) -> bool:
        """Whether blocks can run this controller (and supervisor).

        The compiled stages (:attr:`OSFController.path` ``compiled``, or ``staged`` for a
        law in Python), a constant current in the controller's model, and the set-based
        task (if any) the actuation index's alone, switched by ``supervisor`` (a task list
        with one needs it); not a law that takes the references' accelerations apart
        (:attr:`ControlLaw.uses_reference_acceleration
        <eely_osf_controller.laws.ControlLaw.uses_reference_acceleration>`).
        """
        if (controller.path == "general" or not controller.model.constant_current
                or controller.law.uses_reference_acceleration):
            return False
        if supervisor is None:
            return not controller.set_based
        return (controller.set_based == supervisor.names == ("sigma",)
                and not supervisor.supervisor.smooth and not controller.smooth)

    def run(self, count: int, references: Mapping[str, np.ndarray], first: int,
            k: int = 0) -> int:
        """Up to ``count`` steps from the plant's state; how many were committed.

        ``references``: channel -> (>= first + count, 3, n), the steps' rows from ``first``;
        ``k``: the run's index of the first step (the estimator's). The plant, the lockstep
        loop, the controller, the supervisor and the estimator are left as the per-step
        loop leaves them after those steps; :attr:`rows` holds them.
        """
        loop, ctrl, sup = self.loop, self.controller, self.supervisor
        plant = loop.plant
        steps, record, i0 = plant.record()
        count = min(count, steps)
        refs = tuple(self._none if references.get(kind) is None else references[kind][first:]
                     for kind in ("head", "joints", "sigma"))
        supervisor: tuple[Any, ...]
        if sup is None:
            supervisor = plain(SupervisorRecord(False, SwitchPlan(
                0.0, 0.0, np.zeros(1), 0.0, 0.0, 0.0, 0.0), np.zeros((3, 1)), False, True))
        else:
            own = sup.supervisor
            supervisor = plain(SupervisorRecord(True, own.plan, own.filter.state, sup.first,
                                                own.mode == MODE_FREE))
        args = (record, i0, refs, plant.x, plant.reading(), loop.applied, plant.delivered)
        estimator = None if self.estimator is None else (*self._estimator, k)
        if ctrl.path == "compiled":
            done, x, y = closed_loop_block(count, self._controller, supervisor, *args,
                                           self.command_bounds, self._rows, self._stage_args,
                                           estimator)
        else:
            done, x, y = self._staged(count, supervisor, estimator, *args)
        if done:
            r = self.rows
            plant.stepped(done, x, y, r.delivered[done - 1].copy())
            loop.commanded(r.u[done - 1].copy())
            ctrl.stepped(plant.stamp_ns - plant.h_ns, _limited(r.allocation[done - 1]))
            if sup is not None:
                sup.stepped(self._stage.free[0] != 0.0)
        return done

    def _staged(self, count: int, supervisor: tuple[Any, ...],
                estimator: tuple[Any, ...] | None, record: tuple[Any, ...], i0: int,
                refs: tuple[Any, ...], x: np.ndarray, y: np.ndarray, applied: np.ndarray,
                delivered: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
        """:func:`closed_loop_block` for a law in Python: its force between the halves.

        A step that the block does not commit (a state not finite, a command refused, a
        plant step that fails or leaves the bounds, a force the law cannot make) leaves
        the law's states and the estimate as they were: the per-step path takes it again
        and says why.
        """
        ctrl, st, r = self.controller, self._stage, self.rows
        law, rows, dt = ctrl.law, ctrl.pattern(tuple([True] * len(ctrl.tasks)))[0], ctrl.period
        none = (np.zeros((0, 0)), np.zeros(0))
        n_x = x.shape[0]
        limited = ctrl.limited
        for i in range(count):
            seen = stage_inputs(self._controller, supervisor, refs, i, y, self._stage_args,
                                estimator)
            if seen.shape[0] == 0:
                return i, x, y
            saved = law.states.copy()
            lam, jmn = (st.lam.copy(), st.jmn.copy()) if law.uses_model else none
            try:
                f = ctrl.force(LawInputs(rows, st.e.copy(), st.e_dot.copy(), st.h.copy(), lam,
                                         jmn, dt, limited))
            except Exception:  # noqa: BLE001 - the per-step path takes the step and raises
                law.states[:] = saved
                if estimator is not None:
                    stage_abandon(estimator)
                return i, x, y
            code, stepped = stage_apply(self._controller, supervisor, record, i0, refs, i, x,
                                        y, seen, applied, delivered, self.command_bounds,
                                        self._rows, self._stage_args, f, estimator)
            if code != 0:
                law.states[:] = saved
                return i, x, y
            supervisor = tuple(SupervisorRecord(*supervisor)._replace(   # restarted at most
                restart=False, free=self._stage.free[0] != 0.0))             # once
            applied, delivered = r.u[i], r.delivered[i]
            limited = _limited(r.allocation[i])
            x = stepped[:n_x].copy()
            y = stepped[n_x + applied.shape[0]:].copy()
        return count, x, y


def _limited(allocation: np.ndarray) -> bool:
    """Whether a row's allocation entries (``allocation_into``'s) say: not delivered whole."""
    return int(allocation[T.ALLOCATION_NAMES.index("status")]) in LIMITED_STATUSES
