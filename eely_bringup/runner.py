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

from eely_bringup.blocks import StepBlocks
from eely_bringup.errors import RunError
from eely_model import (
    ConstantCurrent,
    EelyModel,
    EelyModelError,
    ModelParameters,
    load_model,
    load_parameters,
)
from eely_model.scenario import (
    Scenario,
    initial_state,
    load_scenario,
    seconds,
    split_overrides,
)
from eely_msgs_py import RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.bag import BagWriter, MemoryBag, RecordBatch
from eely_msgs_py.codec import command_bounds, command_check
from eely_msgs_py.messages import StepMessages
from eely_osf_controller import (
    MODE_ACTIVE,
    MODE_FREE,
    Gains,
    OSFController,
    SetBasedSupervisor,
    TaskSpec,
    load_gains,
    task_specs,
)
from eely_osf_controller.allocation import STATUS_EXCEEDS, STATUS_INSIDE
from eely_osf_controller.loop import InputSync, SupervisorLoop, active_mask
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

    @property
    def generator(self) -> ReferenceGenerator:
        """The reference generator (driven by :attr:`ticker`)."""
        return self.ticker.generator


def run_topics(scenario: Scenario) -> dict[str, str]:
    """Topic -> type of everything a run of ``scenario`` publishes (SPEC 9).

    No supervisor status without a set-based task, only the reference topics of the
    scheduled tasks (a set-based sigma task takes its reference from
    ``/eely/supervisor/status``), and the ground-truth and delivered-actuator topics
    (:data:`~eely_msgs_py.topics.WORLD_TOPICS`) only in a scenario with a ``world``.
    """
    kinds = set(scenario.scheduled_kinds)
    return {topic: msgtype for topic, msgtype in T.TOPIC_TYPES.items()
            if not (topic == T.SUPERVISOR_STATUS and scenario.set_based_task is None)
            and not (topic in T.WORLD_TOPICS and scenario.world is None)
            and not any(topic == ref and kind not in kinds
                        for kind, ref in T.REFERENCE_TOPICS.items())}


def run_messages(scenario: Scenario, params: ModelParameters | None = None) -> RunMessages:
    """The codecs of a scenario's run (names from the parameters, the task components)."""
    params = load_parameters() if params is None else params
    n_q = len(params.joints)
    return RunMessages([j.name for j in params.joints], [t.name for t in params.thrusters],
                       [c for spec in task_specs(scenario) for c in spec.components(n_q)])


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
    sigma0 = controller_model.index_and_gradient(x0[controller_model.layout.q])[0]
    supervisor = None
    if scenario.set_based_task is not None:
        supervisor = SupervisorLoop(SetBasedSupervisor.from_scenario(scenario, sigma0),
                                    controller_model)
    generator = ReferenceGenerator.from_scenario(scenario, sigma0)
    messages = run_messages(scenario, plant.model.params)
    ticker = ReferenceTicker.from_scenario(scenario, generator, batch=REFERENCE_BATCH)
    return RunObjects(scenario, law, plant, ticker, supervisor, controller, messages,
                      controller.tasks)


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
    world_entry = {} if world is None else {"world": world}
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
            "components": list(messages.components), **world_entry}


def _step_batch(bag: BagWriter | MemoryBag, msg: RunMessages, references: list[str],
                world: bool, supervised: bool) -> RecordBatch:
    """The messages written at every recorded step, in the order the runner writes them.

    ``references``: the recorded reference topics.
    """
    topics = [T.CLOCK, T.ODOMETRY, T.JOINTS, T.HEAD]
    if world:
        topics += [T.GROUND_TRUTH_ODOMETRY, T.GROUND_TRUTH_JOINTS]
    topics += references
    if supervised:
        topics.append(T.SUPERVISOR_STATUS)
    topics += [T.CONTROLLER_STATUS, T.ACTUATORS, T.ALLOCATION_STATUS]
    return RecordBatch(bag, [(topic, msg.templates[topic]) for topic in topics])


def _record_block(blocks: StepBlocks, batch: RecordBatch, record: StepMessages,
                  msg: RunMessages, loop: LockstepPlant, rejected: int,
                  references: Mapping[str, np.ndarray], first: int, k0: int, done: int,
                  every: int) -> None:
    """Record the steps ``k0 .. k0 + done - 1`` a block committed, as the per-step loop.

    The same values into the same messages in the same order: a step's command, state
    and status from its row of :attr:`StepBlocks.rows`, its references from the block's
    (row ``first + i``), the effort commanded (and in a world delivered) over the step
    before it; in a world, after the step's messages, what was delivered over it.
    """
    rows = blocks.rows
    c = blocks.cut
    world = blocks.world
    n_t = len(msg.thruster_names)
    h_ns = loop.plant.h_ns
    stamp0 = loop.plant.stamp_ns - done * h_ns
    for i in range(done):
        k = k0 + i
        if k % every:
            continue
        row = rows[i]
        if i > 0:
            effort = rows[i - 1, c[0]:c[1]][n_t:]
            true_effort = rows[i - 1, c[7]:c[8]][n_t:] if world else effort
        else:
            effort = blocks.applied_before[n_t:]
            true_effort = blocks.delivered_before[n_t:] if world else effort
        x = row[:c[0]]
        r = row[c[4]:c[5]]
        j = c[5]
        free = row[j + 5] != 0.0
        record.put(x, row[c[6]:c[7]] if world else x, effort, true_effort,
                   {kind: refs[first + i] for kind, refs in references.items()},
                   None if blocks.supervisor is None else (
                       MODE_FREE if free else MODE_ACTIVE, float(row[j + 6]), float(row[j + 4]),
                       float(row[j + 7]), (r[0:1], r[1:2], r[2:3]), 0.0 if free else 1.0),
                   row[c[2]:c[3]], row[c[3]:c[4]], float(row[j + 4]), float(row[j + 3]),
                   row[c[0]:c[1]], (float(row[j]), int(row[j + 1]),
                                    STATUS_INSIDE if row[j + 2] != 0.0 else STATUS_EXCEEDS,
                                    1.0))
        st = stamp0 + i * h_ns
        batch.write(st)
        counts = loop.status_due(rejected)      # published when the counts change
        if counts is not None:
            batch.bag.write(T.SIM_STATUS, st, msg.sim_status(st, *counts))
        if world:                               # delivered over the step
            batch.bag.write(T.APPLIED_ACTUATORS, st,
                            msg.actuators(st, row[c[7]:c[8]], T.APPLIED_ACTUATORS))


def simulate(objs: RunObjects, bag: BagWriter | MemoryBag | None, steps: int | None = None,
             record_every: int | None = None,
             progress: Callable[[int, int], None] | None = None,
             block_steps: int = BLOCK_STEPS) -> RunResult:
    """Run the loop for ``steps`` (default: the scenario's) and record into ``bag``.

    The loop objects are those the nodes drive: the lockstep plant (step gating,
    divergence), the reference ticker, the supervisor loop and the controller's input
    pairing, in the graph's order. Two calls are fused, bit for bit the separate ones:
    the ticker's generator runs :data:`REFERENCE_BATCH` steps per call, and on the
    controller's compiled path with the switched supervisor the evaluation, the
    supervisor's step and the control step are one call
    (:meth:`OSFController.supervised_step`; its time is the controller's share, the
    supervisor's reads 0).

    Where :meth:`StepBlocks.applies <eely_bringup.blocks.StepBlocks.applies>` (those runs,
    in any world), up to ``block_steps`` steps are made in one compiled call
    (:mod:`eely_bringup.blocks`; their time is the ``blocks`` share), bit for bit the
    per-step loop's: the same messages in the same order, the loop objects left as those
    steps leave them. A step a block does not take (the first, a rejected command, a
    divergence, a fault, a new block of the water or the sensors) is taken one at a time.
    ``block_steps`` 0 or 1: every step one at a time.
    """
    if not isinstance(block_steps, int) or isinstance(block_steps, bool) or block_steps < 0:
        raise RunError(f"block_steps: must be an integer >= 0 (0 or 1: no blocks), got "
                       f"{block_steps!r}")
    sc = objs.scenario
    n = sc.steps if steps is None else int(steps)
    every = sc.record_every if record_every is None else int(record_every)
    plant, ticker, sup, ctrl, msg = (objs.plant, objs.ticker, objs.supervisor,
                                     objs.controller, objs.messages)
    loop = LockstepPlant(plant, n)
    sync = InputSync(sc.scheduled_kinds, sup is not None)
    model = plant.model
    lay = model.layout
    n_t = model.n_thrusters
    world = plant.world is not None
    rejected = 0
    recorded_refs = [(kind, topic) for kind, topic in T.REFERENCE_TOPICS.items()
                     if kind in sc.scheduled_kinds]
    batch = None if bag is None else _step_batch(
        bag, msg, [topic for _, topic in recorded_refs], world, sup is not None)
    # the batch's messages of a step, written by one compiled call
    record = None if batch is None else StepMessages(msg, batch.messages, model.kernel.axes,
                                                     model.kernel.lengths)
    shares = dict.fromkeys(PARTS, 0.0)
    # the switched supervisor and the compiled path: evaluation, supervisor and control
    # step in one call (bit for bit the three; the supervisor's time is then the controller's)
    fused = sup if sup is not None and ctrl.fuses_with(sup.supervisor) else None
    clock = time.perf_counter
    accepted = command_check(msg)
    blocks = None                            # switched and fused, or no supervisor at all
    block_sup = None if fused is None else fused.supervisor
    if (block_steps > 1 and ticker.lead == 0 and (fused is not None or sup is None)
            and StepBlocks.applies(loop, ctrl, block_sup)):
        blocks = StepBlocks(loop, ctrl, block_sup, command_bounds(msg), block_steps)
    dt_block = seconds(plant.h_ns)           # the controller's dt between consecutive stamps
    pending: Mapping[str, np.ndarray] = {}   # references ticked as a block, not used yet
    pending_ns = pending_end = 0             # their first stamp and the one after the last
    # each part's time, summed in locals (a dict entry per part and step costs more)
    t_ref = t_sup = t_ctrl = t_rec = t_plant = t_block = 0.0
    t_start = clock()
    result = RunResult(0, 0.0, shares)
    every_progress = max(1, n // 200)
    k = 0
    ticked_ns = plant.stamp_ns                   # the ticks before this stamp came
    try:
        while k < n:
            if blocks is not None and k > 0 and (fused is None or not fused.first):
                t0 = clock()
                st = plant.stamp_ns
                if st >= pending_end:        # the next block's references, ticked at once
                    count = min(blocks.steps, n - k)
                    pending = ticker.tick_block(st, count)
                    pending_ns, pending_end = st, st + count * plant.h_ns
                first = (st - pending_ns) // plant.h_ns
                count = min(blocks.steps, (pending_end - st) // plant.h_ns)
                t1 = clock()
                done = blocks.run(count, pending, first, dt_block)
                t2 = clock()
                if batch is not None and record is not None:
                    _record_block(blocks, batch, record, msg, loop, rejected, pending, first,
                                  k, done, every)
                t3 = clock()
                t_ref += t1 - t0
                t_block += t2 - t1
                t_rec += t3 - t2
                if done:
                    if progress is not None and (k + done >= n or (
                            (k + done - 1) // every_progress > (k - 1) // every_progress)):
                        progress(k + done, n)
                    k += done
                    result.steps = k
                    ticked_ns = plant.stamp_ns
                if done == count:
                    continue
            # one step on the per-step path (every step without blocks; with them the
            # first and any a block stopped at)
            t0 = clock()
            s = loop.sample()            # the plant's reading (a chunk of the sensors' draws)
            t0s = clock()
            st = s.stamp_ns
            if fused is not None:
                now = None
                if pending_ns <= st < pending_end:           # ticked with a block
                    now = block_references(pending, (st - pending_ns) // plant.h_ns)
                else:
                    for stamp, refs in ticker.tick(st):
                        if stamp == st:
                            now = refs
                if now is None:                # pragma: no cover - lead 0: the tick's own
                    raise RunError(f"no reference for t = {s.t:.3f} s")
                t1 = t1b = t2 = clock()
                out, so = ctrl.supervised_step(st, s.x, now, fused.supervisor, fused.first,
                                               t=s.t)
                fused.first = False
                references = now
                t3 = clock()
            else:
                if pending_ns <= st < pending_end:           # ticked with a block
                    refs = block_references(pending, (st - pending_ns) // plant.h_ns)
                    for kind, ref in refs.items():
                        sync.add_reference(kind, st, ref)
                else:
                    for stamp, refs in ticker.tick(st):
                        for kind, ref in refs.items():
                            sync.add_reference(kind, stamp, ref)
                t1 = clock()
                ev = ctrl.evaluate(s.x, s.t)        # one evaluation, shared with the supervisor
                sync.add_state(st, s.x, ev)
                t1b = clock()
                so = None
                if sup is not None:
                    so = sup.step(s.x[lay.q], s.x[lay.q_dot], (ev.sigma, ev.J_sigma[6:]))
                    sync.add_supervisor(st, so.mode, so.reference, so.activation)
                t2 = clock()
                inp = sync.take(st)
                if inp is None:                    # pragma: no cover - every input was added
                    raise RunError(f"the controller's inputs of t = {s.t:.3f} s are incomplete")
                out = ctrl.step(st, inp.x, inp.references,
                                active_mask(objs.task_specs, inp.mode), inp.evaluation, t=s.t,
                                activation=inp.activation if ctrl.smooth else None)
                references = inp.references
                t3 = clock()
            if batch is not None and record is not None and k % every == 0:
                effort = loop.applied[n_t:]
                a = out.allocation
                # the set-based reference is in the supervisor's status
                record.put(s.x, s.truth, effort, plant.delivered[n_t:] if world else effort,
                           references, None if so is None else (
                               so.mode, so.setpoint, so.sigma, so.sigma_dot, so.reference,
                               so.activation),
                           out.e, out.e_dot, out.sigma, out.sigma_dot, out.u,
                           (a.residual, a.saturated, a.status, a.scale))
                batch.write(st)
                counts = loop.status_due(rejected)  # published when the counts change
                if counts is not None:
                    batch.bag.write(T.SIM_STATUS, st, msg.sim_status(st, *counts))
            t4 = clock()
            if accepted(out.u):
                going_on = loop.command(st, out.u)
            else:                              # as the simulator node: rejected, the policy
                rejected += 1
                going_on = loop.timeout()
            if world and batch is not None and k % every == 0:   # delivered over step k
                batch.bag.write(T.APPLIED_ACTUATORS, st,
                                msg.actuators(st, plant.delivered, T.APPLIED_ACTUATORS))
            t5 = clock()
            t_ref += t1 - t0s
            t_sup += t2 - t1b
            t_ctrl += t3 - t2 + t1b - t1
            t_rec += t4 - t3
            t_plant += t5 - t4 + t0s - t0
            result.steps = k + 1
            ticked_ns = plant.stamp_ns
            if loop.reason:
                result.status, result.reason = "diverged", loop.reason
                break
            if progress is not None and (k % every_progress == 0 or k == n - 1):
                progress(k + 1, n)
            if not going_on:
                break
            k += 1
    except KeyboardInterrupt:
        result.status, result.reason = "interrupted", "interrupted by the user (Ctrl-C)"
    except (EelyModelError, FloatingPointError, np.linalg.LinAlgError) as exc:
        result.status, result.reason = "diverged", f"{exc} at t = {plant.k * plant.h:.3f} s"
        ticked_ns = plant.stamp_ns + plant.h_ns  # the failed step's tick came
    if pending_ns <= ticked_ns < pending_end:    # the run ended inside a block's ticks
        ticker.rewind(ticked_ns)
    shares.update(reference=t_ref, supervisor=t_sup, controller=t_ctrl, recording=t_rec,
                  plant=t_plant, blocks=t_block)
    if bag is not None and result.steps > 0:     # the end, as the simulator node marks it
        counts = loop.status_due(rejected, final=True)
        bag.write(T.SIM_STATUS, plant.stamp_ns,
                  msg.sim_status(plant.stamp_ns, *counts or (0, 0, 0)))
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
    ``keep_bag``: False keeps the messages in memory (:class:`~eely_msgs_py.bag.MemoryBag`)
    and writes no ``bag/``: the same metrics, bit for bit, for runs that keep only those.

    Raises
    ------
    RunError
        if the run diverged or was interrupted; the directory holds the bag up to that point
        and a ``metrics.json`` that says so.
    """
    from eely_bringup.analysis import analyse_run  # matplotlib only when a run is written

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bag: BagWriter | MemoryBag = (BagWriter(out / "bag", run_topics(objs.scenario)) if keep_bag
                                  else MemoryBag(run_topics(objs.scenario)))
    every = objs.scenario.record_every if record_every is None else int(record_every)
    n = objs.scenario.steps if steps is None else int(steps)
    bag.add_run_info(run_info(objs, n, every))
    try:
        result = simulate(objs, bag, steps, record_every, progress)
    except BaseException:
        bag.close()                        # keep what was recorded, then re-raise
        raise
    bag.add_run_info({**result.info, "status": result.status, "reason": result.reason,
                      "wall_s": round(result.wall_s, 3)})
    bag.close()
    analyse_run(out, plots=plots, bag=bag if isinstance(bag, MemoryBag) else None)
    if result.status != "completed":
        raise RunError(f"run {result.status}: {result.reason}; {out} holds the bag up to "
                       f"t = {result.t_end:.3f} s and metrics.json says so")
    return result


WARM_PARTS = ("controller", "loop")
"""The two shares of a run's kernels :func:`warm_kernels` compiles, one per process."""


def warm_kernels(part: str) -> float:
    """Load, or compile, one share of a run's kernels in this process; returns seconds.

    numba compiles a kernel at its first call and caches it on disk
    (:mod:`eely_model.jit`). A fresh install compiles every kernel of a run: about 2 min of
    a core, nearly all of it four kernels (the controller's model evaluation, about 20 %;
    the laws' fused step, 40 %; the supervisor's actuation index and gradient, 25 %; the
    plant's step, 10 %). Processes that start at once (a test fixture's two workers) would
    each compile all of them. Called with ``"controller"`` in one process and ``"loop"`` in
    the other, they share the work:

    - ``"controller"``: the controller's model evaluation, then the law step (one kernel
      for every law: the PID's runs load what this GSTA run compiled), then the
      in-process runner's supervised step that calls both (about 40 s more of a core) and
      its blocks of steps (:mod:`.blocks`, in the perfect world and in scenario IV's,
      about 25 s more each), in scenario III, then the blocks of a list without a
      set-based task (scenario I.I);
    - ``"loop"``: the plant's step and the head pose (perfect world and scenario IV's),
      the actuation index, the reference filter and the supervisor's step, none of which
      needs the controller's kernels.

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
    scenario = load_scenario("III")
    if part == "controller":             # build_run would compute the actuation index
        ctrl = OSFController.from_scenario(scenario, "gsta", load_gains())
        x0 = initial_state(ctrl.model, scenario)
        ctrl.warm_up(x0)
        sup = SetBasedSupervisor.from_scenario(scenario, 0.5)     # a throwaway one
        head = FilterOutput(np.zeros(6), np.zeros(6), np.zeros(6))
        ctrl.supervised_step(0, x0, {"head": head}, sup, True)   # the in-process step
        bounds = command_bounds(run_messages(scenario))
        for world in (None, load_scenario("IV")):                # and its blocks
            stepped = LockstepPlant(Plant.from_scenario(world or scenario), 3)
            stepped.command(0, np.zeros(bounds.size))            # a world's first reading
            blocks = StepBlocks(stepped, ctrl, sup, bounds, 1)
            if blocks.run(1, {"head": np.zeros((1, 3, 6))}, 0, scenario.step) != 1:
                raise RunError("warm_kernels: a block of steps did not run")  # pragma: no cover
        ctrl.reset()
        alone = load_scenario("I.I")             # and the blocks without a supervisor
        ctrl = OSFController.from_scenario(alone, "gsta", load_gains())
        stepped = LockstepPlant(Plant.from_scenario(alone), 2)
        blocks = StepBlocks(stepped, ctrl, None, bounds, 1)
        ctrl.step(0, stepped.plant.x, {"head": head, "sigma": FilterOutput(
            np.zeros(1), np.zeros(1), np.zeros(1))})             # the controller's first step
        if blocks.run(1, {"head": np.zeros((1, 3, 6)), "sigma": np.zeros((1, 3, 1))}, 0,
                      alone.step) != 1:
            raise RunError("warm_kernels: a block of steps did not run")  # pragma: no cover
    else:
        objs = build_run(scenario, "gsta", load_gains())    # the actuation index, at sigma0
        for plant in (objs.plant, Plant.from_scenario(load_scenario("IV"))):
            plant.advance(np.zeros(plant.model.n_inputs))
            plant.model.head_pose_of_state(plant.x)
        objs.ticker.tick(0)
        assert objs.supervisor is not None               # III has a set-based task
        lay = objs.controller.model.layout
        x0 = initial_state(objs.controller.model, scenario)
        objs.supervisor.step(x0[lay.q], x0[lay.q_dot])
    return time.perf_counter() - t0


def real_time_factor(result: RunResult, h: float) -> float:
    """Simulated seconds per wall second of a run."""
    return result.steps * h / result.wall_s if result.wall_s > 0 else math.inf
