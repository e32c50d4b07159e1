"""Blocks of closed-loop steps in one compiled call: the in-process runner's fast lane.

A step of the in-process loop calls three compiled kernels (the reference filter, the
controller's :func:`~eely_osf_controller.fused.supervised_sliding_step`, the plant's
:func:`~eely_model.integrators.checked_plant_step`) with Python between them: the loop
objects' bookkeeping, the calls' dispatch, the results' objects. In a perfect world that
Python, and the caches it leaves cold for the kernels, cost about as much as the kernels.
:func:`supervised_block` makes the same two kernel calls for up to a block of steps in one
call, on the same values in the same order, so its steps are those of the per-step loop
bit for bit; the runner then leaves the loop objects as those steps would have
(:func:`eely_bringup.runner.simulate`).

A step is committed only when it is an ordinary one: a finite state, a command the
simulator accepts, a plant step within the loop's bounds. At any other step the block
puts the law's and the supervisor's states back as they were before it and stops, and the
runner takes that step on the per-step path, which says what happened (an error, a
rejected command, a divergence) as it always did.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from eely_bringup.errors import RunError
from eely_model.integrators import checked_plant_step
from eely_model.jit import inline_kernel, kernel
from eely_model.linalg import all_within
from eely_osf_controller import OSFController, SetBasedSupervisor
from eely_osf_controller.fused import supervised_sliding_step
from eely_sim_node.lockstep import LockstepPlant
from eely_sim_node.world import world_step

ROW_SCALARS = 8
"""Scalars after ``x`` and the controller's array in a row of :func:`supervised_block`:
residual, saturated, inside, sigma_dot, sigma, free, setpoint, sigma_rate."""


@inline_kernel
def _put_back(st0: np.ndarray, st1: np.ndarray, sup_state: np.ndarray, s0: np.ndarray,
              s1: np.ndarray, ss: np.ndarray) -> None:
    """The law's and the supervisor's states back as they were before the step."""
    st0[:] = s0
    st1[:] = s1
    sup_state[:, :] = ss


@inline_kernel
def _fill_row(row: np.ndarray, x: np.ndarray, out: np.ndarray, residual: float, n_sat: int,
              inside: bool, sigma_dot: float, sigma: float, free: bool, setpoint: float,
              sigma_rate: float) -> int:
    """A committed step's row: ``x``, the controller's array, the scalars; their end."""
    n_x = x.shape[0]
    n_c = out.shape[0]
    row[:n_x] = x
    row[n_x:n_x + n_c] = out
    j = n_x + n_c
    row[j] = residual
    row[j + 1] = n_sat
    row[j + 2] = 1.0 if inside else 0.0
    row[j + 3] = sigma_dot
    row[j + 4] = sigma
    row[j + 5] = 1.0 if free else 0.0
    row[j + 6] = setpoint
    row[j + 7] = sigma_rate
    return j + ROW_SCALARS


@kernel
def supervised_block(count: int, floats: np.ndarray, ints: np.ndarray, x: np.ndarray,
                     v_c: np.ndarray, v_c_dot: np.ndarray, sup_state: np.ndarray,
                     sup_omega: np.ndarray, sup_lam: float, sup_delta: float, sup_h: float,
                     sigma_min: float, sigma_max: float, kinds: np.ndarray,
                     offsets: np.ndarray, head: np.ndarray, joints: np.ndarray, law: int,
                     g0: np.ndarray, g1: np.ndarray, g2: np.ndarray, g3: np.ndarray,
                     g4: np.ndarray, st0: np.ndarray, st1: np.ndarray, dt: float,
                     pattern_off: int, rows_off: np.ndarray, splits_off: np.ndarray,
                     k_dis_off: np.ndarray, k_dis_all: np.ndarray, damping: float,
                     threshold: float, lower: np.ndarray, upper: np.ndarray,
                     no_map: np.ndarray, plant_floats: np.ndarray, plant_ints: np.ndarray,
                     h: float, stage_v: np.ndarray, stage_dv: np.ndarray,
                     bounds: np.ndarray, command_bounds: np.ndarray, rows: np.ndarray
                     ) -> tuple[int, np.ndarray]:
    """Up to ``count`` closed-loop steps from the state ``x``: ``(done, x after them)``.

    Step i is :func:`~eely_osf_controller.fused.supervised_sliding_step` at ``x`` with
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
    floats ... offsets, law ... no_map : the controller's arguments, as
        :meth:`~eely_osf_controller.controller.OSFController.supervised_arguments` gives
        them (``dt`` [s]: the control step, the stamps' difference).
    head, joints : (>= count, 3, n) the references of the steps.
    plant_floats, plant_ints : the plant model, packed. h : step [s].
    stage_v, stage_dv : (3, 3) the current at the stages (constant).
    bounds : (n_x,) the loop's state bounds. command_bounds : (n_u,) the command's.
    rows : (>= count, n_x + n_c + :data:`ROW_SCALARS`) out: row i the state of step i
        [x], the controller's array [u; tau; e; e_dot; sigma reference (3)], then
        residual, saturated, inside, sigma_dot, sigma, free, setpoint, sigma_rate.
    """
    s0 = st0.copy()                          # the states before the step, to put back
    s1 = st1.copy()
    ss = sup_state.copy()
    for i in range(count):
        s0[:] = st0
        s1[:] = st1
        ss[:, :] = sup_state
        (finite, out, residual, n_sat, inside, sigma_dot, sigma, free, setpoint,
         sigma_rate) = supervised_sliding_step(
            floats, ints, x, v_c, v_c_dot, False, sup_state, sup_omega, sup_lam, sup_delta,
            sup_h, sigma_min, sigma_max, kinds, offsets, head[i, 0], head[i, 1], head[i, 2],
            joints[i, 0], joints[i, 1], joints[i, 2], law, g0, g1, g2, g3, g4, st0, st1, dt,
            pattern_off, rows_off, splits_off, k_dis_off, k_dis_all, damping, threshold,
            lower, upper, no_map)
        if not finite:                       # the per-step path takes this step
            _put_back(st0, st1, sup_state, s0, s1, ss)
            return i, x
        u = out[:command_bounds.shape[0]].copy()
        if not all_within(u, command_bounds):
            _put_back(st0, st1, sup_state, s0, s1, ss)
            return i, x
        status, x_next, within = checked_plant_step(plant_floats, plant_ints, x, u, h,
                                                    stage_v, stage_dv, bounds)
        if status != 0 or not within:
            _put_back(st0, st1, sup_state, s0, s1, ss)
            return i, x
        _fill_row(rows[i], x, out, residual, n_sat, inside, sigma_dot, sigma, free, setpoint,
                  sigma_rate)
        x = x_next
    return count, x


@kernel
def supervised_world_block(count: int, floats: np.ndarray, ints: np.ndarray, y: np.ndarray,
                           v_c: np.ndarray, v_c_dot: np.ndarray, sup_state: np.ndarray,
                           sup_omega: np.ndarray, sup_lam: float, sup_delta: float,
                           sup_h: float, sigma_min: float, sigma_max: float,
                           kinds: np.ndarray, offsets: np.ndarray, head: np.ndarray,
                           joints: np.ndarray, law: int, g0: np.ndarray, g1: np.ndarray,
                           g2: np.ndarray, g3: np.ndarray, g4: np.ndarray, st0: np.ndarray,
                           st1: np.ndarray, dt: float, pattern_off: int,
                           rows_off: np.ndarray, splits_off: np.ndarray,
                           k_dis_off: np.ndarray, k_dis_all: np.ndarray, damping: float,
                           threshold: float, lower: np.ndarray, upper: np.ndarray,
                           no_map: np.ndarray, x: np.ndarray, plant_floats: np.ndarray,
                           plant_ints: np.ndarray, h: float, stage_v: np.ndarray,
                           stage_dv: np.ndarray, i0: int, flowing: bool, gradient: float,
                           reference_depth: float, f_still: float, table: np.ndarray,
                           setting: np.ndarray, thrust: np.ndarray, stuck: np.ndarray,
                           q_held: np.ndarray, q0: int, qd0: int, errors: np.ndarray,
                           rotations: np.ndarray, row0: int, slot0: int, sensed: bool,
                           history: np.ndarray, taken: np.ndarray, sensing: np.ndarray,
                           bounds: np.ndarray, command_bounds: np.ndarray, rows: np.ndarray
                           ) -> tuple[int, np.ndarray, np.ndarray]:
    """:func:`supervised_block` in the plant's world: ``(done, x, y)`` after the steps.

    The controller sees the measured state ``y`` (step 0's: the sensors' reading of the
    true state ``x``); the plant's step is :func:`~eely_sim_node.world.world_step`, as
    :meth:`Plant.advance <eely_sim_node.plant.Plant.advance>` calls it at step ``k0 + i``.
    The caller keeps the block inside one block of the water and of the sensors and
    before the next fault, so these arguments are fixed but for the step's indices:

    - the water: ``stage_v``, ``stage_dv`` the block's stages, ``i0 + i`` the step's row
      when ``flowing`` (else row ``i0`` and the factor ``f_still``), the depth factor
      ``max(0, 1 + gradient (z - reference_depth))`` at the true depth z (1 without a
      gradient), as :meth:`WorldCurrent.stage_block <eely_sim_node.world.WorldCurrent.
      stage_block>` forms it;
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
    s0 = st0.copy()                          # the states before the step, to put back
    s1 = st1.copy()
    ss = sup_state.copy()
    sf = thrust.copy()
    sh = history.copy()
    for i in range(count):
        s0[:] = st0
        s1[:] = st1
        ss[:, :] = sup_state
        sf[:] = thrust
        sh[:, :] = history
        (finite, out, residual, n_sat, inside, sigma_dot, sigma, free, setpoint,
         sigma_rate) = supervised_sliding_step(
            floats, ints, y, v_c, v_c_dot, False, sup_state, sup_omega, sup_lam, sup_delta,
            sup_h, sigma_min, sigma_max, kinds, offsets, head[i, 0], head[i, 1], head[i, 2],
            joints[i, 0], joints[i, 1], joints[i, 2], law, g0, g1, g2, g3, g4, st0, st1, dt,
            pattern_off, rows_off, splits_off, k_dis_off, k_dis_all, damping, threshold,
            lower, upper, no_map)
        if not finite:                       # the per-step path takes this step
            _put_back(st0, st1, sup_state, s0, s1, ss)
            return i, x, y
        u = out[:n_u].copy()
        if not all_within(u, command_bounds):
            _put_back(st0, st1, sup_state, s0, s1, ss)
            return i, x, y
        if flowing:
            z = x[2]
            f = 1.0
            if gradient != 0.0:
                f = 1.0 + gradient * (z - reference_depth)
                f = f if f > 0.0 else 0.0    # max(0.0, f), the same value
            c = i0 + i
        else:
            f = f_still
            c = i0
        row = row0 + i if sensed else 0
        slot = (slot0 + i) % depth if sensed else 0
        status, stepped, within = world_step(
            plant_floats, plant_ints, x, u, h, stage_v, stage_dv, c, f, table, setting, thrust,
            stuck, q_held, q0, qd0, errors, rotations, row, slot, history, taken, sensing,
            bounds)
        if status != 0 or not within:
            thrust[:] = sf
            history[:, :] = sh
            _put_back(st0, st1, sup_state, s0, s1, ss)
            return i, x, y
        line = rows[i]
        j = _fill_row(line, y, out, residual, n_sat, inside, sigma_dot, sigma, free,
                      setpoint, sigma_rate)
        line[j:j + n_x] = x
        line[j + n_x:j + n_x + n_u] = stepped[n_x:n_x + n_u]
        x = stepped[:n_x].copy()
        y = stepped[n_x + n_u:].copy()
    return count, x, y


class StepBlocks:
    """A run's blocks of steps (module docstring): the kernel's arguments and its rows.

    Parameters
    ----------
    plant, controller, supervisor : the run's lockstep plant, controller and set-based
        supervisor (:meth:`applies` must hold).
    command_bounds : (n_u,) what the simulator accepts of ``|u_i|``.
    steps : the largest block [steps].
    """

    def __init__(self, plant: LockstepPlant, controller: OSFController,
                 supervisor: SetBasedSupervisor, command_bounds: np.ndarray,
                 steps: int) -> None:
        if not self.applies(plant, controller, supervisor):
            raise RunError("blocks: need a constant current in the plant's and the "
                           "controller's models, a sliding-mode law on the compiled path "
                           "and a switched set-based task")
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
                supervisor: SetBasedSupervisor) -> bool:
        """Whether blocks can run this loop.

        A constant current in the plant's model (in a world the water is the world's) and
        the controller's
        :meth:`~eely_osf_controller.controller.OSFController.supervised_arguments`.
        """
        return (plant.plant.model.constant_current and controller.model.constant_current
                and controller.fuses_with(supervisor))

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
        before, after = ctrl.supervised_arguments(sup)
        self.applied_before = loop.applied
        self.delivered_before = plant.delivered
        head = references.get("head")
        joints = references.get("joints")
        refs = (self._none if head is None else head[first:],
                self._none if joints is None else joints[first:])
        c = self.cut
        if self.world:
            count, y, world = plant.block_arguments(count)
            if count == 0:
                return 0
            args = (count, *before[:2], y, *before[2:], *refs, *after[:8], dt, *after[8:],
                    plant.x, *world, self.command_bounds, self.rows)
            done, x, y = supervised_world_block(*args)
            if done:
                plant.blocked(done, x, y, self.rows[done - 1, c[7]:c[8]].copy())
        else:
            v, dv = model.stage_currents(0.0, plant.h)
            args = (count, *before[:2], plant.x, *before[2:], *refs, *after[:8], dt,
                    *after[8:], *model.packed, plant.h, v, dv, plant.bounds,
                    self.command_bounds, self.rows)
            done, x = supervised_block(*args)
            if done:                                               # Plant.advance
                plant.x, plant.within = x, True
                plant.delivered = self.rows[done - 1, c[0]:c[1]].copy()
                plant.k += done
        if done:
            row = self.rows[done - 1]
            u = row[c[0]:c[1]].copy()
            loop.applied = loop.last_valid = u                      # LockstepPlant.command
            loop.finished = plant.k >= loop.steps
            ctrl.supervised_done(plant.stamp_ns - plant.h_ns, sup, bool(row[c[5] + 5]))
        return done
