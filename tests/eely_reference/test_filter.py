import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eely_reference import (
    FilterOutput,
    ReferenceError,
    ReferenceGenerator,
    ReferenceParameters,
    SetpointSchedule,
    ThirdOrderFilter,
)


def _ode(t, y, omega, lam, delta, r):
    nu, eta, eta_dot = y
    return [omega * (r - nu), eta_dot,
            omega ** 2 * (nu - eta) - 2 * lam * omega * eta_dot - delta * abs(eta_dot) * eta_dot]


@pytest.mark.parametrize("omega", [0.15, 0.4, 0.75])
def test_filter_matches_solve_ivp(omega):
    """[9.1]: the discrete filter against scipy on the same ODE, set-point switching at 5 s."""
    h = 0.002
    f = ThirdOrderFilter(np.array([omega]), np.array([0.3]))
    sched = SetpointSchedule([0.3], [(5.0, [2.0])])
    steps = 10_000
    values = np.empty(steps)
    rates = np.empty(steps)
    for k in range(steps):
        out = f.output()
        values[k], rates[k] = out.value[0], out.rate[0]
        f.advance(sched(k * h), h)
    y0 = [0.3, 0.3, 0.0]
    a = solve_ivp(_ode, (0, 5.0), y0, args=(omega, 1.0, 1.0, 0.3), rtol=1e-11, atol=1e-12,
                  dense_output=True)
    b = solve_ivp(_ode, (5.0, steps * h), a.y[:, -1], args=(omega, 1.0, 1.0, 2.0), rtol=1e-11,
                  atol=1e-12, dense_output=True)
    t = np.arange(steps) * h
    ref = np.where(t < 5.0, a.sol(np.minimum(t, 5.0))[1], b.sol(np.maximum(t, 5.0))[1])
    ref_rate = np.where(t < 5.0, a.sol(np.minimum(t, 5.0))[2], b.sol(np.maximum(t, 5.0))[2])
    assert np.max(np.abs(values - ref)) < 1e-6
    assert np.max(np.abs(rates - ref_rate)) < 1e-6


def test_output_and_advance_in_one_call_equal_output_then_advance():
    """The generator's and supervisor's one call, bit for bit the two calls, over setpoint
    switches, the quadratic damping's sign changes and a varying step."""
    rng = np.random.default_rng(7)
    omega = np.array([0.15, 0.4, 0.75])
    one = ThirdOrderFilter(omega, np.array([0.1, -0.2, 0.3]), lam=1.0, delta=1.0)
    two = ThirdOrderFilter(omega, np.array([0.1, -0.2, 0.3]), lam=1.0, delta=1.0)
    setpoint = np.zeros(3)
    for k in range(3000):
        if k % 400 == 0:
            setpoint = rng.normal(size=3)
        h = 0.002 if k % 7 else 0.001
        got = one.output_and_advance(setpoint, h)
        want = two.output()
        two.advance(setpoint, h)
        for a, b in zip(got, want, strict=True):
            assert np.array_equal(a, b)
        assert np.array_equal(one.state, two.state)
    assert np.ptp(one.state[2]) > 0.0                 # the filter moved


def test_run_of_many_steps_equals_as_many_single_calls():
    """:meth:`ThirdOrderFilter.run` (the batched ticker's call): every output and state bit
    for bit those of the step-by-step calls, across set-point switches."""
    rng = np.random.default_rng(11)
    omega = np.array([0.15, 0.4, 0.75, 1.0])
    batch = ThirdOrderFilter(omega, np.array([0.1, -0.2, 0.3, 0.0]))
    single = ThirdOrderFilter(omega, np.array([0.1, -0.2, 0.3, 0.0]))
    setpoints = np.repeat(rng.normal(size=(6, 4)), 250, axis=0)      # (1500, 4)
    for chunk in (setpoints[:1], setpoints[1:700], setpoints[700:]):
        start = batch.state.copy()
        outputs, states = batch.run(chunk, 0.002)
        assert outputs.shape == (len(chunk), 3, 4) and states.shape == (len(chunk) + 1, 3, 4)
        assert np.array_equal(states[0], start)
        for k, r in enumerate(chunk):
            assert np.array_equal(states[k], single.state)
            want = single.output_and_advance(r, 0.002)
            for row, w in zip(outputs[k], want, strict=True):
                assert np.array_equal(row, w)
        assert np.array_equal(batch.state, single.state)
        assert np.array_equal(states[-1], single.state)
    assert np.ptp(single.state[2]) > 0.0                # the filter moved


def test_schedule_at_many_times_equals_the_single_lookups():
    sched = SetpointSchedule([0.0, 1.0], [(0.0, [1.0, 2.0]), (10.0, [3.0, 4.0]),
                                          (20.0, [5.0, 6.0])])
    late = SetpointSchedule([7.0], [(5.0, [8.0])])
    times = np.array([0.0, 1e-9, 4.999, 5.0, 9.999, 10.0, 19.0, 20.0, 1e9])
    for s in (sched, late):
        got = s.at(times)
        assert got.shape == (times.size, s.size)
        for t, row in zip(times, got, strict=True):
            assert np.array_equal(row, s(float(t)))


def test_filter_starts_at_rest_and_settles():
    f = ThirdOrderFilter(np.array([0.5, 0.5]), np.array([1.0, -1.0]))
    out = f.output()
    np.testing.assert_array_equal(out.value, [1.0, -1.0])
    np.testing.assert_array_equal(out.rate, [0.0, 0.0])
    np.testing.assert_array_equal(out.accel, [0.0, 0.0])
    for _ in range(40_000):
        f.advance(np.array([3.0, 0.0]), 0.002)
    out = f.output()
    np.testing.assert_allclose(out.value, [3.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(out.rate, [0.0, 0.0], atol=1e-6)


def test_accel_output_is_the_ode():
    f = ThirdOrderFilter(np.array([0.4]), np.array([0.0]))
    for _ in range(500):
        f.advance(np.array([1.0]), 0.002)
    out = f.output()
    nu = f.state[0, 0]
    expected = 0.16 * (nu - out.value[0]) - 0.8 * out.rate[0] - abs(out.rate[0]) * out.rate[0]
    assert out.accel[0] == pytest.approx(expected, rel=1e-12)


def test_filter_rejects_bad_parameters():
    with pytest.raises(ReferenceError, match="omega"):
        ThirdOrderFilter(np.array([0.0]), np.array([0.0]))
    with pytest.raises(ReferenceError, match="initial"):
        ThirdOrderFilter(np.array([1.0]), np.array([np.nan]))
    with pytest.raises(ReferenceError, match="lambda"):
        ThirdOrderFilter(np.array([1.0]), np.array([0.0]), lam=-1.0)


def test_schedule_piecewise_constant_and_validation():
    s = SetpointSchedule([0.0, 0.0], [(10.0, [1.0, 2.0]), (60.0, [3.0, 4.0])])
    np.testing.assert_array_equal(s(0.0), [0, 0])
    np.testing.assert_array_equal(s(9.999), [0, 0])
    np.testing.assert_array_equal(s(10.0), [1, 2])
    np.testing.assert_array_equal(s(59.0), [1, 2])
    np.testing.assert_array_equal(s(1e9), [3, 4])
    with pytest.raises(ReferenceError, match=r"setpoints\[1\]\.t"):
        SetpointSchedule([0.0], [(10.0, [1.0]), (5.0, [2.0])])
    with pytest.raises(ReferenceError, match=r"setpoints\[0\]\.value"):
        SetpointSchedule([0.0], [(10.0, [1.0, 2.0])])


def test_generator_outputs_then_advances():
    gen = ReferenceGenerator({"joints": SetpointSchedule(np.zeros(8), [(0.0, np.ones(8))])},
                             ReferenceParameters(), 0.002)
    first = gen.step(0.0)
    np.testing.assert_array_equal(first["joints"].value, np.zeros(8))
    second = gen.step(0.002)
    assert np.all(second["joints"].value >= 0.0)
    assert np.all(second["joints"].accel > 0.0)
    gen.reset()
    np.testing.assert_array_equal(gen.step(0.0)["joints"].value, np.zeros(8))


def test_generator_run_restore_and_no_channel():
    """:meth:`ReferenceGenerator.run` then :meth:`restore` to its state before a step: the
    step again gives the same references; a generator without channels runs to empty
    references; a state of the wrong shape is named."""
    gen = ReferenceGenerator({"joints": SetpointSchedule(np.zeros(8), [(0.0, np.ones(8))])},
                             ReferenceParameters(), 0.002)
    refs, states = gen.run([0.0, 0.002, 0.004])
    assert states["joints"].shape == (4, 3, 8)
    gen.restore({"joints": states["joints"][1]})
    again = gen.step(0.002)["joints"]
    for a, b in zip(again, refs[1]["joints"], strict=True):
        assert np.array_equal(a, b)
    assert np.array_equal(gen.filters["joints"].state, states["joints"][2])
    with pytest.raises(ReferenceError, match=r"states\[joints\]: expected \(3, 8\)"):
        gen.restore({"joints": np.zeros((3, 7))})
    empty = ReferenceGenerator({}, ReferenceParameters(), 0.002)
    assert empty.run([0.0, 0.002]) == ([{}, {}], {})


def test_generator_run_of_two_channels_is_its_steps_bit_for_bit():
    """Two channels in one run: every time's references are the steps', channel by channel."""
    schedules = {"joints": SetpointSchedule(np.zeros(8), [(0.0, np.ones(8)), (0.01, -np.ones(8))]),
                 "sigma": SetpointSchedule(np.array([0.3]), [(0.004, np.array([0.7]))])}
    gen = ReferenceGenerator(schedules, ReferenceParameters(), 0.002)
    times = [0.002 * i for i in range(12)]
    refs, _ = gen.run(times)
    gen.reset()
    for t, ref in zip(times, refs, strict=True):
        step = gen.step(t)
        assert list(ref) == ["joints", "sigma"] == list(step)
        for name in step:
            assert isinstance(ref[name], FilterOutput)
            for a, b in zip(ref[name], step[name], strict=True):
                assert np.array_equal(a, b)
