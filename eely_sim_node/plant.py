"""The simulated vehicle: fixed-step plant in its world (SPEC 1, SPEC 11).

:class:`Plant` owns simulated time as an integer step count (stamp ``k h`` in ns), so that
every run path stamps the same instants exactly, and integrates the model with one
Bogacki-Shampine step per control step, the delivered actuation held over the step
(zero-order hold). A scenario's ``world`` (:class:`PlantWorld`) gives the plant its own
perturbed model, the water, the actuators and the sensors; without one the plant is the
study's perfect world.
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
    PlantRecord,
    Sensors,
    WorldCurrent,
    WorldDraw,
    draw_parameters,
    ideal_actuators,
    no_sensors,
    plain,
    still_water,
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
        n_x = model.n_state
        self._n_x, self._n_xu = n_x, n_x + model.n_inputs
        unbounded = np.full(n_x, np.inf)
        unbounded.flags.writeable = False                # the sane limits' array type
        self.bounds = unbounded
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
        self._held_now = (np.zeros(0, dtype=np.int64), np.zeros(0))   # no brake holds yet
        self._record: tuple[Any, ...] | None = None
        self._record_span = (0, 0)                  # the steps [k0, k1) it serves
        if self.world is not None:
            self.world.actuators.reset()
            if self.world.sensors is not None:
                self.world.sensors.reset()

    def sample(self) -> PlantSample:
        """The current step, stamp, measured state and true state (copies)."""
        stamp = self.k * self.h_ns
        truth = self.x.copy()
        x = truth
        if self._reading is not None:        # the reading the step made with it
            x, self._reading = self._reading, None
        elif self.world is not None and self.world.sensors is not None:
            x = self.world.sensors.measure(self.k, truth)     # a new array each call
        return PlantSample(self.k, stamp, seconds(stamp), x, truth)

    def record(self) -> tuple[int, tuple[Any, ...], int]:
        """``(steps, record, i0)``: the plant's step from step k on, and for how many steps.

        ``record`` is the :class:`~eely_sim_node.world.PlantRecord` (as
        :func:`~eely_sim_node.world.plain`'s tuple) :meth:`advance` steps with: step
        ``k + i`` is :func:`~eely_sim_node.world.world_step` ``(record, i0 + i, x, u)`` for
        ``i < steps``. It holds the model, the water's block, the actuators with the faults
        due by step k, the sensors' chunk and the bounds; ``steps`` ends at the next fault,
        the end of the water's block or of the sensors' chunk (at least 1). The thrusters'
        state and the sensors' history are advanced in place; a caller that steps without
        :meth:`advance` reports the steps with :meth:`stepped`.
        """
        self._prepare()
        k0, k1 = self._record_span
        assert self._record is not None                  # _prepare made it
        return k1 - self.k, self._record, self.k - k0

    def reading(self) -> np.ndarray:
        """The measured state of step k: what :meth:`sample` gives as ``x``."""
        sensors = self.world.sensors if self.world is not None else None
        if self._reading is None and sensors is not None:
            self._reading = sensors.measure(self.k, self.x.copy())
        return self.x if self._reading is None else self._reading

    def _prepare(self) -> None:
        """Apply the faults due by step k and make the record of step k if it has none."""
        k = self.k
        w = self.world
        if w is not None and w.actuators.due(k):   # a thruster fails or a joint's brake holds
            stuck = w.actuators.advance_faults(k)
            if stuck:
                self._held_now = self._held(stuck)
            self._record = None
        k0, k1 = self._record_span
        if self._record is not None and k0 <= k < k1:
            return
        model = self.model
        end = k + 1
        if w is None:
            if model.constant_current:
                water = still_water(model.current(0.0)[0])
                end = k + BLOCK                          # any span: nothing loads
            else:                                        # a current in time: per step
                v, dv = model.stage_currents(seconds(k * self.h_ns), self.h)
                water = still_water(np.zeros(3))._replace(stage_v=v[None], stage_dv=dv[None])
            actuators = ideal_actuators(model.n_thrusters)
            sensors = no_sensors()
        else:
            act = w.actuators
            end = k + BLOCK
            if act.next_fault_step >= 0:
                end = min(end, act.next_fault_step)
            if w.current is not None:
                water = w.current.record(k)
                end = min(end, k + BLOCK - water.row)
            else:
                water = still_water(model.current(0.0)[0])
            actuators = act.record(*self._held_now)
            if w.sensors is None:
                sensors = no_sensors()
            else:
                if w.sensors.k != k:                    # step k not read yet (no sample())
                    w.sensors.measure(k, self.x)
                sensors = w.sensors.record(k + 1)
                end = min(end, (k + 1) // SENSOR_CHUNK * SENSOR_CHUNK + SENSOR_CHUNK - 1)
        floats, ints = model.packed
        lay = model.layout
        rec = PlantRecord(floats, ints, self.h, lay.q.start, lay.q_dot.start, self.bounds,
                          water, actuators, sensors)
        self._record = plain(rec)
        self._record_span = (k, max(end, k + 1))

    def advance(self, u: np.ndarray) -> None:
        """Integrate from step k to k + 1 with the command ``u`` (n_u,) held."""
        model = self.model
        u = np.ascontiguousarray(u, dtype=float)
        if u.shape != (model.n_inputs,):
            model.checked_input(u)                            # raises, naming the shape
        self._prepare()
        x0 = self.x
        assert self._record is not None                  # _prepare made it
        status, out, within = world_step(self._record, self.k - self._record_span[0], x0, u)
        if status == 1:                      # nothing was stepped: say what is wrong
            model.checked_state(x0)
        if status == 2:
            model.checked_input(u)
        n_x, n_xu = self._n_x, self._n_xu    # out = [x_next; applied; y_next]
        self.stepped(1, out[:n_x], out[n_xu:], out[n_x:n_xu], within)

    def stepped(self, steps: int, x: np.ndarray, y: np.ndarray, delivered: np.ndarray,
                within: bool = True) -> None:
        """After ``steps`` steps from step k (made by :meth:`advance` or from :meth:`record`).

        ``x`` the true state after them, ``y`` its reading, ``delivered`` what the
        actuators delivered over the last; ``within`` whether that state is within the
        bounds. The plant is left as as many :meth:`advance` calls leave it.
        """
        self.x, self.delivered, self.within = x, delivered, within
        self.k += steps
        sensors = self.world.sensors if self.world is not None else None
        if sensors is not None and within:
            sensors.given(self.k, y)
            self._reading = y
        if not within:
            self._record = None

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
