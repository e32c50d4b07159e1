"""Benchmark: real-time factor of the in-process closed loop (scenario III, GSTA).

Prints, measured in one run on this machine:

* the real-time factor (simulated s per wall s) without writing a bag (target >= 40) and
  with every topic recorded at every step (target >= 25);
* the same runs on the per-step path (``simulate(..., block_steps=1)``): the runner's
  compiled blocks of steps (:mod:`eely_bringup.blocks`) against one step at a time, the
  ratio of the same invocation's runs;
* the time share of plant, controller (model evaluation included), supervisor (0 when the
  runner fuses its step into the controller's call: STA and GSTA with the switch),
  reference, recording and the blocks (controller and plant together, in compiled blocks
  of steps), in microseconds per step, and recording's cost over the rest of the recorded
  run's step (one run's ratio: it survives the machine's drift);
* the real-time factor of III with each law (PID, STA, GSTA; no bag, alternating runs of
  ``--world-duration`` s): every law should run at the same order of speed;
* the resident memory during the recorded run at a quarter, half and the end of it (the
  bag is streamed: memory must not grow with run length);
* the cost of the imperfect world (SPEC 11): the closed-loop step of III in the perfect
  world against III in scenario IV's world with every effect on (parameter uncertainty,
  Gauss-Markov current with a depth profile, thruster saturation, lag and rate limit, a
  thruster failing, noise, bias, hold and latency on every sensor channel), no bag, in
  alternating runs of the same minutes; target: at most 15 % more. The thruster fails at a
  quarter of the run and a joint sticks at half of it; what a stuck joint costs per step
  is also measured on its own;
* the cost of the state estimate (SPEC 15): IV's step with ``estimation.filter: kalman``
  against without, alternating runs of ``--world-duration`` s; target: at most 25 % more.

Run: ``python bench/closed_loop.py [--duration S] [--world-duration S] [--pairs N]``
(default: the full 250 s; 10 s world runs, 9 pairs: the world ratio is the median of the
pairs' ratios, each world run against the perfect run just before it).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from eely_bringup.runner import (
    BLOCK_STEPS,
    PARTS,
    build_run,
    real_time_factor,
    run_topics,
    simulate,
)
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_msgs_py.bag import BagWriter, MemoryBag
from eely_osf_controller import load_gains


def _rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> None:
    check_kernel_cache()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds")
    parser.add_argument("--world-duration", type=float, default=10.0,
                        help="simulated seconds of each world comparison run")
    parser.add_argument("--pairs", type=int, default=9, help="alternating world/perfect pairs")
    args = parser.parse_args()
    over = {} if args.duration is None else {"duration": args.duration}
    scenario = load_scenario("III", over)
    gains = load_gains()
    for steps in (BLOCK_STEPS, 1):                         # load every kernel once
        warm = build_run(load_scenario("III", {"duration": 2.0}), "gsta", gains)
        simulate(warm, MemoryBag(run_topics(warm.scenario)), block_steps=steps)
    tmp = Path(tempfile.mkdtemp(prefix="eely-bench-"))
    runs = (("no bag", False, BLOCK_STEPS), ("no bag, per step", False, 1),
            ("bag, every step", True, BLOCK_STEPS), ("bag, per step", True, 1))
    try:
        rows = []
        rss: list[tuple[float, float]] = []
        for label, record, steps in runs:
            objs = build_run(scenario, "gsta", gains)
            name = label.replace(" ", "_").replace(",", "")
            bag = BagWriter(tmp / name) if record else None
            marks = [0.1, 0.25, 0.5, 0.75, 1.0] if label == "bag, every step" else []

            def progress(done: int, total: int, marks: list[float] = marks) -> None:
                if marks and done >= marks[0] * total:
                    marks.pop(0)
                    rss.append((done * scenario.step, _rss_mib()))

            result = simulate(objs, bag, progress=progress, block_steps=steps)
            if bag is not None:
                bag.close()
            rows.append((label, result))
        h = scenario.step
        print(f"scenario III, GSTA, {scenario.duration:g} s simulated ({scenario.steps} steps)")
        for label, r in rows:
            rtf = real_time_factor(r, h)
            target = ("" if "per step" in label else
                      f"   (target >= {25.0 if 'bag' in label and label != 'no bag' else 40.0:g})")
            print(f"  {label:18s} real-time factor {rtf:6.2f}, {r.wall_s / r.steps * 1e6:6.1f} "
                  f"us/step{target}")
        res = dict(rows)
        print(f"  blocks / per-step path, the same run's step: no bag "
              f"{res['no bag'].wall_s / res['no bag, per step'].wall_s:.3f}, bag "
              f"{res['bag, every step'].wall_s / res['bag, per step'].wall_s:.3f}")
        print("  time per step [us] (" + " / ".join(label for label, _ in rows) + "):")
        for part in PARTS:
            print(f"    {part:11s} " + " / ".join(
                f"{r.shares[part] / r.steps * 1e6:5.1f}" for _, r in rows))
        bagged = res["bag, every step"].shares
        rest = sum(v for part, v in bagged.items() if part != "recording")
        print(f"  recording / the rest of the recorded run's step: "
              f"{bagged['recording'] / rest:.3f}   (the same run: robust to the machine's drift)")
        print("  resident memory while recording: " + ", ".join(
            f"t = {t:.0f} s: {m:.1f} MiB" for t, m in rss))
        size = sum(f.stat().st_size for f in tmp.glob("bag_every_step/*.mcap")) / 2 ** 20
        print(f"  bag size {size:.1f} MiB")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    laws(args.world_duration, args.pairs)
    node_calls()
    world_cost(args.world_duration, args.pairs)
    estimation_cost(args.world_duration, args.pairs)


def laws(duration: float, pairs: int) -> None:
    """Print the real-time factor of III with each law, no bag, alternating runs.

    With the example plugin installed (``pip install examples/eely_example_plugins``) its
    law ``blsmc`` (plain numpy: in blocks of steps, the compiled stages around its
    ``force``) runs beside them, and its real-time factor is given against GSTA's, set by set.
    """
    import statistics

    from eely_osf_controller import plugins

    check_kernel_cache()                  # called alone: no stale block kernel
    gains = load_gains()
    names = ["pid", "sta", "gsta"] + (["blsmc"] if "blsmc" in plugins.law_names() else [])
    for law in names:
        simulate(build_run(load_scenario("III", {"duration": 1.0}), law, gains), None)
    rtf: dict[str, list[float]] = {law: [] for law in names}
    ctrl: dict[str, list[float]] = {law: [] for law in names}
    scenario = load_scenario("III", {"duration": duration})
    for _ in range(pairs):
        for law in names:
            r = simulate(build_run(scenario, law, gains), None)
            rtf[law].append(real_time_factor(r, scenario.step))
            ctrl[law].append((r.shares["controller"] + r.shares["blocks"]) / r.steps * 1e6)
    print(f"each law, III, {duration:g} s runs, {pairs} alternating sets, no bag (median): "
          + ", ".join(f"{law.upper()} {statistics.median(rtf[law]):.2f} (controller, and the "
                      f"plant in blocks, {statistics.median(ctrl[law]):.0f} us/step)"
                      for law in names))
    if "blsmc" in names:
        ratio = sorted(b / g for b, g in zip(rtf["blsmc"], rtf["gsta"], strict=True))
        print(f"  the plugin law blsmc / GSTA, real-time factor of the same set: median "
              f"{statistics.median(ratio):.3f} ({ratio[0]:.3f}-{ratio[-1]:.3f})   "
              "(target >= 1/3)")
    else:
        print("  (the plugin law: pip install examples/eely_example_plugins to measure it)")


def node_calls(rounds: int = 7, calls: int = 2000) -> None:
    """Print what the nodes run, per call: III, GSTA, at a state of the run.

    The controller node's evaluation and step (the evaluation given), the supervisor
    node's step (its own sigma and gradient) and the simulator's plant step (the perfect
    world); the best of ``rounds`` rounds of ``calls`` calls each [us].
    """
    import time

    import numpy as np

    check_kernel_cache()                  # called alone: no stale block kernel
    objs = build_run(load_scenario("III", {"duration": 2.0}), "gsta", load_gains())
    simulate(objs, None, block_steps=1)
    plant, ctrl, sup = objs.plant, objs.controller, objs.supervisor
    assert sup is not None
    x = plant.x.copy()
    refs = dict(objs.ticker.generator.step(0.0))
    refs["sigma"] = sup.step(x)[0].reference
    ev = ctrl.evaluate(x)
    stamp = [10 ** 12]
    u = np.zeros(plant.model.n_inputs)

    def control() -> None:
        stamp[0] += 2_000_000
        ctrl.step(stamp[0], x, refs, None, ev)

    def plant_step() -> None:
        plant.k = 100
        plant.advance(u)

    out = {}
    for name, call in (("evaluation", lambda: ctrl.evaluate(x)), ("control step", control),
                       ("supervisor step", lambda: sup.step(x)), ("plant step", plant_step)):
        call()
        best = float("inf")
        for _ in range(rounds):
            t0 = time.perf_counter()
            for _ in range(calls):
                call()
            best = min(best, (time.perf_counter() - t0) / calls * 1e6)
        out[name] = best
    print("what the nodes run, per call (III, GSTA; best of "
          f"{rounds} x {calls} calls) [us]: " + ", ".join(f"{k} {v:.1f}" for k, v in out.items())
          + f"; together {sum(out.values()):.1f}")


EVERY_EFFECT = {
    "world.actuators.rate_limit": True,
    "world.current.depth_gradient_per_m": 0.05,
    "world.uncertainty.buoyancy_ratio": 1.005,
    "world.uncertainty.mass": {"dist": "uniform", "low": 0.98, "high": 1.02},
    "world.uncertainty.inertia": {"dist": "uniform", "low": 0.95, "high": 1.05},
    "world.uncertainty.center_of_gravity_m": {"dist": "uniform", "low": -0.002, "high": 0.002},
    "world.sensors.joint_rate_deg_s": {"noise_std": 0.1, "bias_std": 0.05, "rate_hz": 250.0,
                                       "latency_steps": 2},
}
"""Scenario IV's world plus the effects IV leaves off: every effect on."""


def world_cost(duration: float, pairs: int) -> None:
    """Print the closed-loop step in the perfect world against every effect on."""
    import statistics

    check_kernel_cache()                  # called alone: no stale block kernel
    gains = load_gains()
    thruster = {"thruster": "thruster4", "t": duration / 4}
    runs: dict[str, tuple[str, dict[str, object]]] = {
        "perfect": ("III", {}),
        "world": ("IV", {**EVERY_EFFECT, "world.actuators.faults": [
            thruster, {"joint": "joint5", "t": duration / 2}]}),
        "no stuck joint": ("IV", {**EVERY_EFFECT, "world.actuators.faults": [thruster]}),
        "stuck from t = 0": ("IV", {**EVERY_EFFECT, "world.actuators.faults": [
            thruster, {"joint": "joint5", "t": 0.0}]}),
    }
    warm = {**EVERY_EFFECT, "world.actuators.faults": [   # every kernel loaded: the
        {"thruster": "thruster4", "t": 0.2}, {"joint": "joint5", "t": 0.4}]}  # held step too
    simulate(build_run(load_scenario("IV", warm, 1.0), "gsta", gains), None)
    # and the perfect world's: the first pair's perfect run loaded them (that pair read 0.61)
    simulate(build_run(load_scenario("III", {}, 1.0), "gsta", gains), None)
    per_step: dict[str, list[float]] = {k: [] for k in runs}
    parts: dict[str, list[dict[str, float]]] = {k: [] for k in runs}
    for _ in range(pairs):
        for label, (sid, over) in runs.items():
            result = simulate(build_run(load_scenario(sid, over, duration), "gsta", gains),
                              None)
            per_step[label].append(result.wall_s / result.steps * 1e6)
            parts[label].append({p: v / result.steps * 1e6 for p, v in result.shares.items()})
    med = {k: statistics.median(v) for k, v in per_step.items()}
    print(f"imperfect world, GSTA, {duration:g} s runs, {pairs} alternating sets, "
          f"no bag (median us/step):")
    for label in runs:
        shares = "  ".join(f"{p} {statistics.median(s[p] for s in parts[label]):.1f}"
                           for p in PARTS if p != "recording")
        print(f"  {label:18s} {med[label]:7.1f} us/step  ({shares})")
    # each set's world run against the perfect run just before it: a burst of the machine's
    # noise moves a pair, not the median of the pairs
    pair = sorted(w / p for w, p in zip(per_step["world"], per_step["perfect"], strict=True))
    ratio = statistics.median(pair)
    print(f"  every effect on / perfect world: {ratio:.3f} (median of {pairs} pairs, "
          f"{pair[0]:.3f}-{pair[-1]:.3f}; of the medians "
          f"{med['world'] / med['perfect']:.3f})   (target <= 1.15; the thruster fails at "
          f"{duration / 4:g} s, the joint sticks at {duration / 2:g} s)")
    step = {k: statistics.median(s["plant"] + s["blocks"] + s["controller"] for s in v)
            for k, v in parts.items()}
    extra = step["stuck from t = 0"] - step["no stuck joint"]
    print(f"  a stuck joint costs the plant and controller {extra:.1f} us/step while it is "
          f"stuck (its brake torque, from the first stage's dynamics)")


def estimation_cost(duration: float, pairs: int) -> None:
    """Print IV's in-process step with the state estimate against without (SPEC 15).

    Alternating runs of the same minutes; each pair's ratio against the run just before
    it, and the median of the pairs. Both runs take the compiled blocks of steps (with a
    filter, each step of a block estimates first).
    """
    import statistics

    check_kernel_cache()                  # called alone: no stale block kernel
    gains = load_gains()
    runs = {"sensors": {}, "kalman": {"estimation.filter": "kalman"}}
    for over in runs.values():
        simulate(build_run(load_scenario("IV", over, 1.0), "gsta", gains), None)
    per_step: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(pairs):
        for label, over in runs.items():
            result = simulate(build_run(load_scenario("IV", over, duration), "gsta", gains),
                              None)
            per_step[label].append(result.wall_s / result.steps * 1e6)
    pair = sorted(k / b for k, b in zip(per_step["kalman"], per_step["sensors"], strict=True))
    print(f"state estimation, IV, GSTA, {duration:g} s runs, {pairs} alternating sets, no bag: "
          f"sensors {statistics.median(per_step['sensors']):.1f} us/step, kalman "
          f"{statistics.median(per_step['kalman']):.1f} us/step; kalman / sensors "
          f"{statistics.median(pair):.3f} ({pair[0]:.3f}-{pair[-1]:.3f})   (target <= 1.25)")


if __name__ == "__main__":
    main()
