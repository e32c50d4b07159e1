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

ROW_SCALARS = 8
"""Scalars after ``x`` and the controller's array in a row of :func:`supervised_block`:
residual, saturated, inside, sigma_dot, sigma, free, setpoint, sigma_rate."""


@inline_kernel
def _put_back(i: int, x: np.ndarray, st0: np.ndarray, st1: np.ndarray,
              sup_state: np.ndarray, s0: np.ndarray, s1: np.ndarray, ss: np.ndarray
              ) -> tuple[int, np.ndarray]:
    """The states back as before step i; :func:`supervised_block`'s result then."""
    st0[:] = s0
    st1[:] = s1
    sup_state[:, :] = ss
    return i, x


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
    n_x = x.shape[0]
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
            return _put_back(i, x, st0, st1, sup_state, s0, s1, ss)
        u = out[:command_bounds.shape[0]].copy()
        if not all_within(u, command_bounds):
            return _put_back(i, x, st0, st1, sup_state, s0, s1, ss)
        status, x_next, within = checked_plant_step(plant_floats, plant_ints, x, u, h,
                                                    stage_v, stage_dv, bounds)
        if status != 0 or not within:
            return _put_back(i, x, st0, st1, sup_state, s0, s1, ss)
        row = rows[i]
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
        x = x_next
    return count, x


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
            raise RunError("blocks: need a perfect world with a constant current, a sliding-"
                           "mode law on the compiled path and a switched set-based task")
        self.loop = plant
        self.controller = controller
        self.supervisor = supervisor
        self.command_bounds = command_bounds
        self.steps = int(steps)
        model = plant.plant.model
        self.n_x = model.n_state
        self.n_u = model.n_inputs
        n_c = self.n_u + model.n_zeta + 2 * int(controller.offsets[-1]) + 3
        self.rows = np.empty((self.steps, self.n_x + n_c + ROW_SCALARS))
        """Row i: step i of the last block (:func:`supervised_block`'s ``rows``)."""
        self.cut = np.cumsum([self.n_x, self.n_u, model.n_zeta, int(controller.offsets[-1]),
                              int(controller.offsets[-1]), 3, ROW_SCALARS]).tolist()
        """Where the row's parts end: x, u, tau, e, e_dot, the sigma reference, scalars."""
        self._none = np.zeros((self.steps, 3, 0))     # the references of a kind not listed

    @staticmethod
    def applies(plant: LockstepPlant, controller: OSFController,
                supervisor: SetBasedSupervisor) -> bool:
        """Whether blocks can run this loop.

        A perfect world with a constant current, and the controller's
        :meth:`~eely_osf_controller.controller.OSFController.supervised_arguments`.
        """
        return (plant.plant.world is None and plant.plant.model.constant_current
                and controller.model.constant_current and controller.fuses_with(supervisor))

    def run(self, count: int, references: Mapping[str, np.ndarray], first: int,
            dt: float) -> int:
        """Up to ``count`` steps from the plant's state; how many were committed.

        ``references``: kind -> (>= first + count, 3, n), the steps' rows from ``first``.
        The plant, the lockstep loop, the controller and the supervisor are left as the
        per-step loop leaves them after those steps; :attr:`rows` holds them.
        """
        loop, ctrl, sup = self.loop, self.controller, self.supervisor
        plant = loop.plant
        model = plant.model
        before, after = ctrl.supervised_arguments(sup)
        self.applied_before = loop.applied
        """The command applied over the step before the block's first."""
        head = references.get("head")
        joints = references.get("joints")
        v, dv = model.stage_currents(0.0, plant.h)
        args = (count, *before[:2], plant.x, *before[2:],
                self._none if head is None else head[first:],
                self._none if joints is None else joints[first:],
                *after[:8], dt, *after[8:], *model.packed, plant.h, v, dv, plant.bounds,
                self.command_bounds, self.rows)
        done, x = supervised_block(*args)
        if done:
            row = self.rows[done - 1]
            c = self.cut
            u = row[c[0]:c[1]].copy()
            plant.x, plant.within, plant.delivered = x, True, u     # Plant.advance
            plant.k += done
            loop.applied = loop.last_valid = u                      # LockstepPlant.command
            loop.finished = plant.k >= loop.steps
            ctrl.supervised_done(plant.stamp_ns - plant.h_ns, sup, bool(row[c[5] + 5]))
        return done
