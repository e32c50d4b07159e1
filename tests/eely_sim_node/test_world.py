"""The imperfect world (SPEC 11): each effect against a number derived independently."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eely_model import load_parameters
from eely_model.errors import ScenarioError
from eely_model.layout import layout
from eely_model.lie import quat_multiply
from eely_model.scenario import load_scenario
from eely_model.world import ActuatorModel, Fault, GaussMarkov, SensorChannel
from eely_sim_node.plant import Plant
from eely_sim_node.world import (
    BLOCK,
    DRAG_FIELDS,
    Actuators,
    GaussMarkovSeries,
    Sensors,
    WorldCurrent,
    draw_parameters,
)

H = 0.002
H_NS = 2_000_000


def _plant(world: dict, duration: float = 2.0, scenario: str = "III") -> Plant:
    return Plant.from_scenario(load_scenario(scenario, {"world": world}, duration))


# --------------------------------------------------------------------------- parameters


def test_buoyancy_ratio_gives_the_free_vehicles_upward_acceleration():
    """B/W = 1.02 on a vehicle of uniform cylinders (m_i = rho V_i, heave added mass
    rho pi r^2 C_a l_i): the excess buoyancy 0.02 m g acts on the mass plus the heave added
    mass, uniformly along the body, so every link heaves up at a = 0.02 g / (1 + C_a)."""
    plant = _plant({"uncertainty": {"buoyancy_ratio": 1.02}})
    params = plant.model.params
    rho, g = params.environment.rho, params.environment.gravity
    excess = sum(1.02 * rho * link.volume * g - link.mass * g for link in params.links)
    inertia = sum(link.mass + rho * math.pi * link.radius ** 2
                  * link.hydrodynamics.C_a * link.length for link in params.links)
    expected = -excess / inertia                                     # NED: up is -z
    assert expected == pytest.approx(-0.02 * g / 2.0, rel=1e-8)      # m_i = rho V_i, C_a = 1
    zeta_dot = plant.model.forward_dynamics(plant.x, np.zeros(plant.model.n_inputs))
    # the U shape's base frame has its z axis along the inertial z (head rpy zero)
    np.testing.assert_allclose(zeta_dot[:2], 0.0, atol=1e-12)
    # to 1e-8: the file's masses equal rho V to 1e-9 kg, so the excess force is not exactly
    # proportional to each link's heave inertia (a 1e-9 coupling into rotation and bending)
    assert zeta_dot[2] == pytest.approx(expected, rel=1e-8)
    np.testing.assert_allclose(zeta_dot[3:], 0.0, atol=1e-9)      # no rotation, no bending
    for _ in range(25):                                            # 0.05 s: z = a t^2 / 2
        plant.advance(np.zeros(plant.model.n_inputs))
    dz = plant.x[2] - plant.x0[2]
    # the linear heave drag (time constant m_eff / k_L of about 6 s) takes t / (3 tau)
    assert dz == pytest.approx(0.5 * expected * 0.05 ** 2, rel=5e-3)


def test_uncertainty_draws_are_seeded_bounded_and_applied():
    nominal = load_parameters()
    world = load_scenario("III", {"world": {"seed": 5, "uncertainty": {
        "drag": {"dist": "uniform", "low": 0.8, "high": 1.2},
        "added_mass": {"dist": "truncated_normal", "mean": 1.0, "std": 0.2, "low": 0.9,
                       "high": 1.1},
        "mass": 1.01, "thruster_gain": {"dist": "uniform", "low": 0.9, "high": 1.0},
        "thruster_misalignment_deg": {"dist": "uniform", "low": -2.0, "high": 2.0}}}}).world
    a = draw_parameters(nominal, world.uncertainty, 5)
    b = draw_parameters(nominal, world.uncertainty, 5)
    c = draw_parameters(nominal, world.uncertainty, 6)
    assert a.values == b.values and a.values != c.values
    for f in DRAG_FIELDS:
        factors = np.array(a.values["drag"][f])
        assert factors.shape == (9,) and np.all((factors >= 0.8) & (factors <= 1.2))
        got = [getattr(link.hydrodynamics, f) for link in a.params.links]
        np.testing.assert_allclose(got, [getattr(link.hydrodynamics, f) * k for link, k in
                                         zip(nominal.links, factors, strict=True)], rtol=1e-15)
    added = np.array(a.values["added_mass"])
    assert np.all((added >= 0.9) & (added <= 1.1))
    assert [link.mass for link in a.params.links] == pytest.approx(
        [1.01 * link.mass for link in nominal.links], rel=1e-15)
    assert np.all((a.thruster_gain >= 0.9) & (a.thruster_gain <= 1.0))
    for t0, t1, (ang1, ang2) in zip(nominal.thrusters, a.params.thrusters,
                                    a.values["thruster_misalignment_deg"], strict=True):
        tilt = math.degrees(math.acos(np.clip(np.dot(t0.direction, t1.direction), -1, 1)))
        expected = math.degrees(math.acos(math.cos(math.radians(ang1))
                                          * math.cos(math.radians(ang2))))
        assert tilt == pytest.approx(expected, abs=1e-9) and tilt <= 2.0 * math.sqrt(2) + 1e-9
    # the controller's nominal model is untouched, the plant's differs
    assert nominal.links[0].hydrodynamics != a.params.links[0].hydrodynamics


def test_truncated_normal_draws_follow_the_law():
    from eely_model.world import Distribution
    from eely_sim_node.world import draw, rng
    d = Distribution("truncated_normal", 1.0, 0.1, 0.9, 1.3)
    x = draw(d, rng(3, 0), 200_000)
    assert x.min() >= 0.9 and x.max() <= 1.3
    # mean of N(1, 0.1) truncated to [-1, 3] sigma: 1 + 0.1 (phi(-1) - phi(3)) / (Phi(3) - Phi(-1))
    phi = lambda z: math.exp(-z * z / 2) / math.sqrt(2 * math.pi)  # noqa: E731
    cdf = lambda z: 0.5 * (1 + math.erf(z / math.sqrt(2)))          # noqa: E731
    expected = 1.0 + 0.1 * (phi(-1) - phi(3)) / (cdf(3) - cdf(-1))
    assert x.mean() == pytest.approx(expected, abs=4 * 0.1 / math.sqrt(x.size))


# --------------------------------------------------------------------------- current


def _autocorrelation_time(x: np.ndarray, h: float) -> float:
    """T from the lag-1 autocorrelation of a sampled first-order process."""
    d = x - x.mean()
    a = float(d[1:] @ d[:-1]) / float(d[:-1] @ d[:-1])
    return -h / math.log(a)


def test_gauss_markov_mean_std_and_time_constant():
    """Over 2000 time constants: mean within 4 standard errors (effective samples
    N / (2 T / h)), stationary std and correlation time within 10 %."""
    gm = GaussMarkov(mean=0.3, std=0.05, time_constant=1.0)
    x = GaussMarkovSeries(gm, 0.01, seed=11, stream=1).series(200_000)
    n_eff = x.size * 0.01 / (2 * gm.time_constant)
    assert abs(x.mean() - 0.3) <= 4 * 0.05 / math.sqrt(n_eff)
    assert x.std() == pytest.approx(0.05, rel=0.1)
    assert _autocorrelation_time(x, 0.01) == pytest.approx(1.0, rel=0.1)


def test_gauss_markov_is_a_function_of_seed_and_step_and_respects_bounds():
    gm = GaussMarkov(mean=0.3, std=0.2, time_constant=5.0, low=0.1, high=0.5)
    a = GaussMarkovSeries(gm, H, seed=3, stream=1)
    b = GaussMarkovSeries(gm, H, seed=3, stream=1)
    k = 3 * BLOCK + 17
    assert a.at(k) == b.series(k + 1)[k]            # any order of asking, the same value
    x = a.series(5 * BLOCK)
    assert x.min() >= 0.1 and x.max() <= 0.5 and x.min() == 0.1 and x.max() == 0.5
    assert GaussMarkovSeries(gm, H, seed=4, stream=1).at(k) != a.at(k)


def test_gauss_markov_keeps_two_blocks_and_recomputes_older_ones_bit_for_bit():
    """Memory stays flat: after 40 blocks in order the series holds two blocks whole and
    40 last values; an old block asked for again is the same bytes as the first time, and
    the series goes on where it was."""
    gm = GaussMarkov(mean=0.3, std=0.2, time_constant=0.5, low=0.1, high=0.5)
    a = GaussMarkovSeries(gm, H, seed=3, stream=2)
    first = [a.block(b).tobytes() for b in range(40)]
    assert len(a._kept) == GaussMarkovSeries.KEPT_BLOCKS == 2 and len(a._ends) == 40
    for b in (3, 0, 39, 17):
        assert a.block(b).tobytes() == first[b], b
    assert len(a._kept) == 2
    assert a.block(40).tobytes() == GaussMarkovSeries(gm, H, seed=3, stream=2).block(40).tobytes()
    with pytest.raises(ValueError, match="read-only"):
        a.block(40)[0] = 1.0


@pytest.mark.parametrize(("low", "high"), [(-math.inf, math.inf), (0.1, 0.5)])
def test_gauss_markov_blocks_are_the_recurrence_step_by_step(low, high):
    """The compiled blocks against the recurrence written out in Python floats, across
    block boundaries: the same values bit for bit (the same operations in the same order)."""
    from eely_sim_node.world import STREAM_CURRENT, stream_normals

    gm = GaussMarkov(mean=0.3, std=0.2, time_constant=0.5, low=low, high=high)
    series = GaussMarkovSeries(gm, H, seed=7, stream=STREAM_CURRENT)
    got = series.series(3 * BLOCK)
    a = math.exp(-H / gm.time_constant)
    c = gm.std * math.sqrt(1.0 - a * a)
    want = []
    x = 0.0
    for b in range(3):
        n = stream_normals(7, STREAM_CURRENT, b, 1)[:, 0].tolist()
        for k in range(BLOCK):
            x = (min(max(gm.mean + gm.std * n[0], low), high) if b == k == 0 else
                 min(max(gm.mean + a * (x - gm.mean) + c * n[k], low), high))
            want.append(x)
    assert got.tolist() == want
    if math.isfinite(low):
        assert got.min() == low and got.max() == high     # the bounds were met


def test_current_is_linear_between_steps_and_points_where_it_should():
    world = load_scenario("IV", {"world.current.direction_deg": 30.0,
                                 "world.current.elevation_deg": 0.0}).world
    cur = WorldCurrent(world.current, H, world.seed)
    k = BLOCK - 1                                    # across a block boundary
    v, dv = cur.stages(k, 0.0)
    v0, v1 = cur.velocity(k), cur.velocity(k + 1)
    np.testing.assert_allclose(v, [v0, v0 + 0.5 * (v1 - v0), v0 + 0.75 * (v1 - v0)],
                               rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(dv, np.tile((v1 - v0) / H, (3, 1)), rtol=1e-12)
    speed = cur.speed.at(k)
    np.testing.assert_allclose(v0, speed * np.array([math.cos(math.radians(30.0)),
                                                     math.sin(math.radians(30.0)), 0.0]),
                               rtol=1e-14)
    assert 0.1 <= speed <= 0.5


def test_depth_profile_scales_the_speed_at_the_base_depth():
    world = load_scenario("IV", {"world.current.depth_gradient_per_m": 0.1,
                                 "world.current.reference_depth_m": 2.0}).world
    cur = WorldCurrent(world.current, H, world.seed)
    v_ref, _ = cur.stages(10, 2.0)
    v_deep, _ = cur.stages(10, 7.0)
    np.testing.assert_allclose(v_deep, 1.5 * v_ref, rtol=1e-15)
    v_none, _ = cur.stages(10, -20.0)                 # 1 + 0.1 (-22) < 0: still water
    assert np.all(v_none == 0.0)


# --------------------------------------------------------------------------- actuators


def _actuators(**kw) -> Actuators:
    faults = kw.pop("faults", ())
    model = ActuatorModel(**{"saturation": False, "lag": False, **kw}, faults=faults)
    return Actuators(model, load_parameters().actuator_limits, np.ones(7), 8, H_NS)


def test_saturation_is_applied_exactly():
    act = _actuators(saturation=True)
    u = np.array([-100.0, 100.0, 5.0, -30.0, 40.0, 39.9, -29.9, 60.0, -60.0, 1.0, 0, 0, 0, 0,
                  -50.0])
    out = act.apply(0, u)
    np.testing.assert_array_equal(out, [-30.0, 40.0, 5.0, -30.0, 40.0, 39.9, -29.9, 50.0,
                                        -50.0, 1.0, 0, 0, 0, 0, -50.0])


def test_lag_is_exact_over_each_step():
    """A step command c from rest: f(k h) = c (1 - e^(-k h / T)) at every step instant."""
    act = _actuators(lag=True)
    c = np.array([10.0, -5.0, 1.0, 0.0, 2.0, 3.0, -4.0])
    u = np.concatenate([c, np.ones(8)])
    for k in range(1, 400):
        out = act.apply(k - 1, u)
        np.testing.assert_allclose(out[:7], c * (1.0 - math.exp(-k * H / 0.1)), rtol=1e-12,
                                   atol=1e-14)
        np.testing.assert_array_equal(out[7:], 1.0)          # joint torques: no lag


def test_rate_limit_is_exact():
    act = _actuators(rate_limit=True)                        # 400 N/s: 0.8 N per step
    u = np.concatenate([np.full(7, 10.0), np.zeros(8)])
    for k in range(1, 20):
        out = act.apply(k - 1, u)
        np.testing.assert_allclose(out[:7], min(0.8 * k, 10.0), rtol=1e-12)
    for k in range(20, 40):
        out = act.apply(k - 1, u)
    np.testing.assert_allclose(out[:7], 10.0, rtol=1e-12)


def test_a_dead_thruster_delivers_zero_from_its_fault_on():
    act = _actuators(faults=(Fault("thruster", 3, 0.01, 0.0), Fault("thruster", 1, 0.02, 0.5)))
    u = np.concatenate([np.arange(1.0, 8.0), np.zeros(8)])
    for k in range(12):
        out = act.apply(k, u)
        assert out[3] == (0.0 if k >= 5 else 4.0)            # t = 0.01 s is step 5
        assert out[1] == (1.0 if k >= 10 else 2.0)
        assert out[0] == 1.0 and out[6] == 7.0


@pytest.mark.parametrize("stuck", [(3,), (3, 6)])
def test_a_stuck_joint_holds_its_angle_and_the_brake_torque_is_the_holding_one(stuck):
    """One stuck joint (its brake torque a division) and two (a 2 x 2 solve)."""
    plant = _plant({"actuators": {"saturation": False, "lag": False,
                                  "faults": [{"joint": f"joint{j}", "t": 0.1} for j in stuck]}})
    model = plant.model
    lay = model.layout
    held = [j - 1 for j in stuck]
    u = np.concatenate([np.zeros(7), 2.0 * np.ones(8)])
    for _ in range(50):
        plant.advance(u)
    q_at_fault = plant.x[lay.q][held]
    assert np.all(np.abs(plant.x[lay.q_dot][held]) > 1e-4)     # they were moving
    for _ in range(200):
        x_before = plant.x.copy()
        plant.advance(u)
        # the torques delivered to the held joints make their accelerations zero at the
        # step's start
        acc = model.forward_dynamics(x_before, plant.delivered)
        assert np.all(np.abs(acc[[6 + j for j in held]]) < 1e-9)
        assert np.all(plant.delivered[[7 + j for j in held]] != 2.0)
    assert np.array_equal(plant.x[lay.q][held], q_at_fault)
    assert np.all(plant.x[lay.q_dot][held] == 0.0)
    assert abs(plant.x[lay.q][0] - plant.x0[lay.q][0]) > 1e-3   # the others move on


# --------------------------------------------------------------------------- sensors


def _sensors(**channels: SensorChannel) -> Sensors:
    return Sensors(channels, layout(8), H, seed=7)


def test_sensor_noise_and_bias_have_their_settings():
    lay = layout(8)
    s = _sensors(position=SensorChannel(noise_std=0.01),
                 joint_angle=SensorChannel(bias_std=0.02, bias_time_constant=0.5),
                 attitude=SensorChannel(noise_std=math.radians(0.5)))
    x = np.zeros(lay.n_x)
    x[lay.p_b] = [1.0, 0.0, 0.0, 0.0]
    n = 100_000
    err = np.empty((n, lay.n_x))
    angle = np.empty(n)
    for k in range(n):
        y = s.measure(k, x)
        err[k] = y - x
        dq = quat_multiply(np.array([1.0, 0.0, 0.0, 0.0]) * [1, -1, -1, -1], y[lay.p_b])
        angle[k] = 2 * math.asin(min(1.0, float(np.linalg.norm(dq[1:]))))
    pos = err[:, lay.t_b]
    assert pos.std() == pytest.approx(0.01, rel=0.02) and abs(pos.mean()) < 4 * 0.01 / math.sqrt(3 * n)
    bias = err[:, lay.q]
    n_eff = n * H / (2 * 0.5) * 8
    assert bias.std() == pytest.approx(0.02, rel=0.1) and abs(bias.mean()) < 4 * 0.02 / math.sqrt(n_eff)
    assert _autocorrelation_time(bias[:, 0], H) == pytest.approx(0.5, rel=0.15)
    # the attitude error is a rotation of 3 independent N(0, s) angles: E[angle^2] = 3 s^2
    assert math.sqrt(np.mean(angle ** 2)) == pytest.approx(math.sqrt(3) * math.radians(0.5),
                                                           rel=0.02)
    assert np.all(err[:, lay.nu_b] == 0.0) and np.all(err[:, lay.q_dot] == 0.0)  # not listed


def test_latency_and_sample_and_hold_shift_the_signal_by_their_steps():
    lay = layout(8)
    s = _sensors(position=SensorChannel(latency_steps=5),
                 joint_rate=SensorChannel(period_steps=10),
                 linear_velocity=SensorChannel(period_steps=4, latency_steps=3))
    xs = [np.full(lay.n_x, float(k)) for k in range(60)]
    for x in xs:
        x[lay.p_b] = [1.0, 0.0, 0.0, 0.0]
    for k, x in enumerate(xs):
        y = s.measure(k, x)
        assert np.all(y[lay.t_b] == max(k - 5, 0))
        assert np.all(y[lay.q_dot] == 10 * (k // 10))
        j = max(k - 3, 0)
        assert np.all(y[lay.nu_b][:3] == 4 * (j // 4))
        assert np.all(y[lay.nu_b][3:] == k) and np.all(y[lay.q] == k)   # the others: now
    with pytest.raises(ValueError, match="steps go in order"):
        s.measure(100, xs[0])


def test_without_sensors_the_state_topics_carry_the_truth():
    plant = _plant({"actuators": {"lag": True}})
    s = plant.sample()
    assert s.x is s.truth
    plant = _plant({"sensors": {"position": {"noise_std": 0.01}}})
    s = plant.sample()
    assert not np.array_equal(s.x, s.truth) and np.array_equal(s.x[3:], s.truth[3:])


def test_an_empty_world_is_the_perfect_world_bit_for_bit():
    a = Plant.from_scenario(load_scenario("III", duration=1.0))
    b = _plant({"seed": 4}, duration=1.0)
    rng = np.random.default_rng(0)
    for _ in range(100):
        u = rng.normal(size=15)
        a.advance(u)
        b.advance(u)
    assert a.x.tobytes() == b.x.tobytes()


def test_plant_world_reset_replays_the_same_run():
    plant = _plant({"seed": 9, "current": {"speed": {"mean": 0.3, "std": 0.1}},
                    "actuators": {"lag": True},
                    "sensors": {"position": {"noise_std": 0.01, "bias_std": 0.01}}})
    u = np.ones(15)

    def run() -> list[bytes]:
        out = []
        for _ in range(30):
            out.append(plant.sample().x.tobytes())
            plant.advance(u)
        return out

    first = run()
    plant.reset()
    assert run() == first


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(("over", "message"), [
    ({"world.seed": -1}, r"world.seed: must be an integer in \[0, 2\^63\)"),
    ({"world.current.speed.std": -0.1}, r"world.current.speed.std: must be in \[0, 5\]"),
    ({"world.current.speed.mean": 9.0}, r"world.current.speed.mean: must be in \[0.1, 0.5\]"),
    ({"world.sensors.position.rate_hz": 7.0},
     r"world.sensors.position.rate_hz: must divide the control rate 500 Hz"),
    ({"world.sensors.position.rate_hz": 1000.0},
     r"world.sensors.position.rate_hz: must be in \(0, 500"),
    ({"world.sensors.position.latency_steps": 2.5},
     r"world.sensors.position.latency_steps: must be an integer in \[0, 10000\]"),
    ({"world.uncertainty.drag": {"dist": "normal", "mean": 1.0, "std": 0.1}},
     r"world.uncertainty.drag.dist: a normal law is unbounded .* use truncated_normal"),
    ({"world.uncertainty.drag.low": -0.5}, r"world.uncertainty.drag.low: must be in \[0, 10\]"),
    ({"world.uncertainty.buoyancy_ratio": 3.0},
     r"world.uncertainty.buoyancy_ratio: must be in \[0.5, 1.5\]"),
    ({"world.actuators.faults.0.thruster": "thruster9"},
     r"world.actuators.faults\[0\].thruster: must be a thruster name \(thruster1, .*\[1, 7\]"),
    ({"world.actuators.faults.0.efficiency": 1.5},
     r"world.actuators.faults\[0\].efficiency: must be in \[0, 1\]"),
    ({"world.actuators.lag": "yes"}, r"world.actuators.lag: must be true or false"),
    ({"world.sensors.sonar": {}}, r"world.sensors.sonar: unknown key; allowed: angular_veloc"),
    ({"world.wind": 1}, r"world.wind: unknown key; allowed: actuators, current, seed"),
    ({"current": [0.1, 0.0, 0.0]}, r"world.current: give the current once"),
])
def test_bad_world_values_name_the_field_and_the_range(over, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario("IV", over)


def test_parameter_file_actuator_limits_are_validated(tmp_path):
    import yaml

    from eely_model.errors import ParameterError
    from eely_model.parameters import default_parameter_path, load_parameters
    data = yaml.safe_load(default_parameter_path().read_text())
    data["actuator_limits"]["thrust_n"] = [5.0, 40.0]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ParameterError, match=r"actuator_limits.thrust_n\[0\].*\(-inf, 0\] N"):
        load_parameters(bad)
    data["actuator_limits"]["thrust_n"] = [-5.0, 40.0]
    data["actuator_limits"]["time_constant_s"] = -1
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ParameterError, match=r"actuator_limits.time_constant_s"):
        load_parameters(bad)


def _lfilter_columns(drive, a, z0):
    """``y[k] = a_j y[k-1] + d[k]`` down each column by scipy.signal.lfilter (b = [1],
    a = [1, -a_j], zi = z0_j): the reference of the sensors' bias recurrence."""
    from scipy.signal import lfilter

    out = np.empty_like(drive)
    for j in range(drive.shape[1]):
        out[:, j] = lfilter([1.0], [1.0, -a[j]], drive[:, j:j + 1], axis=0,
                            zi=z0[j:j + 1][None, :])[0][:, 0]
    return out


def test_the_sensors_bias_is_scipys_lfilter_byte_for_byte():
    """sensor_errors' bias recurrence against scipy.signal.lfilter column by column, the
    white noise added as numpy adds it: the same bytes, signs of zero included (columns of
    zeros and of -0.0, a = 1, a = 0, a in (0, 1)), in a first block (b[0] = s n1[0] from 0)
    and a later one (from a b_end)."""
    from eely_sim_node.world import sensor_errors

    rng = np.random.default_rng(11)
    n1 = rng.normal(size=(500, 7))
    n1[:, 4] = -0.0
    n = np.concatenate([n1, rng.normal(size=(500, 7))], axis=1)
    c = np.array([1.0, 1e-3, 0.0, 1.0, 1.0, 1.0, 5.0])
    std = np.array([2.0, 1e-3, 0.0, 0.5, 1.0, 3.0, 5.0])
    a = np.array([0.999, 0.5, 1.0, 1.0, 1.0, np.exp(-0.002 / 0.3), 0.0])
    noise = np.array([0.1, 0.0, 1.0, 0.0, 0.0, 2.0, 0.3])
    for first in (True, False):
        bias_end = rng.normal(size=7)
        drive = c * n1
        if first:
            drive[0] = std * n1[0]
        z0 = np.zeros(7) if first else a * bias_end
        bias = _lfilter_columns(drive, a, z0)
        want = noise * n[:, 7:] + bias
        e, errors = np.empty((500, 7)), np.empty((500, 5))
        got_end = bias_end.copy()
        sensor_errors(n, noise, c, std, a, got_end, first, True, e, errors)
        for j in range(7):
            assert e[:, j].tobytes() == want[:, j].tobytes(), (first, j)
        assert errors.tobytes() == np.ascontiguousarray(want[:, :5]).tobytes()
        assert got_end.tobytes() == bias[-1].tobytes()


def _block_by_whole_arrays(s, b, bias_end):
    """A sensor block's errors, rows and last bias as numpy's whole-array operations give
    them (the formulation before the block's compiled pass): the reference it must equal."""
    from eely_sim_node.world import BLOCK, STREAM_SENSORS, stream_normals

    n = stream_normals(s.seed, STREAM_SENSORS, b, 2 * s.n_e)
    ne = s.n_e
    e = s.noise * n[:, ne:]
    if s.biased:
        drive = s.bias_c * n[:, :ne]
        if b == 0:
            drive[0] = s.bias_std * n[0, :ne]
        z0 = np.zeros(ne) if b == 0 else s.bias_a * bias_end
        bias = _lfilter_columns(drive, s.bias_a, z0)
        bias_end = bias[-1].copy()
        e = e + bias
    ks = np.arange(b * BLOCK, (b + 1) * BLOCK)[:, None] - s.latency[None, :]
    rows = (s.period[None, :] * (np.maximum(ks, 0) // s.period[None, :])) % s.depth
    return np.ascontiguousarray(e[:, :s.lay.n_x]), rows, bias_end


@pytest.mark.parametrize(("sensors", "biased", "shifted"), [
    (None, True, True),                                       # IV's: biased, delayed, held
    ({"joint_angle_deg": {"noise_std": 0.01, "rate_hz": 100.0},
      "attitude_deg": {"noise_std": 0.05}}, False, True),     # no bias, held
    ({"joint_angle_deg": {"noise_std": 0.01}}, False, False), # noise only, every step
])
def test_sensor_blocks_are_the_whole_array_formulation_byte_for_byte(sensors, biased, shifted):
    """Sensors._load's compiled pass (errors and bias in one loop, the rows of sample and
    hold), chunk after chunk, gives the bytes of numpy's whole-array formulation of each
    block, the bias carried across chunks and blocks; its buffers are filled in place."""
    from eely_sim_node.world import SENSOR_CHUNK

    over = {} if sensors is None else {"world.sensors": sensors}
    plant = Plant.from_scenario(load_scenario("IV", over, 1.0))
    s = plant.world.sensors
    buffers = (s._errors, s._rows)
    bias_end = np.zeros(s.n_e)
    per = BLOCK // SENSOR_CHUNK
    assert per * SENSOR_CHUNK == BLOCK and per > 1
    c = 0
    for b in range(3):
        errors, rows, bias_end = _block_by_whole_arrays(s, b, bias_end)
        for part in range(per):
            s._load(c)
            cut = slice(part * SENSOR_CHUNK, (part + 1) * SENSOR_CHUNK)
            assert s._errors.tobytes() == errors[cut].tobytes(), (b, part)
            if s.shifted:
                assert np.array_equal(s._rows, rows[cut]), (b, part)
            assert s._errors is buffers[0] and s._rows is buffers[1]
            c += 1
        assert s._bias_end.tobytes() == bias_end.tobytes(), b
    assert (s.biased, s.shifted) == (biased, shifted)
    with pytest.raises(ValueError, match=r"sensors: chunk 2 after chunk 11 \(in order\)"):
        s._load(2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_taken_rows_steps_on_as_the_closed_form_gives(seed):
    """taken_rows' running sample (one division per entry and chunk) against the closed
    form ``P floor(max(k - L, 0) / P) mod depth`` for random periods and latencies, from
    chunks that start before, at and long after every latency."""
    from eely_sim_node.world import taken_rows

    rng = np.random.default_rng(seed)
    period = rng.integers(1, 60, size=29)
    latency = rng.integers(0, 40, size=29)
    period[:3], latency[:3] = 1, 0                   # channels given at every step
    depth = int((period + latency).max())
    for k0 in (0, 7, int(latency.max()), 1024, 10_007, 250 * 500 - 64):
        got = np.full((300, 29), -1, dtype=np.int64)
        taken_rows(k0, period, latency, depth, got)
        ks = np.arange(k0, k0 + 300)[:, None] - latency[None, :]
        want = (period[None, :] * (np.maximum(ks, 0) // period[None, :])) % depth
        assert np.array_equal(got, want), k0


@pytest.mark.parametrize("shape", [(1024, 64), (4096, 1), (7, 3, 5), (1,)])
def test_standard_normals_are_numpys_draws_and_leave_the_same_state(shape):
    from eely_sim_node.world import rng, standard_normals

    for seed in range(6):
        ours, numpys = rng(seed, 8, seed), rng(seed, 8, seed)
        for _ in range(3):                             # chunk after chunk, in order
            got = np.full(shape, np.nan)
            want = np.empty(shape)
            standard_normals(ours, got)
            numpys.standard_normal(out=want)
            assert got.tobytes() == want.tobytes(), (seed, shape)
        assert ours.bit_generator.state == numpys.bit_generator.state
        assert ours.standard_normal() == numpys.standard_normal()   # and numpy goes on alike
