"""The runner's compiled blocks of steps (eely_bringup.blocks) are the per-step loop bit
for bit, in the perfect world and in the imperfect one: every message of every topic, the
states left behind, the blocks' edges (a fault, a new block of the water or the sensors)
and the steps a block cannot take (a rejected command, a divergence), which the per-step
path takes."""

import functools
import hashlib

import numpy as np
import pytest

import eely_bringup.runner as runner
from eely_bringup.blocks import StepBlocks
from eely_bringup.errors import RunError
from eely_bringup.runner import build_run, run_topics, simulate
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_msgs_py import topics as T
from eely_msgs_py.bag import MemoryBag
from eely_msgs_py.messages import step_rows
from eely_msgs_py.validation import InputLimits
from eely_osf_controller import load_gains
from eely_sim_node import lockstep

SWITCHING = {"tasks.0.set_based.sigma_min": 0.27}
"""III with a bound it meets at t = 12.5 s: the set-based task enters and leaves."""
SWITCHING_PID = {"tasks.0.set_based.sigma_min": 0.3}
"""The same for the PID, which keeps sigma higher: both modes within 14 s."""


def _run(law, block_steps, duration, record_every=1, scenario="III", **over):
    """A run recorded into memory: its messages and what it left behind."""
    check_kernel_cache()
    sc = load_scenario(scenario, {"duration": duration, **over})
    objs = build_run(sc, law, load_gains())
    bag = MemoryBag(run_topics(sc))
    progress, frees = [], []
    sup = None if objs.supervisor is None else objs.supervisor.supervisor
    if objs.supervisor is not None:
        done = objs.supervisor.stepped

        def seen(free):                              # the blocks' switch decisions
            frees.append(free)
            done(free)

        objs.supervisor.stepped = seen
    result = simulate(objs, bag, record_every=record_every, block_steps=block_steps,
                      progress=lambda k, n: progress.append((k, n)))
    left = {"x": objs.plant.x.copy(), "k": objs.plant.k,
            "delivered": np.array(objs.plant.delivered),
            "law": {k: np.array(v) for k, v in objs.controller.law.state.items()},
            "filter": None if sup is None else sup.filter.state.copy(),
            "mode": None if sup is None else sup.mode,
            "last_ns": objs.controller._last_ns,
            "ticker": (objs.ticker.last_tick, objs.ticker.next_ns, sorted(objs.ticker._recent))}
    world = objs.plant.world
    if world is not None:                   # the actuators' and the sensors' states
        left["thrust"] = world.actuators.f.copy()
        if world.sensors is not None:
            left["history"] = world.sensors.history.copy()
            left["reading"] = (world.sensors.k, world.sensors.last.tobytes())
    left["frees"] = set(frees)
    if objs.estimator is not None:          # the filter's buffers, every one
        left["estimator"] = [np.array(b) for b in objs.estimator.buffers]
    return list(bag.messages()), result, left, progress


def _same(a, b):
    (msgs_a, res_a, left_a, prog_a), (msgs_b, res_b, left_b, prog_b) = a, b
    assert len(msgs_a) == len(msgs_b)
    for i, (x, y) in enumerate(zip(msgs_a, msgs_b, strict=True)):
        assert (x[0], x[1]) == (y[0], y[1]), i
        assert bytes(x[2]) == bytes(y[2]), (i, x[0], x[1])
    assert (res_a.steps, res_a.status, res_a.reason, res_a.t_end) == \
        (res_b.steps, res_b.status, res_b.reason, res_b.t_end)
    for key in ("x", "delivered", "filter", "thrust", "history"):
        a, b = left_a.get(key), left_b.get(key)
        assert (a is None and b is None) or np.array_equal(a, b), key
    assert left_a.get("reading") == left_b.get("reading")
    for key in left_a["law"]:
        assert np.array_equal(left_a["law"][key], left_b["law"][key]), key
    for key in ("k", "mode", "last_ns", "ticker"):
        assert left_a[key] == left_b[key], key
    assert ("estimator" in left_a) == ("estimator" in left_b)
    for i, (a, b) in enumerate(zip(left_a.get("estimator", ()), left_b.get("estimator", ()),
                                   strict=True)):
        assert np.array_equal(a, b, equal_nan=True), ("estimator buffer", i)
    if res_a.status == "completed":             # the progress shown ends at the last step
        assert prog_a[-1] == prog_b[-1] == (res_a.steps, res_a.steps)


@pytest.mark.parametrize(("law", "block_steps", "record_every"), [
    ("gsta", 256, 1), ("sta", 256, 1), ("gsta", 37, 3), ("pid", 256, 1), ("pid", 37, 3)])
def test_blocks_are_the_per_step_loop_byte_for_byte(law, block_steps, record_every):
    """III through both modes of the switched task (14 s): the same bytes on every topic
    in the same order, the same states left in the plant, the law, the supervisor and the
    ticker. Blocks of 37 steps end inside the reference batches and the recording's
    rhythm."""
    switching = SWITCHING_PID if law == "pid" else SWITCHING
    per_step = _run(law, 1, 14.0, record_every, **switching)
    blocked = _run(law, block_steps, 14.0, record_every, **switching)
    _same(blocked, per_step)
    assert blocked[1].shares["blocks"] > 0.0 and per_step[1].shares["blocks"] == 0.0
    # the blocks took every step, the first included: the per-step parts never ran
    assert blocked[1].shares["controller"] == 0.0
    assert blocked[2]["frees"] == {True, False}      # blocks ended in both modes


EVERY_EFFECT = {
    "world.actuators.rate_limit": True,
    "world.current.depth_gradient_per_m": 0.05,
    "world.sensors.joint_rate_deg_s": {"noise_std": 0.1, "bias_std": 0.05, "rate_hz": 250.0,
                                       "latency_steps": 2},
    "world.actuators.faults": [{"thruster": "thruster4", "t": 1.0},
                               {"joint": "joint5", "t": 2.0}]}
"""IV with every effect on, a thruster failing at 1 s and a joint stuck from 2 s."""


@pytest.mark.parametrize(("law", "record_every", "over"), [
    ("gsta", 1, EVERY_EFFECT), ("sta", 3, EVERY_EFFECT), ("pid", 1, EVERY_EFFECT),
    ("gsta", 1, {}),
    ("gsta", 1, {"world": {"seed": 2, "current": {"speed": 0.3},
                           "actuators": {"saturation": True, "lag": True}}})])
def test_blocks_in_a_world_are_the_per_step_loop_byte_for_byte(law, record_every, over):
    """IV for 9 s, past the first block of the water (4096 steps), chunks of the sensors
    (1024 steps) and the faults: the same bytes on every topic (the ground truth and the
    delivery too), the same states left in the plant, its actuators and sensors, the law
    and the supervisor; a world without sensors (the last) as well. The PID diverges in
    this world (at 1.372 s, after the thruster's failure): the block stops before that
    step and the per-step path ends the run with the same reason, as it does without
    blocks."""
    per_step = _run(law, 1, 9.0, record_every, "IV", **over)
    blocked = _run(law, 256, 9.0, record_every, "IV", **over)
    _same(blocked, per_step)
    assert blocked[1].shares["blocks"] > 0.0
    if law == "pid":
        assert blocked[1].status == "diverged" and 1.0 < blocked[1].t_end < 9.0
        assert blocked[1].reason.startswith("joint rate beyond 50 rad/s at t = ")
    else:          # the faults and the blocks' edges end a block; the next takes the step
        assert blocked[1].status == "completed"
        assert blocked[1].shares["controller"] == 0.0


@pytest.mark.parametrize(("scenario", "law", "block_steps", "record_every"), [
    ("I.I", "sta", 256, 1), ("I.I", "gsta", 37, 3), ("I.II", "gsta", 256, 1),
    ("II", "sta", 256, 1), ("I.I", "pid", 256, 1), ("II", "pid", 37, 3)])
def test_blocks_without_a_set_based_task_are_the_per_step_loop_byte_for_byte(
        scenario, law, block_steps, record_every):
    """The study's runs without a supervisor (I.I: an equality sigma task over the head,
    its sigma reference from the generator; I.II and II: joints over the head), 6 s: the
    same bytes on every topic, the same states left behind."""
    per_step = _run(law, 1, 6.0, record_every, scenario)
    blocked = _run(law, block_steps, 6.0, record_every, scenario)
    _same(blocked, per_step)
    assert blocked[1].shares["blocks"] > 0.0
    assert blocked[1].shares["controller"] == 0.0


@pytest.mark.parametrize(("scenario", "block_steps", "record_every", "over"), [
    ("III", 256, 1, SWITCHING_PID), ("III", 37, 3, SWITCHING_PID), ("I.I", 256, 1, {}),
    ("IV", 256, 1, EVERY_EFFECT)])
def test_blocks_of_a_law_in_python_are_the_per_step_loop_byte_for_byte(
        fake_plugins, scenario, block_steps, record_every, over):
    """A plugin law (the PD of plugin_laws, plain numpy) in blocks: the compiled halves
    of each step around its force are the per-step staged path, the same bytes on every
    topic and the same states left behind, through the switched task's two modes (III),
    a sigma task (I.I) and every effect of the world with its faults (IV)."""
    duration = 9.0 if scenario == "IV" else 14.0
    per_step = _run("pd", 1, duration, record_every, scenario, **over)
    blocked = _run("pd", block_steps, duration, record_every, scenario, **over)
    _same(blocked, per_step)
    assert blocked[1].shares["blocks"] > 0.0 and per_step[1].shares["blocks"] == 0.0
    if scenario == "III":
        assert blocked[2]["frees"] == {True, False}


KALMAN = {"estimation.filter": "kalman"}


@pytest.mark.parametrize(("law", "over"), [
    ("gsta", KALMAN), ("sta", {**KALMAN, **EVERY_EFFECT}), ("pid", {**KALMAN, **EVERY_EFFECT}),
    ("pd", KALMAN)])
def test_blocks_with_the_state_estimate_are_the_per_step_loop_byte_for_byte(fake_plugins,
                                                                          law, over):
    """IV for 9 s with the filter between the sensors and the controller (its late
    samples: the position's 10 steps, the DVL's 5, the joint rates' 2): the same bytes on
    every topic (the estimate's too), the same states and filter buffers left behind, with
    the built-in laws, a law in Python (pd), and every effect of the world with its
    faults."""
    per_step = _run(law, 1, 9.0, 1, "IV", **over)
    blocked = _run(law, 256, 9.0, 1, "IV", **over)
    _same(blocked, per_step)
    assert blocked[1].shares["blocks"] > 0.0 and per_step[1].shares["blocks"] == 0.0
    assert any(topic in T.ESTIMATE_TOPICS for topic, _, _ in blocked[0])


def _limited(monkeypatch, **limits):
    """The simulator's command limits made tighter, for the in-process runner's check and
    its blocks' alike."""
    lim = InputLimits(**limits)
    monkeypatch.setattr(runner, "command_check",
                        functools.partial(runner.command_check, limits=lim))
    monkeypatch.setattr(runner, "command_bounds",
                        functools.partial(runner.command_bounds, limits=lim))


@pytest.mark.parametrize(("law", "duration", "scenario", "over"), [
    ("gsta", 3.0, "III", {}), ("pd", 10.5, "III", {}), ("gsta", 3.0, "IV", KALMAN),
    ("pd", 3.0, "IV", KALMAN)])
def test_a_rejected_command_stops_the_block_and_the_step_path_takes_it(monkeypatch,
                                                                       fake_plugins, law,
                                                                       duration, scenario,
                                                                       over):
    """Thrusts beyond 0.05 N rejected (the hold policy then applies the last valid
    command): the steps with a rejected command are taken on the per-step path, the
    blocks resume after them, and the run is the per-step one byte for byte; a law in
    Python (pd: at rest until the reference moves at 10 s) gets its state back from the
    step the block did not take, and so does the state estimate (IV with the filter)."""
    _limited(monkeypatch, max_thrust=0.05)
    per_step = _run(law, 1, duration, 1, scenario, **over)
    blocked = _run(law, 256, duration, 1, scenario, **over)
    _same(blocked, per_step)
    statuses = [d for topic, _, d in blocked[0] if topic == T.SIM_STATUS]
    assert len(statuses) > 2                       # the counts changed: commands rejected
    assert blocked[1].shares["controller"] > 0.0 and blocked[1].shares["blocks"] > 0.0


@pytest.mark.parametrize(("law", "scenario", "over"), [
    ("gsta", "III", {}), ("pd", "III", {}), ("gsta", "IV", KALMAN)])
def test_a_divergence_stops_the_block_and_the_step_path_ends_the_run(monkeypatch,
                                                                     fake_plugins, law,
                                                                     scenario, over):
    """A base speed of 0.02 counted as a divergence: the block stops before the step that
    crosses it (the filter's estimate of it undone), the per-step path takes that step and
    ends the run with the reason, as the per-step loop does."""
    monkeypatch.setitem(lockstep.SANE_LIMITS, "velocity", 0.02)
    monkeypatch.setattr(lockstep, "sane_limits", lockstep.sane_limits.__wrapped__)
    per_step = _run(law, 1, 20.0, 1, scenario, **over)
    blocked = _run(law, 256, 20.0, 1, scenario, **over)
    _same(blocked, per_step)
    assert blocked[1].status == "diverged"
    assert blocked[1].reason.startswith("base velocity beyond 0.02 at t = ")
    assert 1 < blocked[1].steps < load_scenario(scenario, {"duration": 20.0}).steps


def test_blocks_apply_to_the_switched_runs_on_the_compiled_path(fake_plugins):
    """The compiled step and the staged one (a law in Python) alike; not the general path."""
    check_kernel_cache()
    gains = load_gains()
    for scenario, law, over, applies in (
            ("III", "gsta", {}, True), ("III", "sta", {}, True), ("III", "pid", {}, True),
            ("IV", "gsta", {}, True), ("IV", "pid", {}, True), ("II", "gsta", {}, True),
            ("I.I", "sta", {}, True), ("I.I", "pid", {}, True),
            ("II", "gsta", {"world": {"seed": 1}}, True),       # a world, no supervisor
            ("III", "pd", {}, True), ("IV", "pd", {}, True),     # a plugin law: staged
            ("III", "pd", {"allocation.damping": "adaptive"}, False),
            ("III", "pid", {"allocation.damping": "adaptive"}, False),
            ("III", "gsta", {"tasks.0.set_based.activation": "smooth"}, False),
            ("II", "gsta", {"allocation.damping": "adaptive"}, False)):
        objs = build_run(load_scenario(scenario, {"duration": 0.1, **over}), law, gains)
        got = StepBlocks.applies(objs.controller, objs.supervisor)
        assert got == applies, (scenario, law, over)
    objs = build_run(load_scenario("III", {"duration": 0.1, "allocation.damping": "adaptive"}),
                     "pid", gains)
    with pytest.raises(RunError, match="blocks: need the controller's compiled stages"):
        StepBlocks(lockstep.LockstepPlant(objs.plant, 2), objs.controller, objs.supervisor,
                   np.ones(18), step_rows(4, 8, 7, 7))


def test_a_run_without_blocks_is_the_same_run():
    """``block_steps`` 0 or 1: the per-step loop, the same bytes; a bad value is refused."""
    digests = set()
    for steps in (0, 1, 256):
        msgs = _run("sta", steps, 1.0)[0]
        digests.add(hashlib.sha256(b"".join(bytes(m[2]) for m in msgs)).hexdigest())
    assert len(digests) == 1
    objs = build_run(load_scenario("III", {"duration": 0.1}), "sta", load_gains())
    for bad in (-1, 2.5, True):
        with pytest.raises(RunError, match="block_steps: must be an integer >= 0"):
            simulate(objs, None, block_steps=bad)
