"""The state estimator: its correction against the textbook's, latency, consistency."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from eely_model import load_model
from eely_model.layout import StateLayout
from eely_model.scenario import EstimationOptions, initial_state, load_scenario
from eely_model.world import SensorChannel
from eely_osf_controller import load_gains
from eely_osf_controller.errors import ControllerError
from eely_osf_controller.estimation import (
    EstimatorBuffers,
    StateEstimator,
    correct,
    correct_rows,
    estimate_snapshot,
    keep_estimate,
    model_rate,
    predict,
    restore_estimate,
    rotate_by,
    rotation_error,
    sample_step,
)


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.standard_normal((n, n))
    return a @ a.T + n * np.eye(n)


@pytest.mark.parametrize(("n", "bias_rows"), [(12, -1), (15, 12)])
def test_a_correction_is_the_textbook_kalman_gain_and_covariance(n: int, bias_rows: int
                                                                 ) -> None:
    """Rows 6-8 measured (``H = [0 0 I 0]``), or rows 6-8 plus rows 12-14, a velocity and its
    sensor's bias (``H = [0 0 I 0 I]``)."""
    rng = np.random.default_rng(3)
    p = _spd(rng, n)
    r = rng.standard_normal(3)
    var = np.array([0.5, 1.0, 2.0])
    h = np.zeros((3, n))
    h[np.arange(3), np.arange(6, 9)] = 1.0
    if bias_rows >= 0:
        h[np.arange(3), np.arange(bias_rows, bias_rows + 3)] = 1.0
    s = h @ p @ h.T + np.diag(var)
    k = p @ h.T @ np.linalg.inv(s)
    joseph = (np.eye(n) - k @ h) @ p @ (np.eye(n) - k @ h).T + k @ np.diag(var) @ k.T
    delta, post, nis = correct_rows(p, 6, r, var, bias_rows)
    np.testing.assert_allclose(delta, k @ r, rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(post, (np.eye(n) - k @ h) @ p, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(post, joseph, rtol=1e-10, atol=1e-12)
    assert nis == pytest.approx(float(r @ np.linalg.inv(s) @ r), rel=1e-12)
    assert np.all(np.linalg.eigvalsh(post) > 0.0)
    np.testing.assert_array_equal(post, post.T)


def test_the_prediction_propagates_the_covariance_through_the_dense_transition() -> None:
    """``P+ = F P F^T + Q`` with ``F`` written out dense from the module docstring's
    ``A``, against the prediction's product of ``F``'s nonzero entries alone."""
    model = load_model()
    n_q = model.n_joints
    rng = np.random.default_rng(3)
    est = StateEstimator(model, _channels(True), 0.002)
    plan, h = est.plan, 0.002
    x = initial_state(model, load_scenario("III"))
    x[7 + n_q:] = rng.standard_normal(6 + n_q)              # velocities, joint rates
    quat = rng.standard_normal(4)
    x[3:7] = quat / np.linalg.norm(quat)                    # an attitude of every axis
    p = _spd(rng, 15)
    p_joint = np.stack([_spd(rng, 2) for _ in range(n_q)])
    _, _, pb, _ = predict(plan, x, np.zeros(3), p, p_joint, np.zeros(model.n_state))

    def skew(v: np.ndarray) -> np.ndarray:
        return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])

    w, xyz = x[3], x[4:7]                                   # R(p) of the unit quaternion
    rot = np.eye(3) + 2.0 * w * skew(xyz) + 2.0 * skew(xyz) @ skew(xyz)
    f = np.eye(15)
    f[0:3, 6:9] += h * rot                                  # dt_dot = R dv - R [v]x dtheta
    f[0:3, 3:6] -= h * rot @ skew(x[7 + n_q:10 + n_q])
    f[3:6, 3:6] -= h * skew(x[10 + n_q:13 + n_q])           # dtheta_dot = -[w]x dtheta + dw
    f[3:6, 9:12] += h * np.eye(3)
    f[12:15, 12:15] = plan.bias_a * np.eye(3)               # b <- a b
    want = f @ p @ f.T + np.diag(plan.q_base)
    np.testing.assert_allclose(pb, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    assert np.array_equal(pb, pb.T)


def test_a_scalar_correction_by_hand() -> None:
    """Prior variance 4, measurement variance 1: gain 4/5, posterior variance 4/5."""
    delta, post, nis = correct_rows(np.diag([4.0, 9.0]), 0, np.array([1.0]), np.array([1.0]),
                                    -1)
    assert delta == pytest.approx([0.8, 0.0])
    assert post == pytest.approx(np.diag([0.8, 9.0]))
    assert nis == pytest.approx(0.2)


def test_a_rotation_error_undoes_the_rotation() -> None:
    rng = np.random.default_rng(5)
    p = rng.standard_normal(4)
    p /= np.linalg.norm(p)
    dth = 0.3 * rng.standard_normal(3)
    y = rotate_by(p, dth)
    assert np.linalg.norm(y) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(rotation_error(p, y), dth, atol=1e-14)
    # the sign of a quaternion does not matter: the shorter way round
    np.testing.assert_allclose(rotation_error(p, -y), dth, atol=1e-14)
    np.testing.assert_allclose(rotation_error(p, p), np.zeros(3), atol=1e-15)


def test_a_channel_gives_a_new_sample_at_its_rate_and_late() -> None:
    given = {k: sample_step(k, 50, 10) for k in range(130) if sample_step(k, 50, 10) >= 0}
    assert given == {0: 0, 60: 50, 110: 100}
    assert [sample_step(k, 1, 0) for k in range(4)] == [0, 1, 2, 3]


def _channels(latency: bool) -> dict[str, SensorChannel]:
    return {"position": SensorChannel(noise_std=0.01, period_steps=50,
                                      latency_steps=10 if latency else 0),
            "attitude": SensorChannel(noise_std=math.radians(0.05), period_steps=5),
            "linear_velocity": SensorChannel(noise_std=0.005, period_steps=10,
                                             latency_steps=5 if latency else 0),
            "angular_velocity": SensorChannel(noise_std=math.radians(0.05)),
            "joint_angle": SensorChannel(noise_std=math.radians(0.01)),
            "joint_rate": SensorChannel(noise_std=math.radians(0.1))}


def _reading(lay: StateLayout, samples: list[np.ndarray], k: int,
             channels: dict[str, SensorChannel]) -> np.ndarray:
    """What the sensors give at step k: each channel's sample of the step it was taken at."""
    parts = {"position": lay.t_b, "attitude": lay.p_b, "linear_velocity": lay.v_b,
             "angular_velocity": lay.omega_b, "joint_angle": lay.q, "joint_rate": lay.q_dot}
    y = samples[k].copy()
    for name, ch in channels.items():
        j = ch.period_steps * (max(k - ch.latency_steps, 0) // ch.period_steps)
        y[parts[name]] = samples[j][parts[name]]
    return y


def _late_run(n: int) -> tuple[StateLayout, list[np.ndarray], list[np.ndarray]]:
    """``n`` steps of III's model under random commands: noisy samples and the commands."""
    model = load_model()
    lay = StateLayout(model.n_joints)
    h = load_scenario("III").step
    rng = np.random.default_rng(11)
    x = initial_state(model, load_scenario("III"))
    samples, commands = [], []
    for k in range(n):
        noisy = x.copy()
        noisy[lay.t_b] += 0.01 * rng.standard_normal(3)
        dth = math.radians(0.05) * rng.standard_normal(3)
        noisy[lay.p_b] = rotate_by(x[lay.p_b], dth)
        noisy[lay.p_b.stop:] += 1e-3 * rng.standard_normal(lay.n_x - lay.p_b.stop)
        samples.append(noisy)
        u = 5.0 * rng.standard_normal(model.n_inputs)
        commands.append(u)
        x = model.step(k * h, x, u, h)
    return lay, samples, commands


def test_a_late_sample_ends_close_to_where_it_would_have_had_it_come_on_time() -> None:
    """The same samples, given late or on time: the same estimate but for the run forward's
    buffered accelerations.

    Position every 50 steps 10 late, linear velocity every 10 steps 5 late, against the
    same channels on time. Wherever both filters hold the same samples (k mod 50 >= 10
    and k mod 10 >= 5), the late one has run forward again from each late sample's step:
    before the first late sample is in, bit for bit; after, the pose and the joints within
    0.1 um (or urad), the velocities within 10 um/s, the covariance within 1e-9 relative
    (the buffered accelerations leave out the correction's effect on them for 5 or 10
    steps), while the position not yet in moves the estimate by millimetres.
    """
    model = load_model()
    lay, samples, commands = _late_run(130)
    h = load_scenario("III").step
    late = StateEstimator(model, _channels(True), h)
    on_time = StateEstimator(model, _channels(False), h)
    compared = 0
    for k in range(130):
        a = late.estimate(k, _reading(lay, samples, k, _channels(True)))
        b = on_time.estimate(k, _reading(lay, samples, k, _channels(False)))
        if (k % 50 >= 10 or k < 50) and (k % 10 >= 5 or k < 10):
            if k < 10:
                np.testing.assert_array_equal(a, b, err_msg=f"step {k}")
                np.testing.assert_array_equal(late.cov, on_time.cov, err_msg=f"step {k}")
            np.testing.assert_allclose(a[:lay.v_b.start], b[:lay.v_b.start], rtol=0.0,
                                       atol=1e-7, err_msg=f"step {k}")   # pose, joints
            np.testing.assert_allclose(a[lay.v_b.start:], b[lay.v_b.start:], rtol=0.0,
                                       atol=1e-5, err_msg=f"step {k}")   # velocities
            np.testing.assert_allclose(late.cov, on_time.cov, rtol=1e-9,
                                       atol=1e-9 * np.abs(on_time.cov).max(),
                                       err_msg=f"step {k}")
            compared += 1
        elif k % 50 < 10 and k >= 50:
            assert np.abs(a[lay.t_b] - b[lay.t_b]).max() > 1e-3   # the late position not in
        late.command(commands[k])
        on_time.command(commands[k])
    assert compared == 60              # steps 0-9, five of each ten to 49, 30 from 60 on


def test_a_late_sample_runs_forward_on_the_rates_buffered_when_each_step_came() -> None:
    """Step 60 gives the position of step 50 (10 late), by hand: step 50's prior corrected
    by its samples, steps 51-59 predicted with the rates buffered when each came and
    corrected by theirs, step 60 predicted with the model's rate at that new estimate of
    step 59 and corrected: the filter's estimate and buffers, bit for bit; the rates of
    steps 50-58 kept."""
    model = load_model()
    lay, samples, commands = _late_run(61)
    est = StateEstimator(model, _channels(True), load_scenario("III").step)
    for k in range(60):
        est.estimate(k, _reading(lay, samples, k, _channels(True)))
        est.command(commands[k])
    plan, depth = est.plan, est.depth
    before = EstimatorBuffers(*(a.copy() for a in est.buffers))
    y = _reading(lay, samples, 60, _channels(True))
    est.estimate(60, y)
    entries = (lay.t_b, lay.p_b, lay.v_b, lay.omega_b, lay.q, lay.q_dot)
    sample, taken = before.sample.copy(), before.taken.copy()
    taken[60 % depth] = 0
    for c in range(6):
        j = sample_step(60, int(plan.period[c]), int(plan.latency[c]))
        if j >= 0:
            sample[j % depth, entries[c]] = y[entries[c]]
            taken[j % depth, c] = 1
    assert taken[50 % depth, 0] == 1 and before.taken[50 % depth, 0] == 0
    nis = np.zeros(6)
    s = 50 % depth
    state = correct(plan, before.prior[s], before.prior_bias[s], before.prior_base[s],
                    before.prior_joint[s], sample[s], taken[s], nis)
    for k in range(51, 60):
        state = predict(plan, *state, before.rate[(k - 1) % depth])
        state = correct(plan, *state, sample[k % depth], taken[k % depth], nis)
    rate = model_rate(plan, state[0], before.command[59 % depth])
    state = correct(plan, *predict(plan, *state, rate), sample[60 % depth], taken[60 % depth],
                    nis)
    for got, want in zip((est.buffers.x, est.buffers.bias, est.buffers.p_base,
                          est.buffers.p_joint), state, strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(est.buffers.rate[59 % depth], rate)
    for k in range(50, 59):
        np.testing.assert_array_equal(est.buffers.rate[k % depth], before.rate[k % depth])
    assert not np.array_equal(rate, before.rate[59 % depth])   # slot 59's last was step 48's


def test_a_step_undone_and_taken_again_is_the_step_taken_once() -> None:
    """Each step estimated, undone (:func:`restore_estimate`) and estimated again, as the
    blocks of steps do with a step they do not commit: every buffer equal, bit for bit, to
    a filter that took each step once, through the late samples' runs forward (position
    10 steps late, linear velocity 5)."""
    model = load_model()
    lay = StateLayout(model.n_joints)
    h = load_scenario("III").step
    rng = np.random.default_rng(5)
    x0 = initial_state(model, load_scenario("III"))
    samples = [x0 + np.concatenate([np.zeros(7), 1e-3 * rng.standard_normal(lay.n_x - 7)])
               for _ in range(130)]
    once = StateEstimator(model, _channels(True), h)
    twice = StateEstimator(model, _channels(True), h)
    snap = estimate_snapshot(twice.buffers)
    for k in range(130):
        y = _reading(lay, samples, k, _channels(True))
        once.estimate(k, y)
        keep_estimate(twice.buffers, snap)
        first = twice.estimate(k, y)
        restore_estimate(twice.buffers, snap)
        assert twice.k == k - 1
        np.testing.assert_array_equal(twice.estimate(k, y), first)
        for i, (a, b) in enumerate(zip(once.buffers, twice.buffers, strict=True)):
            np.testing.assert_array_equal(a, b, err_msg=f"step {k}, buffer {i}")
        u = 5.0 * rng.standard_normal(model.n_inputs)
        once.command(u)
        twice.command(u)


def _closed_loop(seed: int, duration: float, settings: EstimationOptions,
                 dvl_bias: float = 0.0, blind: StateEstimator | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """III with noisy, slow and late sensors, GSTA on the estimate: NEES, errors, raw errors.

    ``dvl_bias``: the linear velocity's bias std [m/s] (time constant 1000 s). ``blind``: a
    second filter fed the same readings and commands, its estimate not used (returned
    errors are then ``[own position error, blind's]`` per step, and raw the bias error and
    its std).
    """
    from eely_bringup.runner import build_run  # noqa: PLC0415
    from eely_osf_controller.loop import active_mask  # noqa: PLC0415
    from eely_reference.loop import block_references  # noqa: PLC0415
    from eely_sim_node.lockstep import LockstepPlant  # noqa: PLC0415

    world = {"seed": seed, "sensors": {
        "position": {"noise_std": 0.01, "rate_hz": 10.0, "latency_steps": 10},
        "attitude_deg": {"noise_std": 0.05, "rate_hz": 100.0},
        "linear_velocity": {"noise_std": 0.005, "rate_hz": 50.0, "latency_steps": 5,
                            "bias_std": dvl_bias, "bias_time_constant_s": 1000.0},
        "angular_velocity_deg_s": {"noise_std": 0.05},
        "joint_angle_deg": {"noise_std": 0.01},
        "joint_rate_deg_s": {"noise_std": 0.1}}}
    scenario = load_scenario("III", {"duration": duration, "world": world})
    objs = build_run(scenario, "gsta", load_gains())
    ctrl, sup = objs.controller, objs.supervisor
    assert scenario.world is not None and sup is not None
    lay = StateLayout(ctrl.model.n_joints)
    loop = LockstepPlant(objs.plant, scenario.steps)
    est = StateEstimator(ctrl.model, scenario.world.sensors, scenario.step, settings)
    nees, errors, raw = [], [], []
    for k in range(scenario.steps):
        s = loop.sample()
        x = est.estimate(k, s.x)
        d = est.error(s.truth)
        nees.append(float(d @ np.linalg.solve(est.cov, d)))
        if blind is None:
            errors.append(d)
            raw.append(s.x[7:] - s.truth[7:])
        else:
            blind.estimate(k, s.x)
            errors.append(np.concatenate([d[:3], blind.error(s.truth)[:3]]))
            measured = s.x[lay.v_b] - s.truth[lay.v_b]
            raw.append(np.concatenate([est.bias, measured, np.sqrt(np.diag(est.bias_cov))]))
        refs = block_references(objs.ticker.tick_block(s.stamp_ns, 1), 0)
        ev = ctrl.evaluate(x, s.t)
        so = sup.step(x, ev)
        for name, o in zip(sup.names, so, strict=True):
            refs[name] = o.reference
        out = ctrl.step(s.stamp_ns, x, refs, active_mask(objs.task_specs,
                                                         [o.mode for o in so]), ev, t=s.t)
        loop.command(s.stamp_ns, out.u)
        est.command(out.u)
        if blind is not None:
            blind.command(out.u)
    return np.array(nees), np.array(errors), np.array(raw), est.n_d


def test_the_filter_is_not_overconfident_on_seeded_runs() -> None:
    """NEES averaged over 8 seeded runs: under its chi-square bound, and not far below.

    The world is the nominal model's with sensor noise, rates and latency only. The
    average over M runs of ``delta^T P^-1 delta`` is chi-square with ``M n_d`` degrees of
    freedom over M for a consistent filter [Bar-Shalom et al. 2001, 5.4.2]. It must stay
    under the band's 97.5 % bound at 90 % of the instants (the filter is not
    overconfident), and its mean over the runs at least 3/4 of ``n_d``: the random walk of
    the velocities makes the filter conservative there (their own NEES is below one), not
    blind. The estimate beats the raw sensors on every velocity.
    """
    settings = EstimationOptions("kalman", 0.02, 0.02, 0.1)
    runs = [_closed_loop(seed, 1.0, settings) for seed in range(8)]
    n_d = runs[0][3]
    nees = np.mean([r[0] for r in runs], axis=0)[100::20]
    m = len(runs)
    hi = stats.chi2.ppf(0.975, m * n_d) / m
    assert np.mean(nees <= hi) >= 0.9, (hi, np.round(nees, 1))
    assert nees.mean() >= 0.75 * n_d, np.round(nees, 1)
    errors = np.concatenate([r[1][100:] for r in runs])
    raw = np.concatenate([r[2][100:] for r in runs])
    n = (n_d - 12) // 2
    est_rms = np.sqrt(np.mean(errors[:, 6 + n:] ** 2, axis=0))
    raw_rms = np.sqrt(np.mean(raw[:, n:] ** 2, axis=0))
    assert np.all(est_rms < raw_rms), (est_rms, raw_rms)


def test_the_velocity_sensors_bias_is_estimated_and_keeps_the_position_on_the_fixes() -> None:
    """A DVL bias of 1 cm/s std: the filter that models it ends within three of its stds of
    the bias (the mean of the sensor's error over the last second, noise averaged out), and
    its position error over the last 4 s is a fraction of that of a filter told of no bias,
    which integrates the biased velocity between the fixes."""
    settings = EstimationOptions("kalman", 0.02, 0.02, 0.1)
    model = load_model()
    no_bias = _channels(True)                 # the same channels, no bias declared
    h = load_scenario("III").step
    blind_err, own_err = [], []
    for seed in (1, 2):
        blind = StateEstimator(model, no_bias, h, settings)
        _, errors, raw, _ = _closed_loop(seed, 10.0, settings, dvl_bias=0.01, blind=blind)
        bias, measured, std = raw[-1, :3], raw[-500:, 3:6].mean(axis=0), raw[-1, 6:]
        assert np.all(np.abs(bias - measured) < 3.0 * std + 1e-3), (bias, measured, std)
        assert np.linalg.norm(measured) > 0.005             # the draw is a real bias
        own_err.append(np.sqrt(np.mean(errors[-2000:, :3] ** 2)))
        blind_err.append(np.sqrt(np.mean(errors[-2000:, 3:] ** 2)))
    assert max(own_err) < 0.5 * min(blind_err), (own_err, blind_err)


def test_bad_input_is_named() -> None:
    model = load_model()
    est = StateEstimator(model, None, 0.002)
    with pytest.raises(ControllerError, match="in order from 0"):
        est.estimate(1, np.zeros(model.n_state))
    with pytest.raises(ControllerError, match="command\\(\\) before"):
        est.command(np.zeros(model.n_inputs))
    x = np.zeros(model.n_state)
    x[3] = 1.0
    est.estimate(0, x)
    with pytest.raises(ControllerError, match="step 0 has no command"):
        est.estimate(1, x)
    with pytest.raises(ControllerError, match=f"{model.n_inputs} entries"):
        est.command(np.zeros(3))
    with pytest.raises(ControllerError, match="finite"):
        est.estimate(0, np.full(model.n_state, np.nan))
    with pytest.raises(ControllerError, match="constant current"):
        StateEstimator(load_model(current=lambda t: (np.zeros(3), np.zeros(3))), None, 0.002)
