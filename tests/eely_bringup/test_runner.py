import json
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from eely_bringup.analysis import analyse_run, load_run
from eely_bringup.errors import RunError
from eely_bringup.runner import build_run, run_to_directory, simulate
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_msgs_py import topics as T
from eely_osf_controller import load_gains


def _run(tmp_path, scenario, law, duration, name=None, gains=None, **over):
    sc = load_scenario(scenario, {"duration": duration, **over})
    objs = build_run(sc, law, gains or load_gains())
    out = tmp_path / (name or f"{scenario}-{law}")
    result = run_to_directory(objs, out)
    return out, result, json.loads((out / "metrics.json").read_text())


def _warmed(part):
    """The top-level kernels that have a signature after ``warm_kernels(part)`` (compiled
    or loaded from the cache) in this fresh process."""
    from eely_bringup import blocks
    from eely_bringup.runner import warm_kernels
    from eely_model import evaluation, lie
    from eely_msgs_py import messages
    from eely_osf_controller import estimation, step, supervisor
    from eely_reference import filter as reference_filter
    from eely_sim_node import world

    warm_kernels(part)
    kernels = {"evaluation": evaluation.evaluate_all_packed,
               "index": evaluation.index_and_gradient_packed,
               "world": world.world_step,
               "plant": world.plant_step,
               "control": step.control_step,
               "supervisor": supervisor.switched_step,
               "reference": reference_filter.filter_run,
               "blocks": blocks.closed_loop_block,
               "recording": messages.put_row,
               "records": messages.put_rows,
               "angles": lie.quats_to_rpy,
               "indices": evaluation.indices_packed,
               "estimation": estimation.estimate_step}
    return {name for name, k in kernels.items() if k.signatures}


def test_the_two_warm_up_shares_split_the_kernels_between_them():
    """Each share touches only its own kernels (so two processes compile each once), and
    together they cover the ones that take nearly all of the compile. The reference
    filter, a small one, is in both: the controller's share runs blocks, which take their
    references from it. (The block calls the plant's step and the supervisor's switch,
    which the loop share compiles too; the controller's share compiles the model's
    evaluation first, by which time the other has cached them. The loop share ends with
    the controller's compiled step, which takes the model's evaluation: by then the other
    share has cached it. A kernel loaded from the cache comes whole, its callees inside:
    they show no signature of their own here.)"""
    from eely_bringup.runner import warm_kernels

    got = {}
    for part in ("controller", "loop"):
        with ProcessPoolExecutor(max_workers=1,
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            got[part] = pool.submit(_warmed, part).result()
    assert got["controller"] == {"evaluation", "blocks", "reference"}
    assert got["loop"] == {"world", "index", "supervisor", "reference", "recording", "records",
                           "angles", "indices", "control", "evaluation", "estimation"}
    with pytest.raises(ValueError, match="part: must be one of controller, loop, got 'all'"):
        warm_kernels("all")


def _metrics_only(out, scenario, law, duration):
    check_kernel_cache()
    objs = build_run(load_scenario(scenario, {"duration": duration}), law, load_gains())
    run_to_directory(objs, out, plots=False, keep_bag=False)
    return json.loads((out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def first_switches(tmp_path_factory):
    """70 s of III per law, one process per core (metrics only: no bag, no figures)."""
    root = tmp_path_factory.mktemp("iii70")
    laws = ("pid", "sta", "gsta")
    with ProcessPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1)),
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        jobs = {law: pool.submit(_metrics_only, root / law, "III", law, 70.0) for law in laws}
        return {law: f.result() for law, f in jobs.items()}


@pytest.mark.parametrize("law", ["pid", "sta", "gsta"])
def test_scenario_iii_keeps_sigma_above_its_bound_through_the_first_switches(first_switches,
                                                                             law):
    """70 s of III cover the first approach to sigma_min (mode switches near t = 63 s)."""
    m = first_switches[law]
    assert m["status"] == "completed"
    assert m["sigma"]["min"] >= 0.10 - 0.005
    assert m["sigma"]["mode_switches"] > 0 and 0.0 < m["sigma"]["mode2_fraction"] < 1.0


def test_report_reproduces_metrics_from_the_bag_alone(tmp_path):
    out, _, written = _run(tmp_path, "I.I", "gsta", 12.0)
    (out / "metrics.json").unlink()
    (out / "report.md").unlink()
    again = analyse_run(out)
    assert again == written
    assert (out / "report.md").read_text().startswith("# Scenario I.I")
    run = load_run(out)
    assert run.t.size == 6000 and run.t[1] == pytest.approx(0.002)
    assert set(m for m in written["ame"]["transition"]) == {"x", "y", "z", "roll", "pitch",
                                                            "yaw", "sigma"}
    assert written["ame"]["transition"]["x"] > 0.0


def test_bag_opens_with_rosbags_and_holds_every_step(tmp_path):
    out, result, _ = _run(tmp_path, "III", "pid", 0.2)
    with AnyReader([out / "bag"]) as reader:
        topics = {c.topic for c in reader.connections}
        assert topics == (set(T.TOPIC_TYPES) - {T.REFERENCE_JOINTS, T.REFERENCE_SIGMA}
                          - set(T.WORLD_TOPICS) - set(T.ESTIMATE_TOPICS)
                          - {T.SIM_TIMING})                         # a real-time driver's
        n: dict[str, int] = {}
        for conn, _stamp, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n[conn.topic] = n.get(conn.topic, 0) + 1
    # every topic at every step, but the simulator status: at the start, when its counts
    # change (never in-process) and at the end
    assert n == {t: 2 if t == T.SIM_STATUS else 100 for t in topics}


def test_in_process_runs_are_deterministic(tmp_path):
    sc = load_scenario("III", {"duration": 3.0})
    a = build_run(sc, "sta", load_gains())
    b = build_run(sc, "sta", load_gains())
    simulate(a, None)
    simulate(b, None)
    np.testing.assert_array_equal(a.plant.x, b.plant.x)


def test_divergence_stops_with_a_readable_bag_and_says_so(tmp_path):
    sc = load_scenario("I.II", {"duration": 20.0})
    # a joint derivative gain beyond what the 2 ms sampling can hold (kd h = 4 > 2: the
    # joints' error grows about threefold a step), so the run diverges within half a second
    # whatever the round-off (head gains kp = ki = 1e4 diverged at 13.4 s on one build and
    # not within 20 s on another: commands beyond the limits are rejected and the last
    # valid one held, as the simulator node does)
    gains = load_gains(overrides={"pid": {"joints": {"kd": 2000.0}}})
    objs = build_run(sc, "pid", gains)
    with pytest.raises(RunError, match="diverged"):
        run_to_directory(objs, tmp_path / "bad")
    m = json.loads((tmp_path / "bad" / "metrics.json").read_text())
    assert m["status"] == "diverged" and "at t =" in m["reason"]
    assert 0 < m["recorded_steps"] < 10_000
    with AnyReader([tmp_path / "bad" / "bag"]) as reader:
        assert sum(1 for _ in reader.messages()) > 0


def test_foreign_messages_in_a_bag_cost_nothing_and_are_counted(tmp_path):
    """A bag holding messages that are not of the run (another layout, stamps off the step
    grid, out of order, repeated): the report skips them, counts them per topic, and the
    metrics are those of the clean run."""
    from eely_msgs_py import RunMessages
    from eely_msgs_py.bag import BagWriter, read_messages, read_run_info

    clean, _, written = _run(tmp_path, "III", "gsta", 3.0, name="clean")
    info = read_run_info(clean / "bag")
    msgs = RunMessages(info["joint_names"], info["thruster_names"], info["components"])
    other = RunMessages([f"j{i}" for i in range(8)], [f"t{i}" for i in range(7)],
                        info["components"])
    dirty = tmp_path / "dirty"
    dirty.mkdir()
    foreign = {T.ACTUATORS: 0, T.JOINTS: 0, T.CLOCK: 0}
    with BagWriter(dirty / "bag", {t: T.TOPIC_TYPES[t] for t in
                                   {topic for topic, _, _ in read_messages(clean / "bag")}}) as w:
        w.add_run_info(info)
        x = np.zeros(29)
        x[3] = 1.0
        for topic, stamp, data in read_messages(clean / "bag"):
            w.write(topic, stamp, data)
            if topic == T.ACTUATORS and stamp % 100_000_000 == 0:
                w.write(topic, stamp, other.actuators(stamp, np.full(15, 1e9)))  # other names
                w.write(topic, stamp + 1, msgs.actuators(stamp + 1, np.zeros(15)))  # off-grid
                foreign[topic] += 2
            if topic == T.JOINTS and stamp == 1_000_000_000:
                w.write(topic, stamp, msgs.joints(0, x, np.zeros(8)))      # back in time
                w.write(topic, stamp, msgs.joints(stamp, x, np.zeros(8)))  # repeated stamp
                foreign[topic] += 2
            if topic == T.CLOCK and stamp == 2_000_000_000:
                w.write(topic, stamp, msgs.clock(0))                      # a /clock of 0
                foreign[topic] += 1
    got = analyse_run(dirty)
    assert got.pop("foreign_messages") == foreign
    assert written.pop("foreign_messages") == {}
    assert got == written
    assert "do not belong to the run" in (dirty / "report.md").read_text()


def test_the_controller_keeps_its_nominal_model():
    """A world changes the plant's parameters, never the controller's."""
    from eely_bringup.runner import build_run
    from eely_model import EelyModel, load_parameters
    from eely_model.scenario import load_scenario
    from eely_osf_controller import load_gains
    objs = build_run(load_scenario("IV", duration=1.0), "gsta", load_gains())
    nominal = load_parameters()
    assert objs.controller.model.params.links == nominal.links
    assert objs.plant.model.params.links != nominal.links
    assert isinstance(objs.plant.model, EelyModel)


def test_world_topics_belong_to_a_run_with_a_world():
    from eely_bringup.runner import run_topics
    from eely_model.scenario import load_scenario
    from eely_msgs_py import topics as T
    assert not set(T.WORLD_TOPICS) & set(run_topics(load_scenario("III")))
    assert set(T.WORLD_TOPICS) <= set(run_topics(load_scenario("IV")))
    assert set(run_topics(load_scenario("IV"))) - set(T.WORLD_TOPICS) == set(
        run_topics(load_scenario("III")))


def test_commands_beyond_the_simulators_limits_are_rejected_as_the_node_does(tmp_path):
    """Absurd commands (here > 1000 N) are not applied in-process either: each is rejected,
    the last valid command is held (the simulator node's policy), both are counted, and the
    analysis keeps every step of the run (the rejected command's row is NaN)."""
    sc = load_scenario("I.II", {"duration": 2.0})
    gains = load_gains(overrides={"pid": {"head": {"kp": 1e9, "kd": 0.0, "ki": 1e9}}})
    objs = build_run(sc, "pid", gains)
    run_to_directory(objs, tmp_path / "run")
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["status"] == "completed" and m["recorded_steps"] == 1000
    assert m["rejected_commands"] > 0 and m["command_timeouts"] == m["rejected_commands"]
    assert m["foreign_messages"]["/eely/cmd/actuators"] == m["rejected_commands"]
