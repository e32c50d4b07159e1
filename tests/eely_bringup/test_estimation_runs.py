"""Runs with a state estimate between the sensors and the controller (SPEC 15)."""

import json
import math

import numpy as np
import pytest

from eely_bringup.run_data import load_run
from eely_bringup.runner import build_run, run_to_directory, run_topics
from eely_model.errors import ScenarioError
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_msgs_py import topics as T
from eely_osf_controller import load_gains

KALMAN = {"estimation": {"filter": "kalman"}}


def test_the_estimation_section_is_validated_and_named() -> None:
    assert not load_scenario("III").estimation.on
    opts = load_scenario("III", {"estimation": {"filter": "kalman",
                                                "joint_acceleration_deg": 20.0}}).estimation
    assert opts.on and opts.joint_acceleration == pytest.approx(math.radians(20.0))
    assert opts.linear_acceleration == 0.05
    for over, field, allowed in (
            ({"filter": "ekf"}, "estimation.filter", "none, kalman"),
            ({"linear_acceleration": -1.0}, "estimation.linear_acceleration", "[0, 100]"),
            ({"angular_acceleration_deg": "fast"}, "estimation.angular_acceleration_deg",
             "[0, 10000]"),
            ({"gain": 1.0}, "estimation.gain", "filter")):
        with pytest.raises(ScenarioError, match=field) as err:
            load_scenario("III", {"estimation": over})
        assert allowed in str(err.value)


def test_a_run_with_estimation_records_the_estimate_and_its_error(tmp_path) -> None:
    """IV's sensors, GSTA on the estimate: the estimate topics, and its error beats theirs.

    The joint rates and the angular velocity have little or no bias in IV: the estimate's
    error is below the sensors' there. The run without estimation has neither the topics
    nor the metric.
    """
    check_kernel_cache()
    scenario = load_scenario("IV", {"duration": 3.0, **KALMAN})
    assert set(T.ESTIMATE_TOPICS) <= set(run_topics(scenario))
    objs = build_run(scenario, "gsta", load_gains())
    assert objs.estimator is not None
    result = run_to_directory(objs, tmp_path / "on", plots=False)
    assert result.status == "completed"
    metrics = json.loads((tmp_path / "on" / "metrics.json").read_text())
    est = metrics["estimation"]
    assert est["filter"] == "kalman"
    assert len(est["rmse"]["joint_rate_deg_s"]) == objs.plant.model.n_joints
    run = load_run(tmp_path / "on")
    s = run.series
    assert s[T.ESTIMATE_ODOMETRY]["pose"].shape == (scenario.steps, 7)
    raw_rate = np.degrees(s[T.JOINTS]["velocity"] - s[T.GROUND_TRUTH_JOINTS]["velocity"])
    raw_rms = np.sqrt(np.mean(raw_rate ** 2, axis=0))
    assert np.all(np.array(est["rmse"]["joint_rate_deg_s"]) < raw_rms)
    assert max(est["rmse"]["angular_velocity_deg_s"]) < 0.05     # IV's noise: 0.05 deg/s
    assert max(est["rmse"]["position_m"]) < 0.05
    off = load_scenario("IV", {"duration": 0.1})
    assert not set(T.ESTIMATE_TOPICS) & set(run_topics(off))
    run_to_directory(build_run(off, "gsta", load_gains()), tmp_path / "off", plots=False)
    assert "estimation" not in json.loads((tmp_path / "off" / "metrics.json").read_text())
    report = (tmp_path / "on" / "report.md").read_text()
    assert "| gsta | kalman |" in report
