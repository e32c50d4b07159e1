"""The laws for the imperfect world (eely_osf_controller.robust_laws)."""

import numpy as np
import pytest

from eely_bringup.runner import build_run, simulate
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_osf_controller import load_gains, plugins
from eely_osf_controller.allocation import STATUS_EXCEEDS
from eely_osf_controller.laws import GstaLaw, LawInputs, PidLaw, StaLaw
from eely_osf_controller.robust_laws import GstaAwLaw, PidAwLaw, StaAwLaw

ROWS = np.array([0])


def _inputs(e, e_dot=0.0, limited=False, dt=0.01):
    return LawInputs(ROWS, np.array([e]), np.array([e_dot]), np.zeros(1), np.eye(1),
                     np.zeros(1), dt, limited)


def _gains(cls, **over):
    """The law's head defaults for one component, ``over`` replacing some."""
    entry = {**cls.default_gains["head"], **over}
    return {k: np.array([float(v)]) for k, v in entry.items() if k != "k_dis"}


def test_the_new_laws_are_installed_as_built_ins():
    laws = plugins.laws()
    for name, cls in (("pid_aw", PidAwLaw), ("sta_aw", StaAwLaw), ("gsta_aw", GstaAwLaw)):
        assert laws[name].obj is cls and laws[name].distribution == "eely-osf"
    gains = load_gains()
    assert gains.values["pid_aw"]["head"]["tau_d"] == 0.02


@pytest.mark.parametrize(("cls", "state"), [(PidAwLaw, "integral"), (GstaAwLaw, "z"),
                                            (StaAwLaw, "v")])
def test_anti_windup_holds_the_integrator_while_limited_and_lets_it_unwind(cls, state):
    """A constant error: the integrator moves while the command is delivered, stands while
    it is limited, and may still shrink (an error of the other sign) while limited."""
    law = cls(_gains(cls))
    for _ in range(20):
        law.force(_inputs(0.5))
    grown = law.state[state][0]
    assert grown != 0.0
    for _ in range(50):
        law.force(_inputs(0.5, limited=True))
    assert law.state[state][0] == grown
    law.force(_inputs(-0.5, limited=True))
    unwound = law.state[state][0]
    assert abs(unwound) < abs(grown)
    law.force(_inputs(0.5))
    assert abs(law.state[state][0]) > abs(unwound)


def test_sta_aw_holds_its_adaptive_gain_while_limited():
    law = StaAwLaw(_gains(StaAwLaw))
    law.force(_inputs(0.5))
    alpha = law.state["alpha"][0]
    assert alpha > 0.0
    for _ in range(30):
        law.force(_inputs(0.5, limited=True))
    assert law.state["alpha"][0] == alpha


def test_pid_aw_without_filter_or_limit_is_the_study_pid_bit_for_bit():
    rng = np.random.default_rng(7)
    pid = PidLaw(_gains(PidLaw))
    aw = PidAwLaw(_gains(PidAwLaw, tau_d=0.0))
    for _ in range(500):
        e, e_dot = rng.normal(size=2)
        assert np.array_equal(pid.force(_inputs(e, e_dot)), aw.force(_inputs(e, e_dot)))
    assert np.array_equal(pid.state["integral"], aw.state["integral"])


def test_gsta_aw_without_limit_is_the_study_gsta_bit_for_bit():
    rng = np.random.default_rng(8)
    gsta = GstaLaw(_gains(GstaLaw))
    aw = GstaAwLaw(_gains(GstaAwLaw))
    for _ in range(500):
        e, e_dot = rng.normal(size=2)
        assert np.array_equal(gsta.force(_inputs(e, e_dot)), aw.force(_inputs(e, e_dot)))
    assert np.array_equal(gsta.state["z"], aw.state["z"])


def test_pid_aw_filters_the_error_rate_to_first_order():
    """A step of e_dot from 0 to 1 after the first step: the filtered rate the law uses is
    ``1 - (tau / (tau + dt))^n`` after n steps (backward Euler of ``tau y' + y = u``)."""
    tau, dt = 0.05, 0.01
    law = PidAwLaw(_gains(PidAwLaw, kp=0.0, ki=0.0, kd=1.0, tau_d=tau))
    law.force(_inputs(0.0, 0.0, dt=dt))                 # primes the filter at 0
    a = tau / (tau + dt)
    for n in range(1, 30):
        f = law.force(_inputs(0.0, 1.0, dt=dt))[0]
        assert f == pytest.approx(-(1.0 - a ** n), rel=1e-12)


def test_pid_aw_lead_through_the_actuators_lag_delivers_the_low_passed_pid_force():
    """A first-order lag of time constant t_act (backward Euler, started at the first
    command) after the law delivers exactly the PID force low-passed with tau_c: the lead
    cancels the lag."""
    rng = np.random.default_rng(11)
    dt, t_act, tau_c = 0.002, 0.1, 0.02
    plain = PidAwLaw(_gains(PidAwLaw, tau_d=0.0))
    lead = PidAwLaw(_gains(PidAwLaw, tau_d=0.0, t_act=t_act, tau_c=tau_c))
    delivered = low = None
    for _ in range(400):
        e, e_dot = rng.normal(size=2)
        f = plain.force(_inputs(e, e_dot, dt=dt))[0]
        u = lead.force(_inputs(e, e_dot, dt=dt))[0]
        low = f if low is None else low + dt / (tau_c + dt) * (f - low)
        delivered = u if delivered is None else delivered + dt / (t_act + dt) * (u - delivered)
        assert delivered == pytest.approx(low, rel=1e-9, abs=1e-9)
    assert np.array_equal(plain.state["integral"], lead.state["integral"])


def test_pid_aw_lead_raises_the_high_frequency_gain_by_t_act_over_tau_c():
    """A step of the force after a steady start: the lead's first output jumps by
    t_act / tau_c times what the low-pass passes at once, the plain law's by 1."""
    dt, t_act, tau_c = 0.002, 0.1, 0.02
    lead = PidAwLaw(_gains(PidAwLaw, kp=1.0, kd=0.0, ki=0.0, tau_d=0.0, t_act=t_act,
                           tau_c=tau_c))
    assert lead.force(_inputs(0.0, dt=dt))[0] == 0.0
    jump = lead.force(_inputs(-1.0, dt=dt))[0]
    a = dt / (tau_c + dt)
    assert jump == pytest.approx(a + t_act * a / dt, rel=1e-12)
    assert jump == pytest.approx((dt + t_act) / (dt + tau_c), rel=1e-12)


def test_the_first_step_of_pid_aw_uses_the_raw_rate():
    law = PidAwLaw(_gains(PidAwLaw, kp=0.0, ki=0.0, kd=2.0, tau_d=1.0))
    assert law.force(_inputs(0.0, 0.3))[0] == pytest.approx(-0.6)


def test_sta_aw_gain_stays_bounded_on_pure_noise_where_the_study_law_winds_up():
    """s = white noise of std 0.01 for 50 s. With mu at three stds the gain of sta_aw
    (falling at a fiftieth of its rise, the default) stays near its floor; the study's law
    (threshold 0.005) only rises."""
    rng = np.random.default_rng(3)
    noise = rng.normal(scale=0.01, size=50_000)
    dt = 0.001
    study = StaLaw(_gains(StaLaw))
    aw = StaAwLaw(_gains(StaAwLaw, mu=0.03))
    peak = 0.0
    for s in noise:
        study.force(_inputs(s, dt=dt))
        aw.force(_inputs(s, dt=dt))
        peak = max(peak, aw.state["alpha"][0])
    step = dt * 8.0 * np.sqrt(0.5)                      # omega1 sqrt(gamma1 / 2) dt
    assert study.state["alpha"][0] > 0.5 * noise.size * step   # rises on most steps
    assert peak <= 10 * step                              # a few steps' rise at most


def test_sta_aw_gain_rises_on_a_real_excursion_and_falls_back_to_its_floor():
    law = StaAwLaw(_gains(StaAwLaw, mu=0.02, alpha_min=0.1, fall=0.5))
    law.force(_inputs(0.0))
    assert law.state["alpha"][0] == 0.1                 # up to the floor at once
    for _ in range(100):
        law.force(_inputs(0.5))
    step = 0.01 * 8.0 * np.sqrt(0.5)
    assert law.state["alpha"][0] == pytest.approx(0.1 + 100 * step)
    for _ in range(100):
        law.force(_inputs(0.001))
    assert law.state["alpha"][0] == pytest.approx(0.1 + 50 * step)   # at half the rate
    for _ in range(150):
        law.force(_inputs(0.001))
    assert law.state["alpha"][0] == 0.1


def test_a_limit_range_gain_is_checked():
    from eely_osf_controller.errors import GainsError
    from eely_osf_controller.gains import gain_value

    assert gain_value(0.5, "x", "[0, 1]") == 0.5
    with pytest.raises(GainsError, match=r"x: must be in \[0, 1\], got 1.5"):
        gain_value(1.5, "x", "[0, 1]")


def _run(law, block_steps, path=None, duration=3.0):
    """Every control step's output of IV (noisy sensors: commands beyond the limits)."""
    check_kernel_cache()
    objs = build_run(load_scenario("IV", {"duration": duration}), law, load_gains())
    assert objs.controller.path == "staged"
    if path is not None:
        objs.controller.path = path
    outs, seen = [], []
    step, force = objs.controller.step, objs.controller.force

    def recorded(*args, **kwargs):
        out = step(*args, **kwargs)
        outs.append(out)
        return out

    def forced(inp):
        seen.append(inp.limited)
        return force(inp)

    objs.controller.step = recorded
    objs.controller.force = forced
    result = simulate(objs, None, block_steps=block_steps)
    assert result.status == "completed"
    return outs, seen, objs


@pytest.mark.parametrize(("law", "duration"), [("pid_aw", 1.0), ("sta_aw", 3.0),
                                              ("gsta_aw", 3.0)])
def test_a_new_law_runs_the_same_in_blocks_per_step_and_on_the_general_path(law, duration):
    """IV's world (the PID family's first second: it diverges on the raw sensors soon
    after): the staged blocks, the per-step staged path and the general path (the oracle)
    give the same laws' states bit for bit, and the law is told of the limited steps (the
    previous step's allocation beyond the limits)."""
    per_step, seen, a = _run(law, 1, duration=duration)
    general, seen_g, b = _run(law, 1, "general", duration=duration)
    _, _, c = _run(law, 500, duration=duration)
    assert len(per_step) == len(general)
    for x, y in zip(per_step, general, strict=True):
        assert np.array_equal(x.u, y.u)
    limited = [o.allocation.status == STATUS_EXCEEDS for o in per_step]
    assert seen == seen_g == [False, *limited[:-1]]
    if law == "pid_aw":                  # on the raw sensors it asks beyond the limits
        assert sum(limited) > len(limited) // 2
    for name in a.controller.law.state:
        assert np.array_equal(a.controller.law.state[name], b.controller.law.state[name])
        assert np.array_equal(a.controller.law.state[name], c.controller.law.state[name])
    assert np.array_equal(a.plant.x, c.plant.x)


def test_pid_aw_without_feedforward_leaves_the_reference_acceleration_out():
    law = PidAwLaw(_gains(PidAwLaw, kp=0.0, kd=0.0, ki=0.0, tau_d=0.0, ff=0.25))
    assert law.uses_reference_acceleration
    inp = LawInputs(ROWS, np.zeros(1), np.zeros(1), np.array([-2.0]), np.eye(1), np.zeros(1),
                    0.01, False, np.array([2.0]))            # h = -x_dd_d: x_dd_d = 2
    assert law.force(inp)[0] == pytest.approx(0.25 * 2.0)     # f = M_x (ff x_dd_d)
    assert not PidAwLaw(_gains(PidAwLaw)).uses_reference_acceleration   # ff = 1: the study


def test_the_reference_accelerations_reach_the_law_the_same_on_both_paths():
    """II (joints over the head, both scheduled; the joints' set-point at 0.2 s) with pid_aw
    and no feedforward: the staged and the general path give the same commands and ``acc``
    bit for bit (the runner on its per-step path), and the joints' ``acc`` moves with their
    references."""
    gains = load_gains(overrides={"pid_aw": {k: {"ff": 0.0} for k in ("head", "joints")}})
    runs = {}
    for path in ("staged", "general"):
        check_kernel_cache()
        objs = build_run(load_scenario("II", {"duration": 1.0, "tasks.0.setpoints": [
            {"t": 0.2, "shape": "U"}]}), "pid_aw", gains)
        objs.controller.path = path
        seen, outs = [], []
        force, step = objs.controller.force, objs.controller.step

        def forced(inp, force=force, seen=seen):
            seen.append(inp.acc.copy())
            return force(inp)

        def stepped(*args, step=step, outs=outs, **kwargs):
            out = step(*args, **kwargs)
            outs.append(out.u)
            return out

        objs.controller.force, objs.controller.step = forced, stepped
        assert simulate(objs, None).status == "completed"
        runs[path] = (seen, outs)
    (acc_s, u_s), (acc_g, u_g) = runs["staged"], runs["general"]
    assert len(u_s) == len(u_g) == 500
    assert all(np.array_equal(a, b) for a, b in zip(u_s, u_g, strict=True))
    assert all(np.array_equal(a, b) for a, b in zip(acc_s, acc_g, strict=True))
    assert any(np.any(a[:8] != 0.0) for a in acc_s)             # the joints' accelerations
