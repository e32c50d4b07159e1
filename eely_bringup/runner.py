"""The in-process runner: plant, reference, supervisor and controller in one process.

It drives the same pure, stamp-driven loop objects the ROS 2 nodes drive, in the order of
the lockstep graph: at step k the plant's state x_k (stamp k h) goes to the reference
ticker (references depend on time only), the supervisor loop (mode and sigma reference
from the joint state), the controller's input pairing and the controller (command u_k
after allocation); the lockstep plant then integrates to k + 1 with u_k. Every topic of
SPEC 9 is recorded at every ``record_every``-th step, streamed into the bag.

A run that diverges (non-finite or beyond :data:`~eely_sim_node.lockstep.SANE_LIMITS`) or
is interrupted stops, finalises its bag up to that point and writes metrics that say so.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eely_bringup.analysis import PLOT_ROWS, analyse_run, write_analysis
from eely_bringup.blocks import StepBlocks
from eely_bringup.errors import RunError
from eely_bringup.run_records import RunRecords
from eely_model import (
    ConstantCurrent,
    EelyModel,
    EelyModelError,
    ModelParameters,
    load_model,
    load_parameters,
)
from eely_model.lie import quats_to_rpy
from eely_model.scenario import (
    Scenario,
    initial_state,
    load_scenario,
    split_overrides,
)
from eely_msgs_py import RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.bag import BagWriter, MemoryBag, RecordBatch
from eely_msgs_py.codec import command_bounds, command_check
from eely_msgs_py.messages import (
    StepMessages,
    StepRows,
    allocation_into,
    step_rows,
    supervisor_into,
)
from eely_osf_controller import (
    ControlOutput,
    Gains,
    OSFController,
    SupervisorOutput,
    TaskSpec,
    load_gains,
    task_specs,
)
from eely_osf_controller.estimation import StateEstimator
from eely_osf_controller.loop import SupervisorLoop, active_mask
from eely_reference import FilterOutput, ReferenceGenerator
from eely_reference.loop import ReferenceTicker, block_references
from eely_sim_node import Plant
from eely_sim_node.lockstep import LockstepPlant
from eely_sim_node.plant import world_description

PARTS = ("plant", "reference", "supervisor", "controller", "recording", "blocks")
"""A run's time shares (:attr:`RunResult.shares`); ``plant``: its steps and readings (the
sensors' chunks of draws included), and the command's check; ``blocks``: the controller and
the plant together in compiled blocks of steps (:mod:`eely_bringup.blocks`)."""

BLOCK_STEPS = 256
"""Steps of the in-process runner's compiled blocks (:func:`simulate`)."""

REFERENCE_BATCH = 250
"""Steps the in-process run's reference generator runs per call (0.5 s of a 2 ms step): the
same references as one call per step, bit for bit (:class:`ReferenceTicker`'s batch)."""


@dataclass
class RunObjects:
    """The pure objects of one run, built from a scenario (the nodes build one each)."""

    scenario: Scenario
    law: str
    plant: Plant
    ticker: ReferenceTicker
    supervisor: SupervisorLoop | None
    controller: OSFController
    messages: RunMessages
    task_specs: tuple[TaskSpec, ...]
    estimator: StateEstimator | None = None
    """Between the sensors and the controller and supervisor (``estimation`` on)."""

    @property
    def generator(self) -> ReferenceGenerator:
        """The reference generator (driven by :attr:`ticker`)."""
        return self.ticker.generator


def run_topics(scenario: Scenario, realtime: bool = False) -> dict[str, str]:
    """Topic -> type of everything a run of ``scenario`` publishes (SPEC 9).

    No supervisor status without a set-based task, only the reference topics of the
    scheduled tasks (a set-based sigma task takes its reference from
    ``/eely/supervisor/status``), and the ground-truth and delivered-actuator topics
    (:data:`~eely_msgs_py.topics.WORLD_TOPICS`) only in a scenario with a ``world``, the
    estimate's (:data:`~eely_msgs_py.topics.ESTIMATE_TOPICS`) only with ``estimation`` on.
    With the simulator as a real-time driver (``realtime``) there is no ``/clock`` and
    there is the driver's ``/eely/sim/timing``.
    """
    kinds = set(scenario.scheduled_kinds)
    left_out = T.CLOCK if realtime else T.SIM_TIMING
    return {topic: msgtype for topic, msgtype in T.TOPIC_TYPES.items()
            if topic != left_out
            and not (topic == T.SUPERVISOR_STATUS and not scenario.set_based_tasks)
            and not (topic in T.WORLD_TOPICS and scenario.world is None)
            and not (topic in T.ESTIMATE_TOPICS and not scenario.estimation.on)
            and not any(topic == ref and kind not in kinds
                        for kind, ref in T.REFERENCE_TOPICS.items())}


def run_messages(scenario: Scenario, params: ModelParameters | None = None) -> RunMessages:
    """The codecs of a scenario's run (names from the parameters, the task components).

    The supervisor's status holds the set-based tasks' entries (the actuation index's
    alone for a run without one: the layout of the study's runs).
    """
    params = load_parameters() if params is None else params
    n_q = len(params.joints)
    specs = task_specs(scenario)
    set_based = [spec.reference_key(n_q) for spec in specs if spec.set_based]
    return RunMessages([j.name for j in params.joints], [t.name for t in params.thrusters],
                       [c for spec in specs for c in spec.components(n_q)],
                       set_based or ("sigma",))


def build_run(scenario: Scenario, law: str, gains: Gains,
              plant_model: EelyModel | None = None,
              controller_model: EelyModel | None = None) -> RunObjects:
    """Plant, reference generator, supervisor and controller of a scenario.

    Each comes from its own factory, as each node builds its own. The plant's model
    carries the scenario's current; the controller's model is a separate instance in still
    water unless ``controller_model`` is given.
    """
    plant = Plant.from_scenario(scenario, plant_model)
    if controller_model is None:
        controller_model = load_model(current=ConstantCurrent())
    controller = OSFController.from_scenario(scenario, law, gains, controller_model)
    x0 = initial_state(controller_model, scenario)
    # the controller model's evaluation gives sigma (the same bits as index_and_gradient,
    # which the nodes use): its kernel is the one the controller steps with anyway
    sigma0 = controller_model.evaluate(x0, rates=False).sigma
    supervisor = None
    if scenario.set_based_tasks:
        supervisor = SupervisorLoop.from_scenario(scenario, controller_model, sigma0)
    generator = ReferenceGenerator.from_scenario(scenario, sigma0)
    messages = run_messages(scenario, plant.model.params)
    ticker = ReferenceTicker.from_scenario(scenario, generator, batch=REFERENCE_BATCH)
    estimator = None
    if scenario.estimation.on:
        estimator = StateEstimator(controller_model, scenario.world.sensors
                                   if scenario.world is not None else None, scenario.step,
                                   scenario.estimation)
    return RunObjects(scenario, law, plant, ticker, supervisor, controller, messages,
                      controller.tasks, estimator)


def sim_objects(scenario_ref: str | Path, law: str, overrides: Mapping[str, Any],
                gains_file: str | Path | None = None) -> RunObjects:
    """The run objects of ``eely sim SCENARIO --controller LAW --set ...``.

    ``overrides``: flat dotted keys as :func:`~eely_bringup.overrides.parse_overrides` gives
    them (``gains.*`` keys go to the gains). ``eely sim`` and every campaign run build their
    objects here, so a campaign's printed command reproduces its run bit for bit.
    """
    sc_over, gain_over = split_overrides(overrides)
    scenario = load_scenario(scenario_ref, sc_over)
    return build_run(scenario, law, load_gains(gains_file, gain_over))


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
    plant_world = objs.plant.world
    return describe_run(objs.scenario, objs.law, objs.messages, steps, record_every,
                        None if plant_world is None else plant_world.describe())


def describe_run(scenario: Scenario, law: str, messages: RunMessages, steps: int,
                 record_every: int = 1, world: dict[str, Any] | None = None
                 ) -> dict[str, Any]:
    """The run description of a scenario run with a law (the bag's ``eely_run``).

    ``world``: the plant's world description if at hand (default: drawn again from the
    scenario, :func:`~eely_sim_node.plant.world_description`, the same values).
    """
    sup = scenario.set_based_task
    if scenario.world is not None and world is None:
        world = world_description(scenario)
    world_entry: dict[str, Any] = {} if world is None else {"world": world}
    if any(t.kind != "sigma" for t in scenario.set_based_tasks):    # a plugin's set-based
        world_entry["set_based"] = [                                 # tasks, and their bounds
            {"name": name, "kind": t.kind, "lower": _finite(t.lower),
             "upper": _finite(t.upper)}
            for name, t in zip(messages.set_based, scenario.set_based_tasks, strict=True)]
    alloc = scenario.allocation
    return {"scenario": scenario.id, "title": scenario.title, "controller": law,
            "duration_s": scenario.duration, "step_s": scenario.step, "steps": steps,
            "record_every": record_every,
            "tasks": [t.kind + (" (set-based)" if t.set_based else "") for t in scenario.tasks],
            "sigma_min": sup.sigma_min if sup else None,
            "activation": ({"law": sup.activation, "band": sup.band,
                            "release_rate": sup.release_rate} if sup and
                           sup.activation == "smooth" else {"law": "switch"} if sup else None),
            "allocation": {"method": alloc.method, "damping": alloc.damping,
                           "lambda": alloc.lam, "threshold": alloc.threshold,
                           "failed": list(alloc.failed)},
            "joint_names": list(messages.joint_names),
            "thruster_names": list(messages.thruster_names),
            "components": list(messages.components), **world_entry,
            **({"estimation": {"filter": est.filter,
                               "linear_acceleration": est.linear_acceleration,
                               "angular_acceleration": est.angular_acceleration,
                               "joint_acceleration": est.joint_acceleration}}
               if (est := scenario.estimation).on else {})}


def _finite(v: float) -> float | None:
    """``v``, or None for an infinite bound (JSON has no inf)."""
    return v if math.isfinite(v) else None


def _step_batch(bag: BagWriter | MemoryBag, msg: RunMessages, references: list[str],
                world: bool, supervised: bool, estimated: bool = False) -> RecordBatch:
    """The messages written at every recorded step, in the order the runner writes them.

    ``references``: the recorded reference topics; ``estimated``: the estimate's topics.
    """
    topics = [T.CLOCK, T.ODOMETRY, T.JOINTS, T.HEAD]
    if world:
        topics += [T.GROUND_TRUTH_ODOMETRY, T.GROUND_TRUTH_JOINTS]
    if estimated:
        topics += list(T.ESTIMATE_TOPICS)
    topics += references
    if supervised:
        topics.append(T.SUPERVISOR_STATUS)
    topics += [T.CONTROLLER_STATUS, T.ACTUATORS, T.ALLOCATION_STATUS]
    return RecordBatch(bag, [(topic, msg.templates[topic]) for topic in topics])


class _Recorder:
    """A run's recording: the rows of steps into the bag, every ``every``-th step.

    A step's messages (:class:`~eely_msgs_py.messages.StepMessages`), then the simulator's
    status when its counts change; in a world, after the step, what the actuators
    delivered over it.
    """

    def __init__(self, bag: BagWriter | MemoryBag, objs: RunObjects, rows: StepRows,
                 loop: LockstepPlant, every: int) -> None:
        sc, msg, model = objs.scenario, objs.messages, objs.plant.model
        self.world = objs.plant.world is not None
        refs = [topic for kind, topic in T.REFERENCE_TOPICS.items()
                if kind in sc.scheduled_kinds]
        self.batch = _step_batch(bag, msg, refs, self.world, objs.supervisor is not None,
                                 objs.estimator is not None)
        self.messages = StepMessages(msg, self.batch.messages, model.kernel.axes,
                                     model.kernel.lengths, rows)
        self.bag, self.msg, self.rows, self.loop, self.every = bag, msg, rows, loop, every

    def step(self, i: int, k: int, stamp_ns: int, rejected: int) -> None:
        """Row ``i``'s messages, as step ``k`` stamped ``stamp_ns`` (if it is recorded)."""
        if k % self.every:
            return
        self.messages.put(i)
        self.batch.write(stamp_ns)
        counts = self.loop.status_due(rejected)     # published when the counts change
        if counts is not None:
            self.bag.write(T.SIM_STATUS, stamp_ns, self.msg.sim_status(stamp_ns, *counts))

    def delivered(self, i: int, k: int, stamp_ns: int) -> None:
        """In a world: what the actuators delivered over step ``k`` (row ``i``)."""
        if self.world and k % self.every == 0:
            self.bag.write(T.APPLIED_ACTUATORS, stamp_ns,
                           self.msg.actuators(stamp_ns, self.rows.delivered[i],
                                              T.APPLIED_ACTUATORS))

    def block(self, k0: int, stamp0: int, done: int, rejected: int) -> None:
        """The rows of ``done`` steps from step ``k0`` stamped ``stamp0``."""
        h_ns = self.loop.plant.h_ns
        for i in range(done):
            st = stamp0 + i * h_ns
            self.step(i, k0 + i, st, rejected)
            self.delivered(i, k0 + i, st)

    def end(self, stamp_ns: int, counts: tuple[int, int, int]) -> None:
        """The simulator's status at the run's end."""
        self.bag.write(T.SIM_STATUS, stamp_ns, self.msg.sim_status(stamp_ns, *counts))


class _RowRecorder:
    """A run's recording into :class:`~eely_bringup.run_records.RunRecords` (metrics only).

    :class:`_Recorder`'s steps without messages; a block's recorded rows at once.
    """

    def __init__(self, records: RunRecords, rows: StepRows, loop: LockstepPlant,
                 every: int) -> None:
        records.bind(rows)
        self.records, self.loop, self.every = records, loop, every

    def step(self, i: int, k: int, stamp_ns: int, rejected: int) -> None:
        """Row ``i`` as step ``k`` stamped ``stamp_ns`` (if it is recorded)."""
        if k % self.every:
            return
        self.records.put(i, 1, 1, stamp_ns)
        counts = self.loop.status_due(rejected)
        if counts is not None:
            self.records.status(stamp_ns, counts)

    def delivered(self, i: int, k: int, stamp_ns: int) -> None:
        """What the actuators delivered over step ``k`` (row ``i``)."""
        if k % self.every == 0:
            self.records.applied(i)

    def block(self, k0: int, stamp0: int, done: int, rejected: int) -> None:
        """The rows of ``done`` steps from step ``k0`` stamped ``stamp0``.

        No count of the simulator's status changes inside a block: it can be due only at
        the block's first recorded step.
        """
        first = -k0 % self.every
        if first >= done:
            return
        stamp = stamp0 + first * self.loop.plant.h_ns
        self.records.put(first, self.every, len(range(first, done, self.every)), stamp,
                         delivered=True)
        counts = self.loop.status_due(rejected)
        if counts is not None:
            self.records.status(stamp, counts)

    def end(self, stamp_ns: int, counts: tuple[int, int, int]) -> None:
        """The simulator's status at the run's end."""
        self.records.status(stamp_ns, counts)


class _Loop:
    """The in-process closed loop of :func:`simulate`: its objects, their steps, the times.

    Parameters as :func:`simulate`'s; ``n`` steps, recorded every ``every``-th.
    """

    def __init__(self, objs: RunObjects, bag: BagWriter | MemoryBag | RunRecords | None,
                 n: int, every: int, block_steps: int) -> None:
        self.objs = objs
        self.n = n
        plant, ctrl, sup = objs.plant, objs.controller, objs.supervisor
        self.loop = LockstepPlant(plant, n)
        model = plant.model
        self.n_t = model.n_thrusters
        self.rows = step_rows(max(block_steps, 1), model.n_joints, self.n_t,
                              int(ctrl.offsets[-1]), len(objs.messages.set_based))
        self.recorder: _Recorder | _RowRecorder | None = None
        if isinstance(bag, RunRecords):
            self.recorder = _RowRecorder(bag, self.rows, self.loop, every)
        elif bag is not None:
            self.recorder = _Recorder(bag, objs, self.rows, self.loop, every)
        self.accepted = command_check(objs.messages)
        self.blocks = None
        if block_steps > 1 and objs.ticker.lead == 0 and StepBlocks.applies(ctrl, sup):
            self.blocks = StepBlocks(self.loop, ctrl, sup, command_bounds(objs.messages),
                                     self.rows, objs.estimator)
        self.block_steps = max(block_steps, 1)
        self.pending: Mapping[str, np.ndarray] = {}  # references ticked as a block
        self.pending_ns = self.pending_end = 0      # their first stamp, the one after the last
        self.rejected = 0
        self.k = 0
        self.ticked_ns = plant.stamp_ns            # the ticks before this stamp came
        self.shares = dict.fromkeys(PARTS, 0.0)

    def references(self, stamp_ns: int, count: int) -> int:
        """Tick the references from ``stamp_ns`` on as a block if not yet; their row there.

        ``count``: the steps wanted from there; a block's or :data:`REFERENCE_BATCH` of them
        are ticked at once (the same references as a tick per step).
        """
        h_ns = self.objs.plant.h_ns
        if not self.pending_ns <= stamp_ns < self.pending_end:
            count = min(max(self.block_steps, REFERENCE_BATCH), count)
            self.pending = self.objs.ticker.tick_block(stamp_ns, count)
            self.pending_ns, self.pending_end = stamp_ns, stamp_ns + count * h_ns
        return (stamp_ns - self.pending_ns) // h_ns

    def block(self, clock: Callable[[], float]) -> int:
        """Up to a block of steps in one compiled call (:mod:`.blocks`); how many."""
        assert self.blocks is not None
        plant = self.objs.plant
        t0 = clock()
        st = plant.stamp_ns
        first = self.references(st, self.n - self.k)
        count = min(self.blocks.steps, (self.pending_end - st) // plant.h_ns)
        t1 = clock()
        done = self.blocks.run(count, self.pending, first, self.k)
        t2 = clock()
        if self.recorder is not None:
            self.recorder.block(self.k, st, done, self.rejected)
        self.shares["reference"] += t1 - t0
        self.shares["blocks"] += t2 - t1
        self.shares["recording"] += clock() - t2
        self.k += done
        if done:
            self.ticked_ns = plant.stamp_ns
        return done

    def single(self, clock: Callable[[], float]) -> bool:
        """One step on the per-step path (the nodes' calls); whether the run goes on."""
        objs, loop, rows, est = self.objs, self.loop, self.rows, self.objs.estimator
        ctrl, sup = objs.controller, objs.supervisor
        t0 = clock()
        s = loop.sample()            # the plant's reading (a chunk of the sensors' draws)
        t1 = clock()
        row = self.references(s.stamp_ns, self.n - self.k)
        refs = block_references(self.pending, row)
        t2 = clock()
        x = s.x if est is None else est.estimate(self.k, s.x)    # what the controller sees
        ev = ctrl.evaluate(x, s.t)          # one evaluation, shared with the supervisor
        t3 = clock()
        so: tuple[SupervisorOutput, ...] = ()
        if sup is not None:
            so = sup.step(x, ev)
            for name, o in zip(sup.names, so, strict=True):
                refs[name] = o.reference     # a set-based reference is the supervisor's
        t4 = clock()
        out = ctrl.step(s.stamp_ns, x, refs, active_mask(objs.task_specs, [o.mode for o in so]
                                                         if so else None), ev, t=s.t,
                        activation=so[0].activation if so and ctrl.smooth else None)
        t5 = clock()
        if self.recorder is not None:
            _fill_row(rows, s.x, s.truth, loop.applied, objs.plant.delivered, refs, so, out,
                      self.n_t)
            rows.estimate[0] = x
            self.recorder.step(0, self.k, s.stamp_ns, self.rejected)
        t6 = clock()
        if self.accepted(out.u):
            going_on = loop.command(s.stamp_ns, out.u)
        else:                              # as the simulator node: rejected, the policy
            self.rejected += 1
            going_on = loop.timeout()
        if est is not None:                # the estimator predicts with what was applied
            est.command(loop.applied)
        t7 = clock()
        if self.recorder is not None:
            rows.delivered[0] = objs.plant.delivered
            self.recorder.delivered(0, self.k, s.stamp_ns)
        sh = self.shares
        sh["plant"] += t1 - t0 + t7 - t6
        sh["reference"] += t2 - t1
        sh["supervisor"] += t4 - t3
        sh["controller"] += t3 - t2 + t5 - t4
        sh["recording"] += t6 - t5 + clock() - t7
        self.k += 1
        self.ticked_ns = objs.plant.stamp_ns
        return going_on and not loop.reason


def _fill_row(rows: StepRows, x: np.ndarray, truth: np.ndarray, applied: np.ndarray,
              delivered: np.ndarray, refs: Mapping[str, FilterOutput],
              so: tuple[SupervisorOutput, ...], out: ControlOutput, n_t: int) -> None:
    """Row 0 of ``rows``: what the per-step path recorded at its step."""
    rows.x[0] = x
    rows.truth[0] = truth
    rows.effort[0] = applied[n_t:]
    rows.true_effort[0] = delivered[n_t:]
    for kind, dst in (("head", rows.head_ref), ("joints", rows.joint_ref),
                      ("sigma", rows.sigma_ref)):
        ref = refs.get(kind)
        if ref is not None and dst.shape[2] == ref.value.shape[0]:
            dst[0, 0], dst[0, 1], dst[0, 2] = ref.value, ref.rate, ref.accel
    for slot, o in enumerate(so):
        value, rate, accel = (float(v[0]) for v in o.reference)
        at = slot * T.STATUS_SIZE
        supervisor_into(rows.supervisor[0, at:at + T.STATUS_SIZE], float(o.mode),
                        float(o.setpoint), float(o.sigma), float(o.sigma_dot), value, rate,
                        accel, float(o.activation))
    rows.e[0] = out.e
    rows.e_dot[0] = out.e_dot
    rows.sigma[0] = out.sigma
    rows.sigma_dot[0] = out.sigma_dot
    rows.u[0] = out.u
    a = out.allocation
    allocation_into(rows.allocation[0], float(a.residual), float(a.saturated),
                    float(a.status), float(a.scale))


def simulate(objs: RunObjects, bag: BagWriter | MemoryBag | RunRecords | None,
             steps: int | None = None,
             record_every: int | None = None,
             progress: Callable[[int, int], None] | None = None,
             block_steps: int = BLOCK_STEPS) -> RunResult:
    """Run the loop for ``steps`` (default: the scenario's) and record into ``bag``.

    The loop objects are those the nodes drive: the lockstep plant (step gating,
    divergence), the reference ticker, the supervisor loop and the controller, in the
    graph's order; the ticker's generator runs a block of steps per call (the same
    references as one call per step, bit for bit).

    Where :meth:`StepBlocks.applies <eely_bringup.blocks.StepBlocks.applies>` (a built-in
    law on built-in tasks with the switch, in any world), up to ``block_steps`` steps are
    made in one compiled call (:mod:`eely_bringup.blocks`; their time is the ``blocks``
    share): the same kernels on the same values as the per-step loop, so the same messages
    in the same order, and the loop objects left as those steps leave them. A step a block
    does not take (a rejected command, a divergence, an error) is taken on the per-step
    path, which says what happened. ``block_steps`` 0 or 1: every step one at a time.
    """
    if not isinstance(block_steps, int) or isinstance(block_steps, bool) or block_steps < 0:
        raise RunError(f"block_steps: must be an integer >= 0 (0 or 1: no blocks), got "
                       f"{block_steps!r}")
    sc = objs.scenario
    n = sc.steps if steps is None else int(steps)
    every = sc.record_every if record_every is None else int(record_every)
    run = _Loop(objs, bag, n, every, block_steps)
    plant, loop = objs.plant, run.loop
    clock = time.perf_counter
    result = RunResult(0, 0.0, run.shares)
    every_progress = max(1, n // 200)
    t_start = clock()
    try:
        while run.k < n:
            k = run.k
            done = run.block(clock) if run.blocks is not None else 0
            going_on = (run.k < n and not loop.finished) if done else run.single(clock)
            result.steps = run.k
            if progress is not None and (run.k >= n or (run.k - 1) // every_progress
                                         > (k - 1) // every_progress):
                progress(run.k, n)
            if loop.reason:
                result.status, result.reason = "diverged", loop.reason
                break
            if not going_on:
                break
    except KeyboardInterrupt:
        result.status, result.reason = "interrupted", "interrupted by the user (Ctrl-C)"
    except (EelyModelError, FloatingPointError, np.linalg.LinAlgError) as exc:
        result.status, result.reason = "diverged", f"{exc} at t = {plant.k * plant.h:.3f} s"
        run.ticked_ns = plant.stamp_ns + plant.h_ns  # the failed step's tick came
    if run.pending_ns <= run.ticked_ns < run.pending_end:   # ended inside a block's ticks
        objs.ticker.rewind(run.ticked_ns)
    if run.recorder is not None and result.steps > 0:   # the end, as the simulator node
        counts = loop.status_due(run.rejected, final=True)  # marks it
        run.recorder.end(plant.stamp_ns, counts or (0, 0, 0))
    result.wall_s = clock() - t_start
    result.t_end = plant.k * plant.h
    result.info = run_info(objs, result.steps, every)
    return result


def run_to_directory(objs: RunObjects, out: str | Path, steps: int | None = None,
                     record_every: int | None = None,
                     progress: Callable[[int, int], None] | None = None,
                     plots: bool = True, keep_bag: bool = True) -> RunResult:
    """Run and write the run directory of SPEC 10 (``bag/``, ``metrics.json``, ...).

    ``plots``: also the figures and the animation (``plots/``, linked from ``report.md``).
    ``keep_bag``: False writes no ``bag/``: the metrics are accumulated as the run goes
    (:class:`~eely_bringup.run_records.RunRecords`), the same as from the bag, bit for bit,
    and the figures drawn from every k-th step (every step of a run of up to
    :data:`~eely_bringup.analysis.PLOT_ROWS` recorded steps).

    Raises
    ------
    RunError
        if the run diverged or was interrupted; the directory holds the bag up to that point
        (with ``keep_bag``) and a ``metrics.json`` that says so.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    every = objs.scenario.record_every if record_every is None else int(record_every)
    n = objs.scenario.steps if steps is None else int(steps)
    kernel = objs.plant.model.kernel
    sink: BagWriter | RunRecords = (
        BagWriter(out / "bag", run_topics(objs.scenario)) if keep_bag else
        RunRecords(objs.messages, run_topics(objs.scenario), run_info(objs, n, every),
                   kernel.axes, kernel.lengths, PLOT_ROWS if plots else 0))
    if isinstance(sink, BagWriter):
        sink.add_run_info(run_info(objs, n, every))
    try:
        result = simulate(objs, sink, steps, record_every, progress)
    except BaseException:
        if isinstance(sink, BagWriter):
            sink.close()                   # keep what was recorded, then re-raise
        raise
    final = {**result.info, "status": result.status, "reason": result.reason,
             "wall_s": round(result.wall_s, 3)}
    if isinstance(sink, BagWriter):
        sink.add_run_info(final)
        sink.close()
        analyse_run(out, plots=plots)
    else:
        write_analysis(out, *sink.result(final), plots=plots)
    if result.status != "completed":
        held = "the bag up to" if keep_bag else "the metrics of the run up to"
        raise RunError(f"run {result.status}: {result.reason}; {out} holds {held} t = "
                       f"{result.t_end:.3f} s and metrics.json says so")
    return result


WARM_PARTS = ("controller", "loop")
"""The two shares of a run's kernels :func:`warm_kernels` compiles, one per process."""


def warm_kernels(part: str) -> float:
    """Load, or compile, one share of a run's kernels in this process; returns seconds.

    numba compiles a kernel at its first call and caches it on disk
    (:mod:`eely_model.jit`). A fresh install compiles every kernel of a run; processes
    that start at once (a test fixture's two workers) would each compile all of them.
    Called with ``"controller"`` in one process and ``"loop"`` in the other, they share
    the work:

    - ``"controller"``: the in-process runner's block of steps (:mod:`.blocks`: the
      controller model's evaluation, the supervisor's switch, the control step and the
      plant's step in one kernel; in the perfect world and in scenario IV's);
    - ``"loop"``: the plant's step and the head pose (perfect world and scenario IV's),
      the actuation index, the reference filter, the supervisor's step, the recording (into
      messages and into the analysis' rows) and the analysis' angles and indices, none of
      which needs the controller's kernels; last, the controller's own per-step kernels
      (what its node runs), whose parts the other process has compiled for the block by
      then, and the state estimator's (scenario IV's sensors).

    Each process then loads from the cache what the other compiled (a kernel asked for
    before the other has written it is compiled again: slower, never different).

    Raises
    ------
    ValueError
        if ``part`` is not one of :data:`WARM_PARTS`.
    """
    if part not in WARM_PARTS:
        raise ValueError(f"part: must be one of {', '.join(WARM_PARTS)}, got {part!r}")
    from eely_model.jit import check_kernel_cache

    t0 = time.perf_counter()
    check_kernel_cache()
    short = {"duration": 0.004}
    scenarios = (load_scenario("III", short), load_scenario("IV", short))
    if part == "controller":             # the evaluation first: the block links it
        for scenario in scenarios:
            objs = build_run(scenario, "gsta", load_gains())
            if simulate(objs, None, block_steps=2).status != "completed":
                raise RunError("warm_kernels: a block of steps did not run")  # pragma: no cover
    else:                                # no controller here: its model is not evaluated
        for scenario in scenarios:
            plant = Plant.from_scenario(scenario)
            plant.advance(np.zeros(plant.model.n_inputs))
            plant.model.head_pose_of_state(plant.x)
        model = load_model(current=ConstantCurrent())
        SupervisorLoop.from_scenario(scenarios[0], model).step(plant.x)
        ReferenceTicker.from_scenario(scenarios[0], ReferenceGenerator.from_scenario(
            scenarios[0]), batch=REFERENCE_BATCH).tick_block(0, 2)
        msgs = run_messages(scenarios[0], model.params)
        rows = step_rows(1, model.n_joints, model.n_thrusters, 7)
        rows.truth[0] = plant.x
        batch = _step_batch(MemoryBag(run_topics(scenarios[0])), msgs, [T.REFERENCE_HEAD],
                            False, True)
        StepMessages(msgs, batch.messages, model.kernel.axes, model.kernel.lengths,
                     rows).put(0)
        records = RunRecords(msgs, run_topics(scenarios[0]), {"step_s": scenarios[0].step},
                             model.kernel.axes, model.kernel.lengths, plot_rows=0)
        records.bind(rows)
        records.put(0, 1, 1, 0)
        quats_to_rpy(plant.x[None, 3:7])
        model.indices(plant.x[None, 7:7 + model.n_joints])
        controller = build_run(scenarios[0], "gsta", load_gains()).controller
        x0 = initial_state(controller.model, scenarios[0])
        controller.warm_up(x0)
        world = scenarios[1].world
        estimator = StateEstimator(controller.model, world.sensors if world else None,
                                   scenarios[1].step)
        estimator.estimate(0, x0)
        estimator.command(np.zeros(controller.model.n_inputs))
        estimator.estimate(1, x0)
    return time.perf_counter() - t0


def real_time_factor(result: RunResult, h: float) -> float:
    """Simulated seconds per wall second of a run."""
    return result.steps * h / result.wall_s if result.wall_s > 0 else math.inf
