"""The simulated vehicle: fixed-step plant in its world (SPEC 1, SPEC 11).

:class:`Plant` owns simulated time as an integer step count (stamp ``k h`` in ns), so that
every run path stamps the same instants exactly, and integrates the model with one
Bogacki-Shampine step per control step, the delivered actuation held over the step
(zero-order hold). A scenario's ``world`` (:class:`PlantWorld`) gives the plant its own
perturbed model, the water, the actuators and the sensors; without one the plant is the
study's perfect world, bit for bit as before.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from eely_model import (
    ConstantCurrent,
    EelyModel,
    ModelParameters,
    StateError,
    load_model,
    load_parameters,
)
from eely_model.layout import layout
from eely_model.scenario import NS_PER_S, Scenario, initial_state, seconds, step_ns
from eely_model.world import World
from eely_sim_node.world import (
    BLOCK,
    SENSOR_CHUNK,
    Actuators,
    SenseArgs,
    Sensors,
    WorldCurrent,
    WorldDraw,
    draw_parameters,
    world_step,
)


class PlantSample(NamedTuple):
    """The plant at one step: stamp [ns], time [s], measured state x and true state.

    ``x`` (n_x,) is what the state topics carry; ``truth`` (n_x,) the true state (the same
    array without sensors).
    """

    step: int
    stamp_ns: int
    t: float
    x: np.ndarray
    truth: np.ndarray


@dataclass
class PlantWorld:
    """A scenario's world on the plant side: the draw, the water, actuators and sensors."""

    world: World
    draw: WorldDraw
    current: WorldCurrent | None
    actuators: Actuators
    sensors: Sensors | None

    @classmethod
    def build(cls, world: World, nominal: ModelParameters, h_ns: int) -> PlantWorld:
        """Draw the plant's parameters from ``nominal`` and build the world's objects."""
        draw = draw_parameters(nominal, world.uncertainty, world.seed)
        n_joints = nominal.n_joints
        h = h_ns / NS_PER_S
        current = (WorldCurrent(world.current, h, world.seed) if world.current is not None
                   else None)
        actuators = Actuators(world.actuators, draw.params.actuator_limits, draw.thruster_gain,
                              n_joints, h_ns)
        sensors = (Sensors(world.sensors, layout(n_joints), h, world.seed) if world.sensors
                   else None)
        return cls(world, draw, current, actuators, sensors)

    def describe(self) -> dict[str, Any]:
        """The world's entry of the run info and ``metrics.json``: seed and every draw."""
        out: dict[str, Any] = {"seed": self.world.seed, "drawn": self.draw.values}
        a = self.actuators
        if self.world.actuators is not None:
            m = self.world.actuators
            out["actuators"] = {
                "saturation": m.saturation, "lag": m.lag, "rate_limit": m.rate_limit,
                "thrust_n": [a.f_min, a.f_max], "torque_max_nm": a.tau_max,
                "time_constant_s": a.time_constant, "rate_limit_n_s": a.rate,
                "faults": [{"kind": f.kind, "index": f.index + 1, "t": f.t,
                            **({"efficiency": f.efficiency} if f.kind == "thruster" else
                               {"stuck": True})} for f in m.faults]}
        out["effects"] = [name for name, on in (
            ("uncertainty", self.world.uncertainty is not None),
            ("current", self.current is not None),
            ("actuators", self.world.actuators is not None),
            ("sensors", self.sensors is not None)) if on]
        return out


class Plant:
    """Fixed-step simulator of the vehicle.

    Parameters
    ----------
    model : the plant's model (carries the constant ocean current, if any).
    x0 : (n_x,) initial state.
    h : step [s]; must be a whole number of nanoseconds.
    world : the world's objects (None: the perfect world).

    Attributes
    ----------
    delivered : (n_u,) what the actuators delivered over the last step [N, N m].
    bounds : (n_x,) read-only; each step checks its new state against them in the same
        compiled call (default: none, inf; :class:`~eely_sim_node.lockstep.LockstepPlant`
        sets its sane limits).
    within : whether ``|x_i| <= bounds_i`` for every entry of the state after the last
        step (False for a non-finite entry; True before the first step).
    """

    def __init__(self, model: EelyModel, x0: np.ndarray, h: float,
                 world: PlantWorld | None = None) -> None:
        try:
            h_ns = step_ns(h)
        except ValueError as exc:
            raise StateError(str(exc)) from exc
        self.model = model
        self.h = h_ns / NS_PER_S
        self.h_ns = h_ns
        self.x0 = np.array(x0, dtype=float)
        if self.x0.shape != (model.n_state,) or not np.all(np.isfinite(self.x0)):
            raise StateError(f"x0: expected {model.n_state} finite values")
        self.world = world
        still = np.tile(np.asarray(model.current(0.0)[0], dtype=float), (1, 3, 1))
        self._still_block = (still, np.zeros((1, 3, 3)), 0, 1.0)   # without a world current
        n_x = model.n_state
        self._n_x, self._n_xu = n_x, n_x + model.n_inputs
        unbounded = np.full(n_x, np.inf)
        unbounded.flags.writeable = False                # the sane limits' array type
        self.bounds = unbounded
        # world_step's sensor arguments when the world has no sensors (sensing[0] = 0)
        self._unsensed: SenseArgs = (
            np.zeros((1, n_x)), np.zeros((1, 4)), 0, 0, np.zeros((1, n_x)),
            np.zeros((1, n_x), dtype=np.int64), np.zeros(4, dtype=np.int64))
        self.reset()

    @classmethod
    def from_scenario(cls, scenario: Scenario, model: EelyModel | None = None) -> Plant:
        """The plant of a scenario: its initial state and step, in its current and world.

        ``model`` (default: the shipped parameters in the scenario's constant current, drawn
        under the world's uncertainty) is the plant's own model, a separate instance from
        the controller's.
        """
        world = None
        if scenario.world is not None:
            params = model.params if model is not None else load_parameters()
            world = PlantWorld.build(scenario.world, params, scenario.step_ns)
            model = EelyModel(world.draw.params, current=ConstantCurrent(scenario.current))
        if model is None:
            model = load_model(current=ConstantCurrent(scenario.current))
        return cls(model, initial_state(model, scenario), scenario.step, world)

    @property
    def stamp_ns(self) -> int:
        """Stamp of the current step [ns]."""
        return self.k * self.h_ns

    def reset(self) -> None:
        """Back to the initial state at step 0 (the world's state too)."""
        self.k = 0
        self.x = self.x0.copy()
        self.delivered = np.zeros(self.model.n_inputs)
        self.within = True
        self._reading: np.ndarray | None = None     # the sensors' reading not handed out yet
        self._stuck: dict[int, float] = {}
        # what world_step holds: none yet (set when the fault schedule moves)
        self._held_now = (np.zeros(0, dtype=np.int64), np.zeros(0))
        if self.world is not None:
            self.world.actuators.reset()
            if self.world.sensors is not None:
                self.world.sensors.reset()

    def sample(self) -> PlantSample:
        """The current step, stamp, measured state and true state (copies)."""
        stamp = self.k * self.h_ns
        truth = self.x.copy()
        x = truth
        if self._reading is not None:        # the reading world_step made with the step
            x, self._reading = self._reading, None
        elif self.world is not None and self.world.sensors is not None:
            x = self.world.sensors.measure(self.k, truth)     # a new array each call
        return PlantSample(self.k, stamp, seconds(stamp), x, truth)

    def advance(self, u: np.ndarray) -> None:
        """Integrate from step k to k + 1 with the command ``u`` (n_u,) held."""
        w = self.world
        if w is None:
            t = seconds(self.k * self.h_ns)
            self.x, self.within = self.model.step_within(t, self.x, u, self.h, self.bounds)
            self.delivered = u
            self.k += 1
            return
        k = self.k
        act = w.actuators
        model = self.model
        u = np.ascontiguousarray(u, dtype=float)
        if u.shape != (model.n_inputs,):
            model.checked_input(u)                            # raises, naming the shape
        x0 = self.x
        if w.current is not None:
            v, dv, i, f = w.current.stage_block(k, float(x0[2]))      # x[0:3] = t_b
        else:
            v, dv, i, f = self._still_block
        if act.due(k):                       # a thruster fails or a joint's brake holds
            stuck = act.advance_faults(k)
            if stuck:
                self._held_now = self._held(stuck)
        sensors = w.sensors
        sensed: SenseArgs
        if sensors is None:
            sensed = self._unsensed
        else:
            if sensors.k != k:               # step k not read yet (no sample() before)
                sensors.measure(k, x0)
            sensed = sensors.step_args(k + 1)
        lay = model.layout
        floats, ints = model.packed
        # the checks, the actuators, the water, the step and the sensors: one call
        joints, q_held = self._held_now
        errors, rotations, row, slot, history, rows, sensing = sensed
        status, out, within = world_step(
            floats, ints, x0, u, self.h, v, dv, i, f, act.table, act.setting, act.f, joints,
            q_held, lay.q.start, lay.q_dot.start, errors, rotations, row, slot, history, rows,
            sensing, self.bounds)
        if status == 1:                      # nothing was stepped: say what is wrong
            model.checked_state(x0)
        if status == 2:
            model.checked_input(u)
        n_x, n_xu = self._n_x, self._n_xu    # out = [x_next; applied; y_next]
        self.x, self.delivered, self.within = out[:n_x], out[n_x:n_xu], within
        if sensors is not None:
            y = out[n_xu:]
            sensors.given(k + 1, y)
            self._reading = y
        self.k += 1

    def block_arguments(self, count: int) -> tuple[int, np.ndarray, tuple[Any, ...]]:
        """For a caller that makes up to ``count`` world steps from step k in its own kernel.

        ``(steps, y, args)``: how many of them it may make without :meth:`advance` (0: step
        k needs it, for a fault due, a block of the water or the sensors to load, or a
        reading not made yet), the measured state of step k (what :meth:`sample` gives),
        and the arguments of :func:`eely_bringup.blocks.supervised_world_block` from
        ``plant_floats`` to ``bounds``: those :meth:`advance` hands
        :func:`~eely_sim_node.world.world_step` at step k, with the rows of the water and
        the sensors that step on (:meth:`WorldCurrent.stage_block`,
        :meth:`Sensors.step_args`). The caller reports the steps made with
        :meth:`blocked`. Only in a world.
        """
        w = self.world
        if w is None:
            raise StateError("block_arguments: the plant has no world (its step needs none)")
        k = self.k
        act = w.actuators
        steps = count
        if act.next_fault_step >= 0:
            steps = min(steps, act.next_fault_step - k)
        if w.current is not None:
            v, dv, i, _ = w.current.stage_block(k, 0.0)
            steps = min(steps, BLOCK - i)                # this block of the water only
            m = w.current.model
            water = (v, dv, i, True, m.depth_gradient, m.reference_depth, 1.0)
        else:
            v, dv, i, f = self._still_block
            water = (v, dv, i, False, 0.0, 0.0, f)
        sensors = w.sensors
        y = self.x
        if sensors is None:
            errors, rotations, row, slot, history, rows, sensing = self._unsensed
        else:
            if sensors.k != k or self._reading is None:
                steps = 0                                # the first reading: advance
                errors, rotations, row, slot, history, rows, sensing = self._unsensed
            else:
                y = self._reading
                steps = min(steps, SENSOR_CHUNK - (k + 1) % SENSOR_CHUNK)  # this chunk of them
                errors, rotations, row, slot, history, rows, sensing = \
                    sensors.step_args(k + 1)
        floats, ints = self.model.packed
        joints, q_held = self._held_now
        lay = self.model.layout
        return (max(steps, 0), y,
                (floats, ints, self.h, *water, act.table, act.setting, act.f, joints, q_held,
                 lay.q.start, lay.q_dot.start, errors, rotations, row, slot,
                 sensors is not None, history, rows, sensing, self.bounds))

    def blocked(self, steps: int, x: np.ndarray, y: np.ndarray, delivered: np.ndarray
                ) -> None:
        """After ``steps`` world steps made from :meth:`block_arguments`'s.

        ``x`` the true state after them, ``y`` its reading, ``delivered`` what the
        actuators delivered over the last: the plant is left as as many :meth:`advance`
        calls leave it (the actuators' and the sensors' states were advanced in place).
        """
        self.x, self.delivered, self.within = x, delivered, True
        self.k += steps
        sensors = self.world.sensors if self.world is not None else None
        if sensors is not None:
            sensors.given(self.k, y)
            self._reading = y

    def _held(self, stuck: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """The stuck joints (int64) and the angles they stopped at [rad].

        Called when the fault schedule moves; a joint newly stuck keeps its angle now.
        """
        q = self.model.layout.q
        for j in stuck:
            self._stuck.setdefault(j, float(self.x[q][j]))
        return (np.array(stuck, dtype=np.int64), np.array([self._stuck[j] for j in stuck]))


def world_description(scenario: Scenario, nominal: ModelParameters | None = None
                      ) -> dict[str, Any] | None:
    """The world's entry of a scenario's run info: seed, effects and every value drawn.

    The same draw the plant makes (:meth:`PlantWorld.build`), so the recorder and the
    launcher write what the simulator feels without asking it.
    """
    if scenario.world is None:
        return None
    params = load_parameters() if nominal is None else nominal
    return PlantWorld.build(scenario.world, params, scenario.step_ns).describe()
