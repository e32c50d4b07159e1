"""Blocks of closed-loop steps in one compiled call: the in-process runner's fast lane.

A step of the in-process loop calls three compiled kernels (the reference filter, the
controller's :func:`~eely_osf_controller.fused.supervised_law_step`, the plant's
:func:`~eely_model.integrators.checked_plant_step` or, in a world,
:func:`~eely_sim_node.world.world_step`) with Python between them: the loop objects'
bookkeeping, the calls' dispatch, the results' objects. That Python, and the caches it
leaves cold for the kernels, cost about as much as the kernels (issue 15).
:func:`supervised_block` and :func:`supervised_world_block` make the same kernel calls for
up to a block of steps in one call, on the same values in the same order, so their steps
are those of the per-step loop bit for bit; :class:`StepBlocks` then leaves the loop
objects as those steps would have (:func:`eely_bringup.runner.simulate` drives it).

A step is committed only when it is an ordinary one: a finite state, a command the
simulator accepts, a plant step within the loop's bounds. At any other step the block
puts the law's, the supervisor's (and in a world the actuators' and the sensors') states
back as they were before it and stops, and the runner takes that step on the per-step
path, which says what happened (an error, a rejected command, a divergence) as it always
did. In a world a block also ends where the plant needs its own step: a fault due, a new
block of the water or of the sensors.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from eely_bringup.errors import RunError
from eely_model.arrays import unpack_kernel_model
from eely_model.evaluation import evaluate_all
from eely_model.integrators import checked_plant_step
from eely_model.jit import inline_kernel, kernel
from eely_model.layout import POSE_SIZE, TWIST_SIZE
from eely_model.linalg import all_finite, all_within
from eely_osf_controller import OSFController, SetBasedSupervisor
from eely_osf_controller.fused import law_step, supervised_law_step
from eely_sim_node.lockstep import LockstepPlant
from eely_sim_node.world import depth_factor, world_step

ROW_SCALARS = 8
"""Scalars after the state and the controller's array in a row of the blocks' ``rows``:
residual, saturated, inside, sigma_dot, sigma, free, setpoint, sigma_rate."""


@inline_kernel
def _saved(control: tuple[Any, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Buffers for the law's states ``st0``, ``st1`` and the supervisor's filter state."""
    return control[19].copy(), control[20].copy(), control[4].copy()


@inline_kernel
def _control(control: tuple[Any, ...], x: np.ndarray, head: np.ndarray,
             joints: np.ndarray, i: int, command_bounds: np.ndarray,
             saved: tuple[np.ndarray, np.ndarray, np.ndarray]
             ) -> tuple[bool, np.ndarray, tuple[Any, ...]]:
    """Step i's control at the (measured) state ``x``: ``(ok, u, results)``.

    The law's and the supervisor's states are kept in ``saved``, then
    :func:`~eely_osf_controller.fused.supervised_law_step` runs with ``control`` (its
    arguments but ``x``, ``restart`` and the references, in its order) and step i's
    references, then the simulator's check of ``u``. ``ok``: ``x`` was finite and the
    command passes; if not, the states are put back. ``results``: the kernel's.
    """
    (floats, ints, v_c, v_c_dot, sup_state, sup_omega, sup_lam, sup_delta, sup_h, sigma_min,
     sigma_max, kinds, offsets, law, g0, g1, g2, g3, g4, st0, st1, dt, pattern_off, rows_off,
     splits_off, k_dis_off, k_dis_all, damping, threshold, lower, upper, no_map) = control
    s0, s1, ss = saved
    s0[:] = st0
    s1[:] = st1
    ss[:, :] = sup_state
    res = supervised_law_step(
        floats, ints, x, v_c, v_c_dot, False, sup_state, sup_omega, sup_lam, sup_delta, sup_h,
        sigma_min, sigma_max, kinds, offsets, head[i, 0], head[i, 1], head[i, 2], joints[i, 0],
        joints[i, 1], joints[i, 2], law, g0, g1, g2, g3, g4, st0, st1, dt, pattern_off,
        rows_off, splits_off, k_dis_off, k_dis_all, damping, threshold, lower, upper, no_map)
    u = res[1][:command_bounds.shape[0]].copy()
    ok = res[0] and all_within(u, command_bounds)      # an empty u (x not finite) fails
    if not ok:
        _put_back(control, saved)
    return ok, u, res


@inline_kernel
def _put_back(control: tuple[Any, ...],
              saved: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    """The law's and the supervisor's states back as :func:`_control` kept them."""
    control[19][:] = saved[0]
    control[20][:] = saved[1]
    control[4][:, :] = saved[2]


@inline_kernel
def _fill_scalars(row: np.ndarray, j: int, residual: float, n_sat: int, inside: bool,
                  sigma_dot: float, sigma: float, free: bool, setpoint: float,
                  sigma_rate: float) -> int:
    """A row's :data:`ROW_SCALARS` scalars from ``row[j]`` on; their end."""
    row[j] = residual
    row[j + 1] = n_sat
    row[j + 2] = 1.0 if inside else 0.0
    row[j + 3] = sigma_dot
    row[j + 4] = sigma
    row[j + 5] = 1.0 if free else 0.0
    row[j + 6] = setpoint
    row[j + 7] = sigma_rate
    return j + ROW_SCALARS


@inline_kernel
def _fill_row(row: np.ndarray, x: np.ndarray, res: tuple[Any, ...]) -> int:
    """A committed step's row: ``x``, the controller's array and scalars; their end."""
    (_, out, residual, n_sat, inside, sigma_dot, sigma, free, setpoint, sigma_rate) = res
    n_x = x.shape[0]
    n_c = out.shape[0]
    row[:n_x] = x
    row[n_x:n_x + n_c] = out
    return _fill_scalars(row, n_x + n_c, residual, n_sat, inside, sigma_dot, sigma, free,
                         setpoint, sigma_rate)


@kernel
def supervised_block(count: int, control: tuple[Any, ...],
                     x: np.ndarray, head: np.ndarray, joints: np.ndarray,
                     plant_floats: np.ndarray, plant_ints: np.ndarray, h: float,
                     stage_v: np.ndarray, stage_dv: np.ndarray, bounds: np.ndarray,
                     command_bounds: np.ndarray, rows: np.ndarray) -> tuple[int, np.ndarray]:
    """Up to ``count`` closed-loop steps from the state ``x``: ``(done, x after them)``.

    Step i is :func:`~eely_osf_controller.fused.supervised_law_step` at ``x`` with
    the references ``head[i]``, ``joints[i]`` (each (3, n): value, rate, acceleration; n
    = 0 for a kind not in the list) and ``restart`` False, then the command check
    ``|u_j| <= command_bounds_j``, then
    :func:`~eely_model.integrators.checked_plant_step` with ``u`` held over ``h``. It is
    committed if ``x`` is finite, the command passes and the new state is within
    ``bounds``; else the law's states (``st0``, ``st1``) and the supervisor's filter
    (``sup_state``) are put back as before it and the block stops there (``done`` = i).

    Parameters
    ----------
    count : steps asked, at most ``rows.shape[0]``.
    control : the controller's arguments of
        :func:`~eely_osf_controller.fused.supervised_law_step` but ``x``, ``restart``
        and the references, in its order (32): what
        :meth:`~eely_osf_controller.controller.OSFController.supervised_arguments` gives,
        with ``dt`` [s], the control step.
    head, joints : (>= count, 3, n) the references of the steps.
    plant_floats, plant_ints : the plant model, packed. h : step [s].
    stage_v, stage_dv : (3, 3) the current at the stages (constant).
    bounds : (n_x,) the loop's state bounds. command_bounds : (n_u,) the command's.
    rows : (>= count, n_x + n_c + :data:`ROW_SCALARS`) out: row i the state of step i
        [x], the controller's array [u; tau; e; e_dot; sigma reference (3)], then
        residual, saturated, inside, sigma_dot, sigma, free, setpoint, sigma_rate.
    """
    saved = _saved(control)                  # the states before a step, to put back
    for i in range(count):
        ok, u, res = _control(control, x, head, joints, i, command_bounds, saved)
        if not ok:                           # the per-step path takes this step
            return i, x
        status, x_next, within = checked_plant_step(plant_floats, plant_ints, x, u, h,
                                                    stage_v, stage_dv, bounds)
        if status != 0 or not within:
            _put_back(control, saved)
            return i, x
        _fill_row(rows[i], x, res)
        x = x_next
    return count, x


@kernel
def unsupervised_block(count: int, control: tuple[Any, ...], x: np.ndarray, head: np.ndarray,
                       joints: np.ndarray, sig: np.ndarray, plant_floats: np.ndarray,
                       plant_ints: np.ndarray, h: float, stage_v: np.ndarray,
                       stage_dv: np.ndarray, bounds: np.ndarray, command_bounds: np.ndarray,
                       rows: np.ndarray) -> tuple[int, np.ndarray]:
    """:func:`supervised_block` for a task list without a set-based task.

    Step i is the controller model's evaluation at ``x`` (with the rates and the bias
    terms for the PID only, as :meth:`OSFController.evaluate
    <eely_osf_controller.controller.OSFController.evaluate>`), then
    :func:`~eely_osf_controller.fused.law_step`
    with every task on, the references ``head[i]``, ``joints[i]`` and ``sig[i]`` (an
    equality sigma task's, (3, 1); (3, 0) without one), then the command's check and the
    plant's step. ``control``: what
    :meth:`~eely_osf_controller.controller.OSFController.unsupervised_arguments` gives, then
    ``dt`` [s]. A step is committed as in :func:`supervised_block` (a state that is not
    finite stops the block before anything is advanced); ``rows`` as there, with the sigma
    reference and the supervisor's fields (free, setpoint, sigma_rate) 0.
    """
    (floats, ints, v_c, v_c_dot, kinds, offsets, sigma_task, law, g0, g1, g2, g3, g4, st0,
     st1, pattern, rows_on, splits_on, k_dis_on, k_dis_all, damping, threshold, lower, upper,
     no_map, dt) = control
    km = unpack_kernel_model(floats, ints)
    z0 = POSE_SIZE + ints[0] - 1
    n_x = x.shape[0]
    s0 = st0.copy()                          # the law's states before a step, to put back
    s1 = st1.copy()
    for i in range(count):
        if not all_finite(x):                # the per-step path says what is wrong
            return i, x
        s0[:] = st0
        s1[:] = st1
        m, c_zeta, d_zeta, g, b, sigma, j_sigma, j_sigma_dot, j_h, j_h_dot, t_h, r_h = \
            evaluate_all(km, x, v_c, v_c_dot, law == 0)
        sv, sr, sa = (sig[i, 0, 0], sig[i, 1, 0], sig[i, 2, 0]) if sigma_task else (
            0.0, 0.0, 0.0)
        u, tau, e, e_dot, residual, n_sat, inside, sigma_dot = law_step(
            kinds, offsets, x[z0:], x[POSE_SIZE:z0], x[z0 + TWIST_SIZE:], t_h, r_h, j_h,
            j_h_dot, sigma, j_sigma, j_sigma_dot, sigma_task, head[i, 0], head[i, 1],
            head[i, 2], joints[i, 0], joints[i, 1], joints[i, 2], sv, sr, sa, law, g0, g1, g2,
            g3, g4, st0, st1, dt, m, c_zeta + d_zeta + g, pattern, rows_on, splits_on,
            k_dis_on, k_dis_all, b, damping, threshold, lower, upper, no_map)
        ok = all_within(u, command_bounds)
        if ok:
            status, x_next, within = checked_plant_step(plant_floats, plant_ints, x, u, h,
                                                        stage_v, stage_dv, bounds)
            ok = status == 0 and within
        if not ok:
            st0[:] = s0
            st1[:] = s1
            return i, x
        row = rows[i]
        row[:n_x] = x
        j = n_x
        for part in (u, tau, e, e_dot):
            row[j:j + part.shape[0]] = part
            j += part.shape[0]
        row[j:j + 3] = 0.0                   # no sigma reference from a supervisor
        _fill_scalars(row, j + 3, residual, n_sat, inside, sigma_dot, sigma, False, 0.0, 0.0)
        x = x_next
    return count, x


@kernel
def supervised_world_block(count: int, control: tuple[Any, ...],
                           y: np.ndarray, head: np.ndarray, joints: np.ndarray,
                           x: np.ndarray, plant_floats: np.ndarray, plant_ints: np.ndarray,
                           h: float, stage_v: np.ndarray, stage_dv: np.ndarray, i0: int,
                           flowing: bool, gradient: float, reference_depth: float,
                           f_still: float, table: np.ndarray, setting: np.ndarray,
                           thrust: np.ndarray, stuck: np.ndarray, q_held: np.ndarray,
                           q0: int, qd0: int, errors: np.ndarray, rotations: np.ndarray,
                           row0: int, slot0: int, sensed: bool, history: np.ndarray,
                           taken: np.ndarray, sensing: np.ndarray, bounds: np.ndarray,
                           command_bounds: np.ndarray, rows: np.ndarray
                           ) -> tuple[int, np.ndarray, np.ndarray]:
    """:func:`supervised_block` in the plant's world: ``(done, x, y)`` after the steps.

    The controller sees the measured state ``y`` (step 0's: the sensors' reading of the
    true state ``x``); the plant's step is :func:`~eely_sim_node.world.world_step`, as
    :meth:`Plant.advance <eely_sim_node.plant.Plant.advance>` calls it at step ``k0 + i``.
    The caller keeps the block inside one block of the water and of the sensors and
    before the next fault, so these arguments are fixed but for the step's indices:

    - the water: ``stage_v``, ``stage_dv`` the block's stages, ``i0 + i`` the step's row
      when ``flowing`` (else row ``i0`` and the factor ``f_still``), the depth factor
      :func:`~eely_sim_node.world.depth_factor` at the true depth z, as
      :meth:`WorldCurrent.stage_block <eely_sim_node.world.WorldCurrent.stage_block>`
      forms it;
    - the sensors: the next step's row ``row0 + i`` and history slot ``(slot0 + i) mod
      depth`` when ``sensed`` (else row and slot 0, the unsensed arguments).

    ``table``, ``setting``, ``thrust`` the actuators (``thrust`` advanced in place),
    ``stuck``, ``q_held``, ``q0``, ``qd0`` the brakes, ``errors`` ... ``sensing`` the
    sensors' (``history`` advanced in place): :func:`~eely_sim_node.world.world_step`'s.
    A step is committed as in :func:`supervised_block`; one that is not leaves ``thrust``
    and ``history`` as before it too. ``rows`` (>= count, 2 n_x + n_c + ROW_SCALARS +
    n_u): row i is :func:`supervised_block`'s row with the measured state, then the true
    state of step i and what the actuators delivered over it. ``x``, ``y``: the true
    state after the last step done and its reading.
    """
    n_x = x.shape[0]
    n_u = command_bounds.shape[0]
    depth = history.shape[0]
    saved = _saved(control)                  # the states before a step, to put back
    sf = thrust.copy()
    sh = history[0].copy()                   # the one history row a step writes (sense)
    for i in range(count):
        ok, u, res = _control(control, y, head, joints, i, command_bounds, saved)
        if not ok:                           # the per-step path takes this step
            return i, x, y
        if flowing:
            f = depth_factor(gradient, reference_depth, x[2])
            c = i0 + i
        else:
            f = f_still
            c = i0
        row = row0 + i if sensed else 0
        slot = (slot0 + i) % depth if sensed else 0
        sf[:] = thrust
        sh[:] = history[slot]
        status, stepped, within = world_step(
            plant_floats, plant_ints, x, u, h, stage_v, stage_dv, c, f, table, setting, thrust,
            stuck, q_held, q0, qd0, errors, rotations, row, slot, history, taken, sensing,
            bounds)
        if status != 0 or not within:
            thrust[:] = sf
            history[slot] = sh
            _put_back(control, saved)
            return i, x, y
        line = rows[i]
        j = _fill_row(line, y, res)
        line[j:j + n_x] = x
        line[j + n_x:j + n_x + n_u] = stepped[n_x:n_x + n_u]
        x = stepped[:n_x].copy()
        y = stepped[n_x + n_u:].copy()
    return count, x, y


class StepBlocks:
    """A run's blocks of steps (module docstring): the kernels' arguments and their rows.

    Parameters
    ----------
    plant, controller : the run's lockstep plant and controller.
    supervisor : its set-based supervisor; None for a task list without a set-based task
        (:meth:`applies` must hold).
    command_bounds : (n_u,) what the simulator accepts of ``|u_i|``.
    steps : the largest block [steps].
    """

    def __init__(self, plant: LockstepPlant, controller: OSFController,
                 supervisor: SetBasedSupervisor | None, command_bounds: np.ndarray,
                 steps: int) -> None:
        if not self.applies(plant, controller, supervisor):
            raise RunError("blocks: need a constant current in the plant's and the "
                           "controller's models, the controller's compiled path (the "
                           "fixed-damping DLS allocation) and a switched set-based task "
                           "(without one, a perfect world)")
        self.loop = plant
        self.controller = controller
        self.supervisor = supervisor
        self.command_bounds = command_bounds
        self.steps = int(steps)
        self.world = plant.plant.world is not None
        model = plant.plant.model
        n_x, n_u, n_e = model.n_state, model.n_inputs, int(controller.offsets[-1])
        parts = [n_x, n_u, model.n_zeta, n_e, n_e, 3, ROW_SCALARS]
        if self.world:
            parts += [n_x, n_u]
        self.cut = np.cumsum(parts).tolist()
        """Where a row's parts end: the (measured) state, u, tau, e, e_dot, the sigma
        reference, the scalars; in a world the true state and the delivery."""
        self.rows = np.empty((self.steps, self.cut[-1]))
        """Row i: step i of the last block (the kernels' ``rows``)."""
        self.applied_before = plant.applied
        """The command applied over the step before the last block's first."""
        self.delivered_before = plant.plant.delivered
        """What the actuators delivered over that step."""
        self._none = np.zeros((self.steps, 3, 0))     # the references of a kind not listed

    @staticmethod
    def applies(plant: LockstepPlant, controller: OSFController,
                supervisor: SetBasedSupervisor | None) -> bool:
        """Whether blocks can run this loop.

        A constant current in both models (in a world the water is the world's) and the
        controller's
        :meth:`~eely_osf_controller.controller.OSFController.supervised_arguments` with
        ``supervisor``; without one, a perfect world and
        :meth:`~eely_osf_controller.controller.OSFController.unsupervised_arguments`.
        """
        if not (plant.plant.model.constant_current and controller.model.constant_current):
            return False
        if supervisor is not None:
            return controller.fuses_with(supervisor)
        return (plant.plant.world is None and controller.fused
                and not any(t.set_based for t in controller.tasks))

    def run(self, count: int, references: Mapping[str, np.ndarray], first: int,
            dt: float) -> int:
        """Up to ``count`` steps from the plant's state; how many were committed.

        ``references``: kind -> (>= first + count, 3, n), the steps' rows from ``first``.
        The plant, the lockstep loop, the controller and the supervisor are left as the
        per-step loop leaves them after those steps; :attr:`rows` holds them. In a world
        the block also ends where the plant needs its own step (:meth:`Plant.
        block_arguments <eely_sim_node.plant.Plant.block_arguments>`).
        """
        loop, ctrl, sup = self.loop, self.controller, self.supervisor
        plant = loop.plant
        model = plant.model
        self.applied_before = loop.applied
        self.delivered_before = plant.delivered
        head, joints, sig = (self._none if references.get(kind) is None else
                             references[kind][first:] for kind in ("head", "joints", "sigma"))
        refs = (head, joints)
        c = self.cut
        if sup is None:                                            # no set-based task
            v, dv = model.stage_currents(0.0, plant.h)
            done, x = unsupervised_block(count, (*ctrl.unsupervised_arguments(), dt), plant.x,
                                         head, joints, sig, *model.packed, plant.h, v, dv,
                                         plant.bounds, self.command_bounds, self.rows)
            if done:
                self._advanced(done, x)
                ctrl.unsupervised_done(plant.stamp_ns - plant.h_ns)
            return done
        before, after = ctrl.supervised_arguments(sup)
        control = (*before, *after[:8], dt, *after[8:])
        if self.world:
            count, y, world = plant.block_arguments(count)
            if count == 0:
                return 0
            args: tuple[Any, ...] = (count, control, y, *refs, plant.x, *world,
                                     self.command_bounds, self.rows)
            done, x, y = supervised_world_block(*args)
            if done:
                plant.blocked(done, x, y, self.rows[done - 1, c[7]:c[8]].copy())
                self._commanded(done)
        else:
            v, dv = model.stage_currents(0.0, plant.h)
            done, x = supervised_block(count, control, plant.x, *refs, *model.packed,
                                       plant.h, v, dv, plant.bounds, self.command_bounds,
                                       self.rows)
            if done:
                self._advanced(done, x)
        if done:
            ctrl.supervised_done(plant.stamp_ns - plant.h_ns, sup,
                                 bool(self.rows[done - 1, c[5] + 5]))
        return done

    def _advanced(self, done: int, x: np.ndarray) -> None:
        """The perfect world's plant after ``done`` steps to ``x`` (:meth:`Plant.advance`)."""
        plant = self.loop.plant
        plant.x, plant.within = x, True
        plant.delivered = self.rows[done - 1, self.cut[0]:self.cut[1]].copy()
        plant.k += done
        self._commanded(done)

    def _commanded(self, done: int) -> None:
        """The lockstep loop after ``done`` valid commands (:meth:`LockstepPlant.command`)."""
        loop = self.loop
        u = self.rows[done - 1, self.cut[0]:self.cut[1]].copy()
        loop.applied = loop.last_valid = u
        loop.finished = loop.plant.k >= loop.steps
