"""Laws and task kinds found through entry points (eely_osf_controller.plugins, SPEC 14).

The ``fake_plugins`` fixture (tests/conftest.py: a dist-info folder on ``sys.path``, as
pip leaves one) registers the laws of ``plugin_laws``: one that works, and broken ones of every kind.
"""

from __future__ import annotations

import numpy as np
import pytest

from eely_bringup.cli import main
from eely_bringup.runner import build_run, simulate
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_osf_controller import (
    ControllerError,
    GainsError,
    OSFController,
    TaskSpec,
    load_gains,
    plugins,
)


def test_the_suite_registers_its_own_laws_and_tasks_as_plugins():
    laws, tasks = plugins.laws(), plugins.tasks()
    for name in ("pid", "sta", "gsta"):
        assert laws[name].distribution == "eely-osf" and laws[name].obj.name == name
        assert laws[name].description                       # the class docstring's line
    for name in ("head", "joints", "sigma"):
        assert tasks[name].distribution == "eely-osf" and tasks[name].obj.name == name
    assert {"pid", "sta", "gsta"} <= set(plugins.law_names())


def test_a_broken_plugin_is_named_with_its_error_and_stops_nothing(fake_plugins, capsys):
    laws = plugins.laws()
    assert laws["pd"].obj is not None and laws["pd"].distribution == "fake-eely-plugins"
    reasons = {name: laws[name].error for name in
               ("broken", "notalaw", "misnamed", "incomplete", "negative", "wrong_shape")}
    assert "ModuleNotFoundError" in reasons["broken"]
    assert "is not a subclass of eely_osf_controller.laws.ControlLaw" in reasons["notalaw"]
    assert "its name attribute is 'something_else'" in reasons["misnamed"]
    assert "default_gains.head.k_dis: missing" in reasons["incomplete"]
    assert "default_gains.head.kp: must be in [0, inf), got -1.0" in reasons["negative"]
    assert reasons["wrong_shape"] == ""                       # loads; fails when it runs
    assert {"pid", "sta", "gsta", "pd", "wrong_shape"} <= set(plugins.law_names())
    with pytest.raises(ControllerError, match=r"controller: the control law 'broken' "
                       r"\(fake-eely-plugins 1.0, no_such_module_anywhere:Law\) failed to load"):
        plugins.law_class("broken")
    assert "failed to load" in plugins.check_law_name("misnamed")
    assert main(["laws"]) == 0
    out = capsys.readouterr().out
    assert "pd  " in out and "fake-eely-plugins 1.0" in out
    assert "broken" in out and "ModuleNotFoundError" in out
    assert load_gains().values["pd"]["head"]["kp"] == 400.0    # the broken ones are skipped


def test_an_unknown_law_gets_the_list_of_installed_ones(model):
    with pytest.raises(ControllerError, match=r"controller: no control law 'lqr' is installed; "
                       r"installed: .*gsta, gsta_aw, pid, pid_aw, sta, sta_aw"):
        OSFController(model, [TaskSpec("head")], "lqr", load_gains(), 0.002)
    assert "must be an installed control law" in plugins.check_law_name("lqr")
    assert plugins.check_law_name("gsta") is None
    with pytest.raises(GainsError, match=r"lqr: unknown law; installed: .*gsta, gsta_aw, pid, pid_aw, sta, sta_aw"):
        load_gains(overrides={"lqr": {"head": {"k": 1.0}}})


def test_gains_come_from_the_law_and_a_file_overrides_them_entry_by_entry(fake_plugins,
                                                                         tmp_path):
    gains = load_gains()
    assert gains.values["pd"]["joints"] == {"kp": 25.0, "kd": 2.5, "k_dis": 4.0}
    path = tmp_path / "gains.yaml"
    path.write_text("pd:\n  joints: {kd: [1, 1, 1, 1, 2, 2, 2, 2]}\n")
    gains = load_gains(path)
    assert gains.values["pd"]["joints"]["kd"] == (1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0)
    assert gains.values["pd"]["joints"]["kp"] == 25.0
    assert gains.values["gsta"]["head"]["k1"] == 7.0           # the other laws' as shipped
    for bad, match in (({"pd": {"joints": {"ki": 1.0}}}, r"pd.joints.ki: unknown gain; pd "
                                                          r"takes: kp, kd, k_dis"),
                       ({"pd": {"arms": {"kp": 1.0}}}, r"pd.arms: unknown task kind"),
                       ({"pd": {"head": {"kp": -2.0}}}, r"pd.head.kp: must be in \[0, inf\)")):
        with pytest.raises(GainsError, match=match):
            load_gains(overrides=bad)


def test_a_plugin_law_in_python_is_the_built_in_law_it_mirrors_bit_for_bit(fake_plugins):
    """The plugin PD (plain numpy, on the compiled stages around its force) against the
    study's PID with k_i = 0 on the compiled step: III through both modes of the
    set-based task, every command and state the same bits."""
    check_kernel_cache()
    sc = load_scenario("III", {"duration": 14.0, "tasks.0.set_based.sigma_min": 0.3})
    pid = build_run(sc, "pid", load_gains(overrides={"pid": {k: {"ki": 0.0} for k in
                                                             ("head", "joints", "sigma")}}))
    pd = build_run(sc, "pd", load_gains())
    assert pid.controller.path == "compiled" and pd.controller.path == "staged"
    steps = {}
    for name, objs in (("pid", pid), ("pd", pd)):
        outs = []
        step = objs.controller.step
        objs.controller.step = lambda *a, _s=step, _o=outs, **k: _o.append(_s(*a, **k)) or _o[-1]
        assert simulate(objs, None, block_steps=1).status == "completed"
        steps[name] = outs
    assert len(steps["pid"]) == len(steps["pd"]) == sc.steps
    for a, b in zip(steps["pid"], steps["pd"], strict=True):
        assert a.u.tobytes() == b.u.tobytes() and a.e.tobytes() == b.e.tobytes()
    assert {o.active for o in steps["pd"]} == {(True, True), (False, True)}
    assert pid.plant.x.tobytes() == pd.plant.x.tobytes()


def test_a_law_whose_force_has_the_wrong_shape_is_refused_naming_it(fake_plugins):
    objs = build_run(load_scenario("III", {"duration": 0.1}), "wrong_shape", load_gains())
    result = simulate(objs, None, block_steps=1)
    assert result.status == "diverged"
    assert "controller: the wrong_shape law's force must have shape (7,), got (8,)" in \
        result.reason


def test_the_compiled_path_is_kept_for_the_built_in_classes_only(fake_plugins):
    """A subclass of a built-in law is a plugin: its own force runs (the staged path)."""
    objs = build_run(load_scenario("III", {"duration": 0.1}), "pd", load_gains())
    assert objs.controller.plan is not None and objs.controller.plan.law == -1
    assert np.all(objs.controller.plan.gains == 0.0)
