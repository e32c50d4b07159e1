import numpy as np
import pytest

from eely_model import StateError
from eely_sim_node import Plant
from tests.conftest import IDENTITY, U_SHAPE


def test_plant_stamps_are_whole_nanoseconds_and_match_model_steps(model):
    x0 = model.make_state(np.zeros(3), IDENTITY, U_SHAPE)
    plant = Plant(model, x0, 0.002)
    u = np.linspace(-1, 1, 15)
    x = x0.copy()
    for k in range(5):
        s = plant.sample()
        assert s.step == k and s.stamp_ns == 2_000_000 * k and s.t == k * 0.002
        np.testing.assert_array_equal(s.x, x)
        plant.advance(u)
        x = model.step(k * 0.002, x, u, 0.002)
    plant.reset()
    assert plant.sample().stamp_ns == 0
    np.testing.assert_array_equal(plant.sample().x, x0)


def test_plant_rejects_bad_steps_and_states(model):
    x0 = model.make_state(np.zeros(3), IDENTITY, U_SHAPE)
    with pytest.raises(StateError, match="step: must be a positive whole number of ns"):
        Plant(model, x0, 1e-10)
    with pytest.raises(StateError, match="x0: expected 29 finite values"):
        Plant(model, np.full(29, np.nan), 0.002)


@pytest.mark.parametrize("world", [
    {},                                                  # scenario IV's world as it is
    {"world.current.depth_gradient_per_m": 0.05, "world.actuators.rate_limit": True,
     "world.actuators.faults": [{"thruster": "thruster4", "t": 0.1}]},
    {"world.actuators.saturation": False, "world.actuators.lag": False},
    {"world.actuators.faults": [{"joint": "joint3", "t": 0.1}, {"joint": "joint6", "t": 0.2},
                                {"thruster": "thruster2", "t": 0.15}]},
])
def test_the_worlds_one_call_step_is_the_three_calls_bit_for_bit(world):
    """Plant.advance in a world: the actuators, the water and the step in one kernel
    (world_step, which holds the stuck joints too) against Actuators.apply,
    WorldCurrent.stages and EelyModel.step_in_current (step_held, then the held joints put
    back) called one after the other, step by step."""
    from eely_model.scenario import load_scenario

    scenario = load_scenario("IV", world, 0.4)
    plant = Plant.from_scenario(scenario)
    twin = Plant.from_scenario(scenario)
    w = twin.world
    lay = twin.model.layout
    rng = np.random.default_rng(5)
    n_t = plant.model.n_thrusters
    faulted = False
    held: dict[int, float] = {}
    for k in range(scenario.steps):
        u = rng.uniform(-80.0, 80.0, plant.model.n_inputs)   # beyond the limits at times
        plant.advance(u)
        delivered = w.actuators.apply(k, u)
        v_c, v_c_dot = w.current.stages(k, float(twin.x[2]))
        stuck = w.actuators.stuck(k)
        if stuck:
            for j in stuck:
                held.setdefault(j, float(twin.x[lay.q][j]))
            x, delivered = twin.model.step_held(twin.x, delivered, twin.h, v_c, v_c_dot,
                                                np.array(stuck))
            for j in stuck:
                x[lay.q.start + j] = held[j]
                x[lay.q_dot.start + j] = 0.0
            twin.x = x
        else:
            twin.x = twin.model.step_in_current(twin.x, delivered, twin.h, v_c, v_c_dot)
        twin.k += 1
        assert np.array_equal(plant.x, twin.x), k
        assert np.array_equal(plant.delivered, delivered), k
        assert np.array_equal(plant.world.actuators.f, w.actuators.f), k   # the lag's state
        faulted |= bool(np.any(plant.world.actuators.eta[:n_t] == 0.0))
    faults = world.get("world.actuators.faults", [])
    assert faulted == any("thruster" in f for f in faults)
    assert sorted(held) == sorted(int(f["joint"][-1]) - 1 for f in faults if "joint" in f)


@pytest.mark.parametrize("sample_first", [True, False])
def test_the_worlds_one_call_step_reads_the_sensors_as_measure_does(sample_first):
    """world_step reads the sensors of the new state in the same call: Plant.sample's
    measured state against Sensors.measure of the true state in a separate Sensors, step
    by step across a block of draws (BLOCK steps) and with every sensor effect on (noise,
    bias, attitude rotation, hold, latency); also when advance comes without sample()."""
    from eely_model.scenario import load_scenario
    from eely_sim_node.world import BLOCK, Sensors

    over = {"world.sensors.joint_rate_deg_s": {"noise_std": 0.1, "bias_std": 0.05,
                                               "rate_hz": 250.0, "latency_steps": 2}}
    scenario = load_scenario("IV", over, 0.002 * (BLOCK + 50))
    plant = Plant.from_scenario(scenario)
    w = scenario.world
    own = Sensors(w.sensors, plant.model.layout, plant.h, w.seed)
    assert own.shifted and plant.world.sensors.biased
    rng = np.random.default_rng(3)
    u = rng.uniform(-5.0, 5.0, plant.model.n_inputs)
    changed = 0
    for k in range(scenario.steps):
        y = own.measure(k, plant.x)
        if sample_first or k == scenario.steps - 1:
            s = plant.sample()
            assert s.step == k and np.array_equal(s.truth, plant.x)
            assert np.array_equal(s.x, y), k
            changed += int(not np.array_equal(s.x, s.truth))
        plant.advance(u)
    assert changed >= (scenario.steps - 1 if sample_first else 1)    # the sensors did read
    assert plant.world.sensors.k == scenario.steps          # read with the last step


def test_the_worlds_one_call_step_without_a_world_current_is_in_the_constant_one():
    """A world without a current (the scenario's constant one, held at every stage): the
    one-call step against Actuators.apply and step_in_current in that current."""
    from eely_model.scenario import load_scenario

    scenario = load_scenario("III", {"world": {"actuators": {"saturation": True, "lag": True}},
                                     "current": [0.2, -0.1, 0.0]}, 0.1)
    plant = Plant.from_scenario(scenario)
    twin = Plant.from_scenario(scenario)
    assert plant.world.current is None
    v_c = np.tile(np.array([0.2, -0.1, 0.0]), (3, 1))
    rng = np.random.default_rng(2)
    for k in range(scenario.steps):
        u = rng.uniform(-50.0, 50.0, plant.model.n_inputs)
        plant.advance(u)
        delivered = twin.world.actuators.apply(k, u)
        twin.x = twin.model.step_in_current(twin.x, delivered, twin.h, v_c, np.zeros((3, 3)))
        assert np.array_equal(plant.x, twin.x), k
        assert np.array_equal(plant.delivered, delivered), k


def test_the_worlds_one_call_step_refuses_a_bad_command():
    from eely_model.scenario import load_scenario

    plant = Plant.from_scenario(load_scenario("IV", {}, 0.1))
    x = plant.x.copy()
    n_u = plant.model.n_inputs
    with pytest.raises(StateError, match="u: every entry must be finite"):
        plant.advance(np.full(n_u, np.nan))
    with pytest.raises(StateError, match=rf"u: expected shape \({n_u},\)"):
        plant.advance(np.zeros(n_u + 1))
    assert plant.k == 0 and np.array_equal(plant.x, x)       # nothing was stepped


def test_the_record_ends_where_the_plant_needs_python_again(model):
    """How many steps the plant's record serves from step k: up to the next fault, the end
    of the water's block and of the sensors' chunk; at a fault due the record is made
    anew with it; in the perfect world it is never the end of anything."""
    from eely_model.scenario import load_scenario
    from eely_sim_node.world import BLOCK, SENSOR_CHUNK, PlantRecord

    x0 = model.make_state(np.zeros(3), IDENTITY, U_SHAPE)
    perfect = Plant(model, x0, 0.002)
    steps, record, i0 = perfect.record()
    assert steps == BLOCK and i0 == 0
    assert not PlantRecord(*record).sensors[0] and PlantRecord(*record).actuators[0]
    perfect.advance(np.zeros(model.n_inputs))
    assert perfect.record()[0] == BLOCK - 1 and perfect.record()[2] == 1
    plant = Plant.from_scenario(load_scenario(
        "IV", {"world.actuators.faults": [{"thruster": "thruster4", "t": 0.02}]}, 20.0))
    n_u = plant.model.n_inputs
    steps, record, i0 = plant.record()                   # the first reading made for it
    assert steps == 10 and i0 == 0 and plant.world.sensors.k == 0
    assert PlantRecord(*record).bounds is plant.bounds
    plant.advance(np.zeros(n_u))
    assert plant.record()[0] == 9                        # the fault is due at step 10
    for _ in range(10):                                  # the fault applied at step 10
        plant.advance(np.zeros(n_u))
    steps, record, i0 = plant.record()
    assert i0 == 1 and not PlantRecord(*record).actuators[0]
    # the sensors' rows are the next step's: their chunk ends first
    assert steps == SENSOR_CHUNK - 1 - plant.k
    sensors = plant.world.sensors
    for c in range(1, BLOCK // SENSOR_CHUNK):            # their chunks to the water's end
        sensors._load(c)
    plant.k = sensors.k = BLOCK - 1                      # (as a block leaves them)
    plant._record = None
    # the water's block holds steps 0 .. 4095: step k is its last
    assert plant.record()[0] == 1
    plant.k = sensors.k = BLOCK                          # the next block of the water
    plant._record = None
    assert plant.record()[0] == SENSOR_CHUNK - 1
