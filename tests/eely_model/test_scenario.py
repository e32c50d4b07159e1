import math

import numpy as np
import pytest

from eely_model.errors import ScenarioError
from eely_model.scenario import (
    ReferenceParameters,
    list_scenarios,
    load_scenario,
    overrides_from_json,
    scenario_data,
    scenario_from_dict,
    split_overrides,
    write_scenario,
)


def test_shipped_scenarios_match_the_spec():
    ids = [sid for sid, _, _ in list_scenarios()]
    assert ids == ["I.I", "I.II", "II", "III", "IV"]
    iv = load_scenario("IV")                 # III in an imperfect world (SPEC 11)
    assert iv.tasks == load_scenario("III").tasks and iv.duration == 250.0
    assert iv.world is not None and iv.world.current.speed.mean == 0.3
    assert iv.world.uncertainty.drag.support == (0.8, 1.2)
    assert iv.world.uncertainty.added_mass.support == (0.9, 1.1)
    assert [(f.kind, f.index, f.t, f.efficiency) for f in iv.world.actuators.faults] == [
        ("thruster", 3, 120.0, 0.0)]
    assert iv.world.actuators.saturation and iv.world.actuators.lag and iv.world.sensors
    assert all(load_scenario(sid).world is None for sid in ids[:4])   # the study: perfect
    s = load_scenario("III")
    assert s.duration == 250.0 and s.steps == 125_000
    assert [t.kind for t in s.tasks] == ["sigma", "head"] and s.tasks[0].set_based
    assert s.tasks[0].sigma_min == 0.10 and math.isinf(s.tasks[0].sigma_max)
    t, v = s.tasks[1].setpoints[1]
    assert t == 60.0 and v[:3] == (3.0, 3.0, 3.0)
    assert v[3:] == pytest.approx(tuple(math.radians(a) for a in (20, 10, 40)))
    ii = load_scenario("II")
    assert ii.tasks[0].setpoints[1][1] == pytest.approx(
        (math.pi / 6, 0, math.pi / 6, 0, math.pi / 6, 0, 0, 0))
    assert load_scenario("I.I").q0 == pytest.approx((math.pi / 6, 0) * 4)


def _base():
    return {"id": "X", "duration": 5.0, "initial": {"shape": "I"},
            "tasks": [{"kind": "head", "setpoints": [{"t": 1.0, "value": [1, 0, 0, 0, 0, 0]}]}]}


@pytest.mark.parametrize("path,value,match", [
    ("colour", "red", "colour: unknown key"),
    ("duration", -1.0, r"duration: must be in \(0"),
    ("step", 0.5, r"step: must be in \(0, 0.1\]"),
    ("initial", {"shape": "S"}, "initial.shape: must be one of U, I"),
    ("initial", {"shape": "U", "q_deg": [0] * 8}, "give exactly one of"),
    ("current", [0, 0], r"current: must be a list of 3"),
    ("current", [0, 0, 99], r"current\[2\]: must be in"),
    ("record_every", 0, r"record_every: must be an integer in \[1"),
    ("reference", {"omega_sigma": 0}, "reference.omega_sigma"),
    ("tasks", [], "tasks: must be a non-empty list"),
    ("tasks", [{"kind": "head"}, {"kind": "head"}], r"tasks\[1\].kind: 'head' appears twice"),
    ("tasks", [{"kind": "joints", "set_based": {"sigma_min": 0.1}}],
     "the joints task cannot be set-based"),
    ("tasks", [{"kind": "lqr_task"}],
     r"tasks\[0\].kind: must be an installed task kind \(head, .*sigma\), got 'lqr_task'"),
    ("tasks", [{"kind": "head", "options": {"a": 1}}], r"tasks\[0\].options: the head task takes "
     "no options"),
    ("tasks", [{"kind": "head", "reference": "joints"}], "the head task takes no reference"),
    ("tasks", [{"kind": "sigma", "set_based": {}}], "sigma_min: missing"),
    ("tasks", [{"kind": "head", "setpoints": [{"t": 1, "value": [0] * 5}]}],
     r"setpoints\[0\]\.value: must be a list of 6"),
    ("tasks", [{"kind": "head", "setpoints": [{"t": 1, "value": [0, 0, 0, 0, 0, 200]}]}],
     r"value\[5\]: must be in \[-180"),
    ("tasks", [{"kind": "head", "setpoints": [{"t": -1, "value": [0] * 6}]}],
     r"setpoints\[0\]\.t: must be in \[0, 1e\+06\]"),
    ("tasks", [{"kind": "joints", "setpoints": [{"t": 1, "shape": "U"}, {"t": 1, "shape": "I"}]}],
     r"setpoints\[1\]\.t: switch times must increase"),
    ("tasks", [{"kind": "head", "setpoints": [{"t": 1, "speed": 2}]}],
     r"setpoints\[0\]\.speed: unknown key"),
    ("tasks", [{"kind": "sigma", "set_based": {"sigma_min": 0.1, "activation": "fade"}}],
     r"set_based.activation: must be one of switch, smooth, got 'fade'"),
    ("tasks", [{"kind": "sigma", "set_based": {"sigma_min": 0.1, "activation": "smooth",
                                               "band": 0}}],
     r"set_based.band: must be in \(0, 1000\]"),
    ("tasks", [{"kind": "sigma", "set_based": {"sigma_min": 0.1, "band": 0.1}}],
     r"set_based.band: band and release_rate belong to the smooth activation"),
    ("tasks", [{"kind": "sigma", "set_based": {"sigma_min": 0.1, "sigma_max": 0.12,
                                               "activation": "smooth", "band": 0.05}}],
     r"set_based.band: must leave sigma_min \+ margin \+ band below sigma_max - margin"),
    ("tasks", [{"kind": "sigma", "set_based": {"sigma_min": 0.1, "margin": -0.01}}],
     r"set_based.margin: must be in \[0, 1000\]"),
    ("tasks", [{"kind": "sigma", "set_based": {"sigma_min": 0.1, "hysteresis": -1}}],
     r"set_based.hysteresis: must be in \[0, 1000\]"),
    ("tasks", [{"kind": "sigma", "set_based": {"sigma_min": 0.1, "sigma_max": 0.2,
                                               "activation": "smooth", "band": 0.05,
                                               "hysteresis": 0.06}}],
     r"set_based.hysteresis: must leave sigma_min \+ margin \+ band \+ hysteresis below "
     r"sigma_max - margin = 0.2, got 0.06"),
    ("tasks", [{"kind": "sigma", "set_based": {"sigma_min": 0.1, "sigma_max": 0.2,
                                               "margin": 0.03, "hysteresis": 0.05}}],
     r"set_based.hysteresis: must leave sigma_min \+ margin \+ hysteresis below "
     r"sigma_max - margin = 0.17, got 0.05"),
    ("allocation", {"method": "qp"}, "allocation.method: must be one of dls, constrained"),
    ("allocation", {"damping": "auto"}, "allocation.damping: must be one of fixed, adaptive"),
    ("allocation", {"threshold": 0}, r"allocation.threshold: must be in \(0, 100\]"),
    ("allocation", {"lambda": -1}, r"allocation.lambda: must be in \[0, 10\]"),
    ("allocation", {"method": "constrained", "failed": ["thruster9"]},
     r"allocation.failed: must be a list of thruster names"),
    ("allocation", {"failed": ["thruster1"]}, "set allocation.method: constrained"),
    ("allocation", {"method": "constrained", "failed": ["thruster1", "thruster1"]},
     "each thruster once"),
    ("allocation", {"solver": "osqp"}, "allocation.solver: unknown key"),
])
def test_bad_scenarios_name_the_field(path, value, match):
    data = _base()
    data[path] = value
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(data)


def test_the_bounds_leave_room_for_what_the_activation_uses():
    """The band and its hysteresis bind the smooth activation; the switch has no band."""
    data = _base()
    data["tasks"] = [{"kind": "sigma", "set_based": {"sigma_min": 0.1, "sigma_max": 0.12}}]
    assert scenario_from_dict(data).tasks[0].activation == "switch"
    data["tasks"] = [{"kind": "sigma", "set_based": {"sigma_min": 0.1, "sigma_max": 0.2,
                                                     "activation": "smooth", "band": 0.05,
                                                     "hysteresis": 0.04}}]
    task = scenario_from_dict(data).tasks[0]
    assert (task.band, task.hysteresis) == (0.05, 0.04)


def test_allocation_and_activation_defaults_and_overrides():
    from eely_model.scenario import load_scenario
    sc = load_scenario("III")
    assert sc.allocation.method == "dls" and sc.allocation.damping == "fixed"
    assert sc.tasks[0].activation == "switch"
    sc = load_scenario("III", {"allocation.method": "constrained",
                               "tasks.0.set_based.activation": "smooth"})
    assert sc.allocation.damping == "adaptive"          # the constrained method's default
    assert sc.tasks[0].activation == "smooth" and sc.tasks[0].band == 0.05
    assert (sc.tasks[0].margin, sc.tasks[0].hysteresis) == (0.0, 0.0)    # the study's


def test_the_margin_tightens_the_supervisors_set_and_the_hysteresis_reaches_its_switch():
    from eely_model.scenario import load_scenario
    from eely_osf_controller import SetBasedSupervisor

    sc = load_scenario("IV", {"tasks.0.set_based.margin": 0.015,
                              "tasks.0.set_based.hysteresis": 0.02})
    assert (sc.tasks[0].margin, sc.tasks[0].hysteresis) == (0.015, 0.02)
    sup = SetBasedSupervisor.from_scenario(sc, 0.2)
    assert sup.sigma_min == pytest.approx(0.115) and sup.plan.hysteresis == 0.02
    assert sc.tasks[0].sigma_min == 0.1                  # the constraint the metrics hold


def test_user_scenario_file_and_overrides(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("id: mine\nduration: 12\ninitial: {q_deg: [10, 0, 10, 0, 10, 0, 10, 0],"
                 " head_rpy_deg: [0, 0, 90]}\ncurrent: [0.1, 0, 0]\n"
                 "tasks:\n  - kind: joints\n    setpoints: [{t: 1, shape: I}]\n"
                 "  - kind: head\n")
    s = load_scenario(f, {"duration": 6.0, "tasks.1.setpoints": [{"t": 2.0,
                                                                  "value": [1, 1, 1, 0, 0, 0]}]})
    assert s.id == "mine" and s.duration == 6.0 and s.current == (0.1, 0.0, 0.0)
    assert s.head_rpy[2] == pytest.approx(math.pi / 2)
    assert s.tasks[1].setpoints[0][0] == 2.0
    with pytest.raises(ScenarioError, match=r"tasks\.5\.kind: '5' is not an index"):
        load_scenario(f, {"tasks.5.kind": "head"})


def test_reference_parameters_reject_unknown_and_bad_values():
    assert ReferenceParameters().omega("head", 6).tolist() == [0.4] * 3 + [0.15] * 3
    with pytest.raises(ScenarioError, match="reference.omega_pos"):
        ReferenceParameters.from_dict({"omega_pos": 1.0})
    with pytest.raises(ScenarioError, match="reference.omega_joints"):
        ReferenceParameters.from_dict({"omega_joints": -1.0})


def test_typed_duration_replaces_the_scenarios():
    assert load_scenario("III", duration=10.0).steps == 5000
    assert load_scenario("III", duration=0.0).steps == 125_000      # 0: the scenario's
    with pytest.raises(ScenarioError, match=r"duration: must be in \(0"):
        load_scenario("III", {"duration": -1.0})


def test_a_resolved_scenario_file_reads_back_to_the_same_scenario(tmp_path):
    """The launcher writes the run's scenario once; every node reads it: bit for bit."""
    over = {"duration": 12.5, "current": [0.1, -0.05, 0.0], "tasks.1.setpoints.0.t": 3.3}
    data, _ = scenario_data("III", over)
    path = write_scenario(data, tmp_path / "scenario.yaml")
    direct = load_scenario("III", over)
    again = load_scenario(path)
    assert {k: v for k, v in vars(again).items() if k != "source"} == {
        k: v for k, v in vars(direct).items() if k != "source"}
    assert np.array(again.q0).tobytes() == np.array(direct.q0).tobytes()
    with pytest.raises(ScenarioError, match="tasks"):      # validated before it is written
        write_scenario({**data, "tasks": []}, tmp_path / "bad.yaml")
    assert not (tmp_path / "bad.yaml").exists()


def test_overrides_split_and_parse():
    sc, gains = split_overrides({"duration": 5.0, "gains.gsta.head.k1": 2.0})
    assert sc == {"duration": 5.0} and gains == {"gsta": {"head": {"k1": 2.0}}}
    assert overrides_from_json('{"duration": 10.0}') == {"duration": 10.0}
    with pytest.raises(ScenarioError, match="overrides: not valid JSON"):
        overrides_from_json("{duration: 10")
    with pytest.raises(ScenarioError, match="overrides: must be a JSON object"):
        overrides_from_json("[1, 2]")
    with pytest.raises(ScenarioError, match="gains.sta.head.k1: a gains override"):
        scenario_data("III", {"gains.sta.head.k1": 1.0})
