import math

import numpy as np
import pytest

from eely_osf_controller import (
    MODE_ACTIVE,
    MODE_FREE,
    GainsError,
    SetBasedSupervisor,
    in_extended_tangent_cone,
)


@pytest.mark.parametrize("value,rate,expected", [
    (0.5, -1.0, True), (0.5, 0.0, True), (0.5, 1.0, True),     # interior
    (0.1, -1.0, False), (0.1, 0.0, True), (0.1, 1.0, True),    # on the lower bound
    (0.05, -1.0, False), (0.05, 0.0, True), (0.05, 1.0, True),  # below it
    (1.0, 1.0, False), (1.0, 0.0, True), (1.0, -1.0, True),    # on the upper bound
    (1.5, 1.0, False), (1.5, 0.0, True), (1.5, -1.0, True),    # above it
])
def test_extended_tangent_cone_truth_table(value, rate, expected):
    """[5.30] for both bounds of [0.1, 1.0] (the study's last branch is wrong for upper)."""
    assert in_extended_tangent_cone(value, rate, 0.1, 1.0) is expected


def test_lower_bound_only_never_activates_above():
    assert in_extended_tangent_cone(1e9, 1e9, 0.1, math.inf)


def test_supervisor_modes_and_setpoints():
    sup = SetBasedSupervisor(0.10, 0.2854, 0.002)
    out = sup.step(0.2, -0.01)
    assert out.mode == MODE_FREE and out.setpoint == 0.2
    assert out.reference.value[0] == pytest.approx(0.2854)     # the filter starts at sigma_0
    out = sup.step(0.099, -0.01)
    assert out.mode == MODE_ACTIVE and out.setpoint == 0.10
    out = sup.step(0.099, 0.001)
    assert out.mode == MODE_FREE and out.setpoint == 0.099
    sup.reset()
    assert sup.mode == MODE_FREE
    assert sup.step(0.3, 0.0).reference.value[0] == pytest.approx(0.2854)


def test_supervisor_reference_is_continuous_across_a_switch():
    sup = SetBasedSupervisor(0.10, 0.3, 0.002)
    values = []
    sigma = 0.3
    for k in range(20_000):
        sigma = max(0.3 - 1e-5 * k, 0.0)
        values.append(sup.step(sigma, -0.005).reference.value[0])
    assert np.max(np.abs(np.diff(values))) < 1e-4


def test_supervisor_rejects_bad_bounds():
    with pytest.raises(GainsError, match="sigma_min: must be a number or -inf"):
        SetBasedSupervisor(float("nan"), 0.2, 0.002)
    with pytest.raises(GainsError, match="with one bound finite"):
        SetBasedSupervisor(-float("inf"), 0.2, 0.002)
    with pytest.raises(GainsError, match="sigma_max"):
        SetBasedSupervisor(0.2, 0.2, 0.002, sigma_max=0.1)


# ------------------------------------------------------------------ smooth (SPEC 13)

def test_smooth_activation_is_one_below_zero_above_and_continuous_between():
    from eely_osf_controller.supervisor import smooth_activation
    lo, band = 0.1, 0.05
    assert smooth_activation(0.09, -1.0, lo, math.inf, band) == 1.0
    assert smooth_activation(0.1, 0.0, lo, math.inf, band) == 1.0
    assert smooth_activation(0.125, 0.0, lo, math.inf, band) == pytest.approx(0.5)
    assert smooth_activation(0.15, 0.0, lo, math.inf, band) == 0.0
    s = np.linspace(0.05, 0.2, 30001)
    a = np.array([smooth_activation(v, 0.0, lo, math.inf, band) for v in s])
    assert np.all(np.diff(a) <= 0.0)                                # monotone in sigma
    assert np.max(np.abs(np.diff(a))) <= math.pi / (2 * band) * (s[1] - s[0]) * 1.001  # Lipschitz
    # mirrored below a finite upper bound
    assert smooth_activation(0.9, 0.0, lo, 1.0, band) == 0.0
    assert smooth_activation(1.0, 0.0, lo, 1.0, band) == 1.0
    # the rate bell lets go while sigma rises
    assert smooth_activation(0.11, -0.01, lo, math.inf, band, 0.02) == pytest.approx(
        smooth_activation(0.11, 0.0, lo, math.inf, band))
    assert smooth_activation(0.11, 0.02, lo, math.inf, band, 0.02) == 0.0
    assert 0.0 < smooth_activation(0.11, 0.01, lo, math.inf, band, 0.02) < 1.0


def test_smooth_supervisor_modes_setpoints_and_activation():
    sup = SetBasedSupervisor(0.1, 0.3, 0.002, activation="smooth", band=0.05)
    out = sup.step(0.3, -0.1)
    assert out.mode == MODE_FREE and out.activation == 0.0 and out.setpoint == 0.3
    out = sup.step(0.13, -0.1)
    assert out.mode == MODE_ACTIVE and 0.0 < out.activation < 1.0
    assert out.setpoint == pytest.approx(0.15)                       # the band's inner edge
    out = sup.step(0.13, 0.5)                                         # no bell: still active
    assert out.mode == MODE_ACTIVE
    sw = SetBasedSupervisor(0.1, 0.3, 0.002)
    assert sw.step(0.09, -0.1).activation == 1.0 and sw.step(0.2, -0.1).activation == 0.0
    for bad in ({"activation": "fade"}, {"band": 0.0}, {"release_rate": -1.0}):
        with pytest.raises(GainsError, match=next(iter(bad))):
            SetBasedSupervisor(0.1, 0.3, 0.002, **bad)


def test_a_hysteresis_holds_the_smooth_activations_mode_without_changing_its_activation():
    """sigma wandering about the band's edge (0.15) by less than b = 0.005: with the
    hysteresis the task, once active, stays so until sigma is b beyond the band; the
    activation is the same at every step (0 from the edge on), so is the torque."""
    rng = np.random.default_rng(4)
    t = np.arange(20000) * 0.002
    sigma = 0.15 + 0.02 * np.sin(0.5 * t) + rng.uniform(-0.002, 0.002, t.size)
    rate = np.gradient(sigma, 0.002)
    plain = SetBasedSupervisor(0.1, 0.3, 0.002, activation="smooth", band=0.05)
    held = SetBasedSupervisor(0.1, 0.3, 0.002, activation="smooth", band=0.05,
                              hysteresis=0.005)
    modes = {"plain": [], "held": []}
    for s, r in zip(sigma, rate, strict=True):
        a, b = plain.step(float(s), float(r)), held.step(float(s), float(r))
        assert a.activation == b.activation
        modes["plain"].append(a.mode)
        modes["held"].append(b.mode)
    changes = {k: int(np.count_nonzero(np.diff(v))) for k, v in modes.items()}
    assert changes["held"] <= changes["plain"] / 10 and changes["held"] >= 2
    held_modes = np.array(modes["held"])
    released = np.flatnonzero((held_modes[1:] == MODE_FREE) & (held_modes[:-1] == MODE_ACTIVE))
    assert released.size and np.all(sigma[released + 1] >= 0.155)   # b beyond the band
    with pytest.raises(GainsError, match="hysteresis"):
        SetBasedSupervisor(0.1, 0.3, 0.002, activation="smooth", hysteresis=-0.01)


@pytest.mark.parametrize("was_free", [True, False])
@pytest.mark.parametrize("value,rate", [(0.5, -1.0), (0.1, -1.0), (0.1, 0.0), (0.05, 1.0),
                                        (1.0, 1.0), (1.5, -1.0)])
def test_without_hysteresis_the_switch_is_the_tangent_cone_whatever_came_before(
        value, rate, was_free):
    from eely_osf_controller.supervisor import switch_decision

    free, edge = switch_decision(value, rate, 0.1, 1.0, 0.0, was_free)
    assert free is in_extended_tangent_cone(value, rate, 0.1, 1.0)
    assert edge == (0.1 if value <= 0.1 else 1.0)


def test_the_hysteresis_holds_an_active_task_until_it_is_back_inside():
    sup = SetBasedSupervisor(0.10, 0.2, 0.002, hysteresis=0.02)
    assert sup.step(0.099, -0.01).mode == MODE_ACTIVE           # entered as the study's
    out = sup.step(0.099, 0.01)                                  # rising: the study lets go
    assert out.mode == MODE_ACTIVE and out.setpoint == pytest.approx(0.12)
    assert sup.step(0.1099, 0.01).mode == MODE_ACTIVE            # not yet b / 2 inside
    out = sup.step(0.1101, 0.0)
    assert out.mode == MODE_FREE and out.setpoint == 0.1101
    assert sup.step(0.105, -0.01).mode == MODE_FREE              # inside the set: free
    with pytest.raises(GainsError, match=r"hysteresis: must be in \[0, 0.9\)"):
        SetBasedSupervisor(0.10, 0.2, 0.002, sigma_max=1.0, hysteresis=0.95)


def test_the_hysteresis_keeps_the_mode_calm_under_noise_at_the_bound():
    """sigma wandering 2 mm about its bound with noise of 3e-3 on it and 0.05 /s on its rate
    for 60 s: the study's switch toggles on most crossings; a hysteresis whose half is five
    noise stds (0.03) enters and stays but for the odd tail of the noise."""
    rng = np.random.default_rng(11)
    n, h = 30_000, 0.002
    t = np.arange(n) * h
    sigma = 0.10 + 0.002 * np.sin(0.3 * t) + rng.normal(scale=0.003, size=n)
    rate = 0.0006 * np.cos(0.3 * t) + rng.normal(scale=0.05, size=n)
    counts = {}
    for b in (0.0, 0.03):
        sup = SetBasedSupervisor(0.10, 0.2, h, hysteresis=b)
        modes = np.array([sup.step(s, r).mode for s, r in zip(sigma, rate, strict=True)])
        counts[b] = int(np.count_nonzero(np.diff(modes)))
    assert counts[0.0] > 1000
    assert 1 <= counts[0.03] <= 3
