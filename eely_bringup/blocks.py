"""Blocks of closed-loop steps in one compiled call: the in-process runner's loop.

A step of the closed loop is the controller model's evaluation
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
stops before it, nothing of it advanced, and the runner takes that step on the per-step
path, which says what happened (an error, a rejected command, a divergence). A block also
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
from eely_msgs_py.messages import StepRows, allocation_into, supervisor_into
from eely_osf_controller import OSFController
from eely_osf_controller.allocation import STATUS_EXCEEDS, STATUS_INSIDE
from eely_osf_controller.loop import SupervisorLoop
from eely_osf_controller.step import (
    ActivePattern,
    ControlPlan,
    ControlStep,
    StepReferences,
    plan_step,
)
from eely_osf_controller.supervisor import MODE_ACTIVE, MODE_FREE, SwitchPlan, switched_step
from eely_sim_node.lockstep import LockstepPlant
from eely_sim_node.world import named_plant, plain, plant_step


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
    first, where the filter starts at the measured sigma.
    """

    on: bool
    plan: SwitchPlan
    state: np.ndarray
    restart: bool


class BlockReferences(NamedTuple):
    """The scheduled references of a block's steps: (>= count, 3, n) per channel.

    ``head`` (.., 3, 6), ``joints`` (.., 3, n_q), ``sigma`` (.., 3, 1) for an equality sigma
    task; n = 0 for a channel the task list does not schedule.
    """

    head: np.ndarray
    joints: np.ndarray
    sigma: np.ndarray


@kernel
def closed_loop_block(count: int, controller: tuple[Any, ...], supervisor: tuple[Any, ...],
                      plant: tuple[Any, ...], i0: int, references: tuple[Any, ...],
                      x: np.ndarray, y: np.ndarray, applied: np.ndarray,
                      delivered: np.ndarray, command_bounds: np.ndarray,
                      rows: tuple[Any, ...]) -> tuple[int, np.ndarray, np.ndarray, bool]:
    """Up to ``count`` closed-loop steps: ``(done, x, y, free)`` after them.

    Step i: the controller model's evaluation at the measured state ``y``, the
    supervisor's step (sigma and its rate ``(d sigma/dq) q_dot`` [5.14] from that
    evaluation), the control step with the step's references, the check
    ``|u_j| <= command_bounds_j``, then the plant's step ``i0 + i`` of its record from the
    true state ``x``. It is committed (the law's and the filter's states advanced, row i
    of ``rows`` written) if ``y`` is finite, the command passes and the new state is
    within the plant's bounds; else the block stops there (``done`` = i).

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
    rows : a :class:`~eely_msgs_py.messages.StepRows` (all of them plain tuples), written.

    Returns ``free``: the supervisor's decision at the last committed step.
    """
    c = ControllerRecord(*controller)
    plan = ControlPlan(*c.plan)
    all_on = ActivePattern(*c.all_on)
    off = ActivePattern(*c.free)
    s = SupervisorRecord(*supervisor)
    switch = SwitchPlan(*s.plan)
    p = named_plant(plant)
    refs = BlockReferences(*references)
    r = StepRows(*rows)
    km = unpack_kernel_model(c.floats, c.ints)
    n_x = x.shape[0]
    n_u = command_bounds.shape[0]
    n_q = (n_x - POSE_SIZE - TWIST_SIZE) // 2
    n_t = n_u - n_q
    qd0 = POSE_SIZE + n_q + TWIST_SIZE
    free = True
    restart = s.restart
    setpoint = sigma_rate = 0.0
    for i in range(count):
        if not all_finite(y):                # the per-step path says what is wrong
            return i, x, y, free
        ev = ModelEvaluation(*evaluate_all(km, y, c.v_c, c.v_c_dot, c.rates))
        sref = refs.sigma[i]
        active = all_on
        filt = s.state
        if s.on:                             # the supervisor's step on this evaluation
            free, setpoint, sigma_rate, sref, filt = _switch(switch, s.state, restart, ev,
                                                             y[qd0:])
            active = off if free else all_on
        step_refs = StepReferences(refs.head[i, 0], refs.head[i, 1], refs.head[i, 2],
                                   refs.joints[i, 0], refs.joints[i, 1], refs.joints[i, 2],
                                   sref[0], sref[1], sref[2])
        out, states = plan_step(plan, active, c.states, ev, y, step_refs, c.dt)
        if not all_within(out.u, command_bounds):
            return i, x, y, free
        status, stepped, within = plant_step(p, i0 + i, x, out.u)
        if status != 0 or not within:
            return i, x, y, free
        c.states[:] = states                 # committed: each state advances
        if s.on:
            s.state[:] = filt
            restart = False
            supervisor_into(r.supervisor[i], float(MODE_FREE if free else MODE_ACTIVE),
                            setpoint, ev.sigma, sigma_rate, sref[0, 0], sref[1, 0],
                            sref[2, 0], 0.0 if free else 1.0)
        _record_row(r, i, refs, x, y, applied, delivered, n_t, out)
        applied = out.u
        delivered = stepped[n_x:n_x + n_u]
        r.delivered[i] = delivered
        x = stepped[:n_x].copy()
        y = stepped[n_x + n_u:].copy()
    return count, x, y, free


@inline_kernel
def _switch(plan: SwitchPlan, state: np.ndarray, restart: bool, ev: ModelEvaluation,
            q_dot: np.ndarray) -> tuple[bool, float, float, np.ndarray, np.ndarray]:
    """The switched supervisor's step on the evaluation ``ev``.

    ``(free, setpoint, sigma_rate, reference (3, 1), filter state after)``: sigma's rate
    ``(d sigma/dq) q_dot`` [5.14], then the switch and the filter
    (:func:`~eely_osf_controller.supervisor.switched_step`) from ``state`` (3, 1), or on
    the run's first step (``restart``) from rest at the measured sigma.
    """
    filt = state
    if restart:                              # the filter starts at the first measured sigma
        filt = np.zeros((3, 1))
        filt[0, 0] = ev.sigma
        filt[1, 0] = ev.sigma
    sigma_rate = dot(ev.J_sigma[6:], q_dot)                               # [5.14]
    free, setpoint, ref, after = switched_step(plan, filt, ev.sigma, sigma_rate)
    return free, setpoint, sigma_rate, ref, after


@inline_kernel
def _record_row(r: StepRows, i: int, refs: BlockReferences, x: np.ndarray, y: np.ndarray,
                applied: np.ndarray, delivered: np.ndarray, n_t: int, out: ControlStep) -> None:
    """Row i of the rows: the step's states, efforts before it, references and command."""
    r.x[i] = y
    r.truth[i] = x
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

    Parameters
    ----------
    loop, controller : the run's lockstep plant and controller.
    supervisor : its set-based supervisor's loop (switched); None for a task list without
        a set-based task.
    command_bounds : (n_u,) what the simulator accepts of ``|u_i|``.
    rows : the rows the blocks write (their length: the largest block).
    """

    def __init__(self, loop: LockstepPlant, controller: OSFController,
                 supervisor: SupervisorLoop | None, command_bounds: np.ndarray,
                 rows: StepRows) -> None:
        if not self.applies(controller, supervisor):
            raise RunError("blocks: need the controller's compiled step (a built-in law on "
                           "built-in tasks, the fixed-damping DLS allocation), a constant "
                           "current in its model and a switched set-based task")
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
        self._none = np.zeros((self.steps, 3, 0))     # the references of a channel not listed
        self.free = True
        """The supervisor's decision at the last step of the last block."""

    @staticmethod
    def applies(controller: OSFController, supervisor: SupervisorLoop | None) -> bool:
        """Whether blocks can run this controller (and supervisor).

        The compiled step (:attr:`OSFController.path` ``compiled``), a constant current in
        the controller's model, and the set-based task (if any) switched by ``supervisor``
        (a task list with one needs it).
        """
        if controller.path != "compiled" or not controller.model.constant_current:
            return False
        if supervisor is None:
            return not controller.set_based
        return (controller.set_based == supervisor.names == ("sigma",)
                and not supervisor.supervisor.smooth and not controller.smooth)

    def run(self, count: int, references: Mapping[str, np.ndarray], first: int) -> int:
        """Up to ``count`` steps from the plant's state; how many were committed.

        ``references``: channel -> (>= first + count, 3, n), the steps' rows from ``first``.
        The plant, the lockstep loop, the controller and the supervisor are left as the
        per-step loop leaves them after those steps; :attr:`rows` holds them.
        """
        loop, ctrl, sup = self.loop, self.controller, self.supervisor
        plant = loop.plant
        steps, record, i0 = plant.record()
        count = min(count, steps)
        refs = tuple(self._none if references.get(kind) is None else references[kind][first:]
                     for kind in ("head", "joints", "sigma"))
        supervisor: tuple[Any, ...]
        if sup is None:
            supervisor = (False, (0.0, 0.0, np.zeros(1), 0.0, 0.0, 0.0), np.zeros((3, 1)),
                          False)
        else:
            own = sup.supervisor
            supervisor = (True, tuple(own.plan), own.filter.state, sup.first)
        done, x, y, free = closed_loop_block(
            count, self._controller, supervisor, record, i0, refs, plant.x, plant.reading(),
            loop.applied, plant.delivered, self.command_bounds, self._rows)
        if done:
            r = self.rows
            plant.stepped(done, x, y, r.delivered[done - 1].copy())
            loop.commanded(r.u[done - 1].copy())
            ctrl.stepped(plant.stamp_ns - plant.h_ns)
            if sup is not None:
                sup.stepped(free)
            self.free = free
        return done
