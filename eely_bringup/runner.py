"""The in-process runner: plant, reference, supervisor and controller in one process.

It drives the same pure objects the ROS 2 nodes wrap, in the order of the lockstep graph:
at step k the plant's state x_k (stamp k h) goes to the reference generator (which depends
on time only), the supervisor (mode and sigma reference from sigma_k, sigma_dot_k) and the
controller (command u_k after allocation); the plant then integrates to k + 1 with u_k.
Every topic of SPEC 9 is recorded at every ``record_every``-th step, streamed into the bag.

A run that diverges (non-finite or beyond :data:`SANE_LIMITS`) or is interrupted stops,
finalises its bag up to that point and writes metrics that say so.
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eely_bringup.errors import RunError
from eely_bringup.scenario import Scenario
from eely_model import ConstantCurrent, EelyModel, EelyModelError, load_model
from eely_msgs_py import RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.bag import BagWriter
from eely_osf_controller import Gains, OSFController, SetBasedSupervisor, TaskSpec
from eely_osf_controller.supervisor import MODE_ACTIVE, index_rate
from eely_reference import ReferenceGenerator, SetpointSchedule, rpy_to_quat
from eely_reference.filter import FilterOutput
from eely_sim_node import Plant

SANE_LIMITS = {"position_m": 1e3, "velocity": 50.0, "joint_rate_rad_s": 50.0}
"""A state beyond these is a divergence: |t_b| [m], |nu_b| [m/s, rad/s], |q_dot| [rad/s]."""

PARTS = ("plant", "reference", "supervisor", "controller", "recording")


@dataclass
class RunObjects:
    """The pure objects of one run, built from a scenario (shared with the node graph)."""

    scenario: Scenario
    law: str
    plant: Plant
    generator: ReferenceGenerator
    supervisor: SetBasedSupervisor | None
    controller: OSFController
    messages: RunMessages
    task_specs: tuple[TaskSpec, ...]


def initial_state(model: EelyModel, scenario: Scenario) -> np.ndarray:
    """x0 from the scenario's q0 and head pose (the base pose is derived, SPEC 1)."""
    q0 = np.array(scenario.q0)
    p_h = rpy_to_quat(np.array(scenario.head_rpy))
    t_b, p_b = model.base_pose_from_head(q0, np.array(scenario.head_position), p_h)
    return model.make_state(t_b, p_b, q0)


def initial_sigma(model: EelyModel, x: np.ndarray) -> float:
    """Sigma of the first state, computed exactly as the supervisor node computes it."""
    return model.index_and_gradient(x[7:7 + model.n_joints])[0]


def split_overrides(over: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Flat dotted overrides -> (scenario overrides, nested gains overrides).

    Keys starting with ``gains.`` (``gains.gsta.head.k1``) go to the gains, nested as a
    gains file is; every other key is a dotted scenario key.
    """
    scenario: dict[str, Any] = {}
    gains: dict[str, Any] = {}
    for key, value in over.items():
        if key.startswith("gains."):
            node = gains
            parts = key.split(".")[1:]
            for part in parts[:-1]:
                node = node.setdefault(part, {})
            node[parts[-1]] = value
        else:
            scenario[key] = value
    return scenario, gains


def run_topics(objs: RunObjects) -> dict[str, str]:
    """Topic -> type of everything a run publishes (no supervisor, no unused references).

    A set-based sigma task takes its reference from ``/eely/supervisor/status``, so
    ``/eely/reference/sigma`` is only there for an equality sigma task.
    """
    kinds = {t.kind for t in objs.task_specs if not t.set_based}
    return {topic: msgtype for topic, msgtype in T.TOPIC_TYPES.items()
            if not (topic == T.SUPERVISOR_STATUS and objs.supervisor is None)
            and not any(topic == ref and kind not in kinds
                        for kind, ref in T.REFERENCE_TOPICS.items())}


def run_config(scenario: str, overrides_json: str = "{}", law: str = "gsta",
               gains_file: str = "") -> RunObjects:
    """The run objects from the parameters every node takes (scenario, overrides, law, gains).

    ``overrides_json`` maps dotted keys to values as ``eely sim --set`` does (keys starting
    with ``gains.`` go to the gains).
    """
    from eely_bringup.scenario import load_scenario
    from eely_osf_controller import load_gains

    try:
        over = json.loads(overrides_json or "{}")
    except json.JSONDecodeError as exc:
        raise RunError(f"overrides: not valid JSON ({exc})") from exc
    if not isinstance(over, dict):
        raise RunError("overrides: must be a JSON object of dotted keys")
    sc_over, gains_over = split_overrides(over)
    gains = load_gains(gains_file or None, gains_over)
    return build_run(load_scenario(scenario, sc_over), law, gains)


def build_run(scenario: Scenario, law: str, gains: Gains,
              plant_model: EelyModel | None = None,
              controller_model: EelyModel | None = None) -> RunObjects:
    """Plant, reference generator, supervisor and controller of a scenario.

    The plant's model carries the scenario's current; the controller's model is a separate
    instance in still water unless ``controller_model`` is given.
    """
    if plant_model is None:
        plant_model = load_model(current=ConstantCurrent(scenario.current))
    if controller_model is None:
        controller_model = load_model(current=ConstantCurrent())
    x0 = initial_state(plant_model, scenario)
    plant = Plant(plant_model, x0, scenario.step)
    q0 = np.array(scenario.q0)
    sigma0 = initial_sigma(controller_model, x0)
    initial = {"head": np.concatenate([scenario.head_position, scenario.head_rpy]),
               "joints": q0, "sigma": np.array([sigma0])}
    schedules = {}
    supervisor = None
    specs = []
    for task in scenario.tasks:
        specs.append(TaskSpec(task.kind, task.set_based))
        if task.set_based:
            ref = scenario.reference
            supervisor = SetBasedSupervisor(task.sigma_min, sigma0, plant.h, ref.omega_sigma,
                                            ref.lam, ref.delta, task.sigma_max)
        else:
            schedules[task.kind] = SetpointSchedule(initial[task.kind], task.setpoints,
                                                    f"tasks[{task.kind}].setpoints")
    generator = ReferenceGenerator(schedules, scenario.reference, plant.h)
    controller = OSFController(controller_model, specs, law, gains, plant.h)
    messages = RunMessages(plant_model.joint_names, plant_model.thruster_names,
                           controller.components)
    return RunObjects(scenario, law, plant, generator, supervisor, controller, messages,
                      tuple(specs))


def diverged(x: np.ndarray, n_q: int) -> str | None:
    """Why a state counts as diverged (None if it is sane)."""
    limits = _limits(n_q)
    if bool(np.all(np.abs(x) <= limits)):      # fast path; False for NaN too
        return None
    if not np.all(np.isfinite(x)):
        return "non-finite state"
    if np.max(np.abs(x[0:3])) > SANE_LIMITS["position_m"]:
        return f"base position beyond {SANE_LIMITS['position_m']:g} m"
    if np.max(np.abs(x[7 + n_q:13 + n_q])) > SANE_LIMITS["velocity"]:
        return f"base velocity beyond {SANE_LIMITS['velocity']:g}"
    if np.max(np.abs(x[13 + n_q:])) > SANE_LIMITS["joint_rate_rad_s"]:
        return f"joint rate beyond {SANE_LIMITS['joint_rate_rad_s']:g} rad/s"
    return None


@functools.lru_cache(maxsize=4)
def _limits(n_q: int) -> np.ndarray:
    lim = np.full(13 + 2 * n_q, np.inf)
    lim[0:3] = SANE_LIMITS["position_m"]
    lim[7 + n_q:13 + n_q] = SANE_LIMITS["velocity"]
    lim[13 + n_q:] = SANE_LIMITS["joint_rate_rad_s"]
    lim.flags.writeable = False
    return lim


@dataclass
class RunResult:
    """What a run did: steps done, wall time, time shares, and how it ended."""

    steps: int
    wall_s: float
    shares: dict[str, float]
    status: str = "completed"              # completed | diverged | interrupted
    reason: str = ""
    t_end: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)


def run_info(objs: RunObjects, steps: int, record_every: int) -> dict[str, Any]:
    """Run description stored in the bag (so that reports need the bag alone)."""
    sc = objs.scenario
    sup = next((t for t in sc.tasks if t.set_based), None)
    return {"scenario": sc.id, "title": sc.title, "controller": objs.law,
            "duration_s": sc.duration, "step_s": sc.step, "steps": steps,
            "record_every": record_every,
            "tasks": [t.kind + (" (set-based)" if t.set_based else "") for t in sc.tasks],
            "sigma_min": sup.sigma_min if sup else None,
            "joint_names": list(objs.messages.joint_names),
            "thruster_names": list(objs.messages.thruster_names),
            "components": list(objs.messages.components)}


def simulate(objs: RunObjects, bag: BagWriter | None, steps: int | None = None,
             record_every: int | None = None,
             progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Run the loop for ``steps`` (default: the scenario's) and record into ``bag``."""
    sc = objs.scenario
    n = sc.steps if steps is None else int(steps)
    every = sc.record_every if record_every is None else int(record_every)
    plant, gen, sup, ctrl, msg = (objs.plant, objs.generator, objs.supervisor,
                                  objs.controller, objs.messages)
    model = plant.model
    n_q = model.n_joints
    sigma_idx = next((i for i, t in enumerate(objs.task_specs) if t.set_based), None)
    applied = np.zeros(model.n_inputs)
    shares = dict.fromkeys(PARTS, 0.0)
    clock = time.perf_counter
    t_start = clock()
    result = RunResult(0, 0.0, shares)
    every_progress = max(1, n // 200)
    try:
        for k in range(n):
            t0 = clock()
            s = plant.sample()
            refs: dict[str, FilterOutput] = gen.step(s.t)
            t1 = clock()
            ev = ctrl.evaluate(s.x, s.t)        # one evaluation, shared with the supervisor
            t1b = clock()
            active = None
            so = None
            if sup is not None and sigma_idx is not None:
                so = sup.step(ev.sigma, index_rate(ev.J_sigma[6:], s.x[13 + n_q:]))
                refs["sigma"] = so.reference
                active = [True] * len(objs.task_specs)
                active[sigma_idx] = so.mode == MODE_ACTIVE
            t2 = clock()
            out = ctrl.step(s.stamp_ns, s.x, refs, active, ev, t=s.t)
            t3 = clock()
            if bag is not None and k % every == 0:
                st = s.stamp_ns
                p_h, q_h = model.head_pose_of_state(s.x)
                bag.write(T.CLOCK, st, msg.clock(st))
                bag.write(T.ODOMETRY, st, msg.odometry(st, s.x))
                bag.write(T.JOINTS, st, msg.joints(st, s.x, applied[model.n_thrusters:]))
                bag.write(T.HEAD, st, msg.head(st, p_h, q_h))
                for kind, topic in T.REFERENCE_TOPICS.items():
                    r = refs.get(kind)
                    if r is not None and not (kind == "sigma" and so is not None):
                        bag.write(topic, st, msg.reference(topic, st, r.value, r.rate, r.accel))
                if so is not None:                 # the set-based reference is in the status
                    bag.write(T.SUPERVISOR_STATUS, st,
                              msg.supervisor(st, so.mode, so.setpoint, so.sigma, so.sigma_dot,
                                             so.reference))
                bag.write(T.CONTROLLER_STATUS, st,
                          msg.controller(st, out.e, out.e_dot, out.sigma, out.sigma_dot))
                bag.write(T.ACTUATORS, st, msg.actuators(st, out.u))
                if k == 0:                         # published when the counts change
                    bag.write(T.SIM_STATUS, st, msg.sim_status(st, 0, 0))
            t4 = clock()
            plant.advance(out.u)
            applied = out.u
            t5 = clock()
            shares["reference"] += t1 - t0
            shares["supervisor"] += t2 - t1b
            shares["controller"] += t3 - t2 + t1b - t1
            shares["recording"] += t4 - t3
            shares["plant"] += t5 - t4
            result.steps = k + 1
            why = diverged(plant.x, n_q)
            if why is not None:
                result.status, result.reason = "diverged", f"{why} at t = {plant.k * plant.h:.3f} s"
                break
            if progress is not None and (k % every_progress == 0 or k == n - 1):
                progress(k + 1, n)
    except KeyboardInterrupt:
        result.status, result.reason = "interrupted", "interrupted by the user (Ctrl-C)"
    except (EelyModelError, FloatingPointError, np.linalg.LinAlgError) as exc:
        result.status, result.reason = "diverged", f"{exc} at t = {plant.k * plant.h:.3f} s"
    if bag is not None and result.steps > 0:     # the end, as the simulator node marks it
        bag.write(T.SIM_STATUS, plant.k * plant.h_ns, msg.sim_status(plant.k * plant.h_ns, 0, 0))
    result.wall_s = clock() - t_start
    result.t_end = plant.k * plant.h
    result.info = run_info(objs, result.steps, every)
    return result


def run_to_directory(objs: RunObjects, out: str | Path, steps: int | None = None,
                     record_every: int | None = None,
                     progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Run and write the run directory of SPEC 10 (``bag/``, ``metrics.json``, ...).

    Raises
    ------
    RunError
        if the run diverged or was interrupted; the directory holds the bag up to that point
        and a ``metrics.json`` that says so.
    """
    from eely_bringup.analysis import analyse_run  # matplotlib only when a run is written

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bag = BagWriter(out / "bag", run_topics(objs))
    every = objs.scenario.record_every if record_every is None else int(record_every)
    n = objs.scenario.steps if steps is None else int(steps)
    bag.add_run_info(run_info(objs, n, every))
    try:
        result = simulate(objs, bag, steps, record_every, progress)
    except BaseException:
        bag.close()                        # keep what was recorded, then re-raise
        raise
    bag.set_custom_data({"eely_run": json.dumps({**result.info, "status": result.status,
                                                 "reason": result.reason,
                                                 "wall_s": round(result.wall_s, 3)})})
    bag.close()
    analyse_run(out)
    if result.status != "completed":
        raise RunError(f"run {result.status}: {result.reason}; {out} holds the bag up to "
                       f"t = {result.t_end:.3f} s and metrics.json says so")
    return result


def real_time_factor(result: RunResult, h: float) -> float:
    """Simulated seconds per wall second of a run."""
    return result.steps * h / result.wall_s if result.wall_s > 0 else math.inf
