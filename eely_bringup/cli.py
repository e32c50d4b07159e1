"""The ``eely`` command line.

- ``eely model [--params FILE]``: the vehicle model's calibration figures (SPEC 1).
- ``eely scenarios``: the shipped scenarios.
- ``eely sim SCENARIO --controller LAW --out DIR``: an in-process run that writes the run
  directory of SPEC 10 (``--duration S``, ``--gains FILE``, ``--set KEY=VALUE``,
  ``--record-every N``, ``--no-plots``); LAW is any installed law.
- ``eely laws [--gains]``, ``eely tasks``: the installed control laws and task kinds (the
  suite's own and the plugins', SPEC 14), with the distribution providing each.
- ``eely report DIR [DIR ...] [--out FILE] [--no-plots]``: metrics, tables and plots again
  from the bags; several runs side by side.
- ``eely campaign ID|FILE --out DIR [--workers N | --scheduler ADDRESS] [--resume]
  [--set KEY=VALUE]``: a robustness campaign on Dask (``eely campaigns`` lists the shipped
  ones).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from datetime import UTC
from pathlib import Path
from typing import Any

import numpy as np

from eely_bringup.overrides import parse_overrides
from eely_model import EelyModelError, load_model
from eely_model.jit import check_kernel_cache
from eely_model.scenario import scenario_data, shipped_scenario_ids
from eely_msgs_py.errors import ContractError

U_SHAPE = np.array([np.pi / 6, 0, np.pi / 6, 0, np.pi / 6, 0, np.pi / 6, 0])


def _model_report(params: str | None) -> str:
    model = load_model(params)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    n_q = model.n_joints
    lines = [f"model: {model.params.source}",
             f"links {model.n_links}, joints {n_q}, thrusters {model.n_thrusters}, "
             f"state {model.n_state}, inputs {model.n_inputs}"]
    straight = np.zeros(n_q)
    head, _ = model.head_pose(np.zeros(3), identity, straight)
    b_i = model.actuation_matrix(straight)
    lines.append(f"I-shape: head at {np.array2string(head, precision=4)} m from the base, "
                 f"sigma = {model.actuation_index(straight):.4f}, "
                 f"rank B = {np.linalg.matrix_rank(b_i)}")
    if n_q == U_SHAPE.size:
        t_b, p_b = model.base_pose_from_head(U_SHAPE, np.zeros(3), identity)
        yaw = 2.0 * np.arctan2(p_b[3], p_b[0])
        b_u = model.actuation_matrix(U_SHAPE)
        lines.append(f"U-shape (head at origin): base at {np.array2string(t_b, precision=4)} m, "
                     f"yaw {yaw:.4f} rad ({np.degrees(yaw):.1f} deg), "
                     f"sigma = {model.actuation_index(U_SHAPE):.4f}, "
                     f"rank B = {np.linalg.matrix_rank(b_u)}")
    return "\n".join(lines)


class _Progress:
    """A one-line progress bar on a terminal (stderr); silent otherwise."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.enabled = sys.stderr.isatty()

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        frac = done / total
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f} %")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _run_dir(given: str | None, scenario_id: str, law: str) -> Path:
    """``--out``, or ``runs/<scenario>-<law>-<UTC time>/`` (said on stderr) without it."""
    from datetime import datetime

    if given:
        return Path(given)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    out = Path("runs") / f"{scenario_id}-{law}-{stamp}"
    sys.stderr.write(f"eely: writing the run to {out}\n")
    return out


def _sim(args: argparse.Namespace) -> int:
    from eely_bringup.errors import RunError
    from eely_bringup.runner import real_time_factor, run_to_directory, sim_objects

    over = parse_overrides(args.set or [])
    if args.duration is not None:
        over["duration"] = args.duration
    if args.record_every is not None:
        over["record_every"] = args.record_every
    objs = sim_objects(args.scenario, args.controller, over, args.gains)
    scenario = objs.scenario
    out = _run_dir(args.out, scenario.id, args.controller)
    if (out / "bag").exists():
        sys.stderr.write(f"eely: error: {out / 'bag'} already exists (runs never overwrite)\n")
        return 2
    try:
        result = run_to_directory(objs, out,
                                  progress=_Progress(f"{scenario.id}/{args.controller}"),
                                  plots=args.plots)
    except RunError as exc:
        sys.stderr.write(f"eely: {exc}\n")
        return 3
    sys.stdout.write(f"{scenario.id} / {args.controller}: {result.steps} steps, "
                     f"wall {result.wall_s:.1f} s (real-time factor "
                     f"{real_time_factor(result, objs.plant.h):.1f}); wrote {out}\n")
    sys.stdout.write((out / "report.md").read_text())
    return 0


def _launch(args: argparse.Namespace) -> int:
    from eely_bringup.analysis import realtime_line
    from eely_bringup.errors import RunError
    from eely_bringup.launcher import LaunchOptions, launch

    over = parse_overrides(args.set or [])
    if args.duration is not None:
        over["duration"] = args.duration
    try:
        sid = str(scenario_data(args.scenario)[0].get("id", Path(args.scenario).stem))
    except ValueError as exc:
        sys.stderr.write(f"eely: error: {exc}\n")
        return 2
    out = _run_dir(args.out, sid, args.controller)
    opts = LaunchOptions(args.scenario, args.controller, out, over,
                         args.gains or "", args.domain_id, args.composed,
                         args.command_timeout, args.timeout_policy,
                         rt_priority=args.rt_priority, max_record_lag=args.max_record_lag,
                         foreign_publishers=args.foreign_publishers, plots=args.plots,
                         namespace=args.namespace, realtime=args.realtime)
    try:
        metrics = launch(opts)
    except RunError as exc:
        sys.stderr.write(f"eely: {exc}\n")
        return 3
    sys.stdout.write(f"{metrics['scenario']} / {metrics['controller']} through the node graph"
                     f" ({'composed' if args.composed else 'separate processes'}): "
                     f"{metrics['steps']} steps, wall {metrics['wall_s']:.1f} s, "
                     f"{metrics['command_timeouts']} "
                     f"{'steps held' if args.realtime else 'command timeouts'}; wrote {out}\n")
    timing = metrics.get("realtime")
    if timing:
        sys.stdout.write(realtime_line(timing) + "\n")
    sys.stdout.write((out / "report.md").read_text())
    return 0


def _plugins(group: str, gains: bool) -> int:
    """``eely laws`` / ``eely tasks``: name, distribution and version, one line each."""
    from eely_osf_controller import plugins

    found = plugins.laws() if group == "laws" else plugins.tasks()
    loaded = [p for p in found.values() if p.obj is not None]
    width = max([len(p.name) for p in found.values()] + [4])
    for p in loaded:
        sys.stdout.write(f"{p.name:<{width}}  {p.distribution} {p.version}  "
                         f"{p.description}\n")
    for p in found.values():
        if p.obj is None:
            sys.stdout.write(f"{p.name:<{width}}  {p.distribution} {p.version}  failed to "
                             f"load ({p.value}): {p.error}\n")
    if gains and group == "laws":
        import yaml

        from eely_osf_controller.gains import default_gains_data

        sys.stdout.write("\n# the default gains (a gains file's form; --gains FILE overrides "
                         "them entry by entry)\n")
        sys.stdout.write(yaml.safe_dump(default_gains_data(), sort_keys=False))
    if not loaded:
        sys.stderr.write(f"eely: error: no {group[:-1]} is installed (is the eely-osf "
                         "distribution installed? pip install .)\n")
        return 2
    return 0


def _replay(args: argparse.Namespace) -> int:
    from eely_bringup.replayer import replay

    n = replay(args.dir, args.rate, args.topics, args.wait_for_subscribers,
               wait_for_nodes=args.wait_for_nodes)
    sys.stdout.write(f"published {n} messages\n")
    return 0


def _bag(args: argparse.Namespace) -> int:
    from eely_msgs_py.bag import recover

    rec = recover(args.dir)
    total = sum(rec.counts.values())
    sys.stdout.write(f"recovered {total} messages up to t = {rec.last_ns / 1e9:.3f} s "
                     f"(broken file kept in {rec.broken})\n")
    for topic, n in rec.counts.items():
        sys.stdout.write(f"  {topic}: {n}\n")
    return 0


def _report(args: argparse.Namespace) -> int:
    from eely_bringup.analysis import compare_runs

    text = compare_runs(args.dirs, plots=args.plots)
    if args.out:
        Path(args.out).write_text(text)
    sys.stdout.write(text)
    return 0


def _urdf(args: argparse.Namespace) -> int:
    from eely_model.parameters import load_parameters
    from eely_model.urdf import urdf_xml

    sys.stdout.write(urdf_xml(load_parameters(args.params)))
    return 0


def _viz(args: argparse.Namespace) -> int:
    from eely_bringup.viz import write_viz

    res = write_viz(args.dir, args.out, path_every=args.path_every)
    sys.stdout.write(f"wrote {res.path}: {res.steps} steps; "
                     + ", ".join(f"{t} {n}" for t, n in res.counts.items()) + "\n"
                     "open it in Foxglove (File > Open local file) with the layout "
                     f"{_layout_path()}\n")
    return 0


def _layout_path() -> str:
    from importlib import resources

    return str(resources.files("eely_bringup") / "config" / "foxglove_layout.json")


def _campaign(args: argparse.Namespace) -> int:
    import json
    import os
    import platform
    import shlex

    from eely_bringup.campaign import load_campaign
    from eely_bringup.campaign_exec import CampaignInterrupted, execute
    from eely_bringup.campaign_report import report_markdown, results_frame, write_results

    over = parse_overrides(args.set or [])
    if args.portable:                       # eely --portable campaign: a portable campaign
        over["portable"] = True
    camp = load_campaign(args.campaign, over)
    out = Path(args.out)

    def say(text: str) -> None:
        sys.stderr.write(f"eely campaign: {text}\n")
        sys.stderr.flush()

    say(f"{camp.id}: {camp.n_runs} runs ({len(camp.scenarios)} scenario(s) x "
        f"{len(camp.variants)} variant(s) x {camp.grid_points} grid point(s) x "
        f"{camp.draws} draws x {len(camp.controllers)} controllers) into {out}")
    interrupted = None
    try:
        outcome = execute(camp, out, args.workers, args.scheduler, args.resume, log=say)
        rows, ran, wall, workers = outcome.rows, len(outcome.ran), outcome.wall_s, \
            outcome.workers
    except CampaignInterrupted as exc:
        from eely_bringup.campaign import expand
        from eely_bringup.campaign_exec import read_rows

        interrupted = exc
        runs = expand(camp)
        got = read_rows(out / "runs", runs)
        rows = [got[r.id] for r in runs if r.id in got]
        ran, wall, workers = len(rows) - exc.kept, exc.wall_s, exc.workers  # on disk now
    timing_file = out / "timing.json"
    timing = json.loads(timing_file.read_text()) if timing_file.exists() else {"sessions": []}
    if ran:
        timing["sessions"].append({"runs": ran, "wall_s": round(wall, 3), "workers": workers})
    sessions = timing["sessions"]
    total_wall = sum(x["wall_s"] for x in sessions)
    import llvmlite.binding as llvm

    timing.update({"machine": f"{platform.machine()} ({llvm.get_host_cpu_name()}), "
                              f"{os.cpu_count()} cores, Python {platform.python_version()}",
                   "workers": max((x["workers"] for x in sessions), default=0),
                   "wall_s": round(total_wall, 3),
                   "runs_per_hour": (sum(x["runs"] for x in sessions) / total_wall * 3600
                                     if total_wall > 0 else 0.0)})
    timing_file.write_text(json.dumps(timing, indent=1) + "\n")
    frame = results_frame(rows)
    if not frame.empty:
        write_results(frame, out)
    (out / "report.md").write_text(report_markdown(frame, camp, out, timing))
    if interrupted is not None:
        words = ["eely", "campaign", args.campaign, "--out", str(out), "--resume"]
        for item in args.set or []:
            words += ["--set", item]
        if args.scheduler:
            words += ["--scheduler", args.scheduler]
        elif args.workers:
            words += ["--workers", str(args.workers)]
        say(f"interrupted: {len(rows)} of {interrupted.total} runs are kept in "
            f"{out / 'runs'} (results and report so far written); resume with:\n  "
            + " ".join(shlex.quote(w) for w in words))
        return 130
    failed = int((frame["status"] != "completed").sum()) if not frame.empty else 0
    passed = int(frame["pass"].sum()) if not frame.empty else 0
    sys.stdout.write(f"campaign {camp.id}: {len(frame)} runs ({ran} run now, "
                     f"{len(frame) - ran} kept), {passed} passed, {failed} did not complete; "
                     f"wrote {out / 'results.parquet'}, {out / 'results.csv'}, "
                     f"{out / 'report.md'}\n")
    return 0


def _campaigns() -> int:
    from eely_bringup.campaign import list_campaigns, load_campaign

    for cid, title, path in list_campaigns():
        camp = load_campaign(path)
        sys.stdout.write(f"{cid:16s} {title:48s} {camp.n_runs:5d} runs  [{path}]\n")
    return 0


def _scenarios() -> int:
    from eely_model.scenario import list_scenarios, load_scenario

    for sid, title, path in list_scenarios():
        sc = load_scenario(path)
        tasks = " > ".join(t.kind + (" (set-based)" if t.set_based else "") for t in sc.tasks)
        sys.stdout.write(f"{sid:5s} {title:32s} {sc.duration:6.0f} s  {tasks}  [{path}]\n")
    return 0


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = 0
    if not 1 <= v <= 1024:
        raise argparse.ArgumentTypeError(f"must be an integer in [1, 1024], got {text!r}")
    return v


def _plots_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-plots", dest="plots", action="store_false",
                        help="metrics and tables only: no figures or animation (`eely "
                             "report DIR` draws them later)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``eely``."""
    parser = argparse.ArgumentParser(prog="eely", description="Eely OSF suite")
    parser.add_argument("--portable", action="store_true",
                        help="the same bits on any x86-64 machine: pin the libraries' kernel "
                             "paths to a baseline (eely_bringup.portable; the command starts "
                             "itself again with them)")
    sub = parser.add_subparsers(dest="command", required=True)
    p_model = sub.add_parser("model", help="print the vehicle model's calibration figures")
    p_model.add_argument("--params", default=None, help="parameter file (default: shipped)")
    sub.add_parser("scenarios", help="list the shipped scenarios")
    p_laws = sub.add_parser("laws", help="list the installed control laws (plugins included)")
    p_laws.add_argument("--gains", action="store_true",
                        help="also print each law's default gains, as a gains file")
    sub.add_parser("tasks", help="list the installed task kinds (plugins included)")
    p_sim = sub.add_parser("sim", help="run a scenario in-process and write a run directory")
    p_sim.add_argument("scenario", help=f"scenario id ({', '.join(shipped_scenario_ids())}) "
                       "or a YAML file")
    p_sim.add_argument("--controller", required=True, metavar="LAW",
                       help="an installed control law: the study's pid, sta, gsta, their "
                            "pid_aw, sta_aw, gsta_aw, or a plugin's (eely laws)")
    p_sim.add_argument("--out", default=None, help="run directory to write (default: "
                       "runs/<scenario>-<law>-<UTC time>/)")
    p_sim.add_argument("--duration", type=float, default=None, help="shorten the run [s]")
    p_sim.add_argument("--gains", default=None, help="gains YAML merged over the defaults")
    p_sim.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override a scenario key (dotted, e.g. current=[0.1,0,0]) or a "
                            "gain (gains.gsta.head.k1=8); repeatable")
    p_sim.add_argument("--record-every", type=int, default=None,
                       help="record every N-th step (default 1)")
    _plots_option(p_sim)
    _add_launch(sub)
    _add_tools(sub)
    return parser


def _add_launch(sub: Any) -> None:
    """The ``launch`` subcommand's arguments."""
    p_launch = sub.add_parser("launch", help="run a scenario through the ROS 2 node graph")
    p_launch.add_argument("scenario", help=f"scenario id "
                          f"({', '.join(shipped_scenario_ids())}) or a YAML file")
    p_launch.add_argument("--controller", required=True, metavar="LAW",
                          help="an installed control law (eely laws)")
    p_launch.add_argument("--out", default=None, help="run directory to write (default: "
                          "runs/<scenario>-<law>-<UTC time>/)")
    p_launch.add_argument("--duration", type=float, default=None, help="shorten the run [s]")
    p_launch.add_argument("--gains", default=None, help="gains YAML merged over the defaults")
    p_launch.add_argument("--set", action="append", metavar="KEY=VALUE",
                          help="override a scenario key or a gain (as for sim)")
    p_launch.add_argument("--domain-id", type=int, default=None,
                          help="ROS_DOMAIN_ID of the run (default: a fresh one)")
    p_launch.add_argument("--namespace", default="", metavar="NS",
                          help="ROS namespace of the run's nodes and topics (/NS/eely/...), "
                               "so that runs or vehicles share one domain (default: none)")
    p_launch.add_argument("--realtime", action="store_true",
                          help="the simulator as the vehicle's driver: steps on the wall clock "
                               "at the scenario's rate, the other nodes on wall time; records "
                               "each step's latency")
    p_launch.add_argument("--composed", action="store_true",
                          help="all nodes in one process (still separate rclpy nodes)")
    p_launch.add_argument("--command-timeout", type=float, default=2.0,
                          help="wall seconds the simulator waits for a command [s]")
    p_launch.add_argument("--rt-priority", type=int, default=10, metavar="N",
                          help="SCHED_FIFO priority of the loop nodes where permitted (0: "
                               "normal scheduling; default 10)")
    p_launch.add_argument("--max-record-lag", type=float, default=1.0, metavar="S",
                          help="simulated seconds the run may get ahead of the recorder "
                               "before the simulator waits for it (default 1)")
    p_launch.add_argument("--timeout-policy", choices=("hold", "zero"), default="hold",
                          help="what the simulator applies when a command is late")
    p_launch.add_argument("--foreign-publishers", choices=("warn", "stop"), default="warn",
                          help="a publisher on a control topic that is not the run's own: "
                               "log and count it (warn), or stop the run (stop)")
    _plots_option(p_launch)


def _add_tools(sub: Any) -> None:
    """The subcommands around runs: replay, bag, urdf, viz, campaign(s), report."""
    p_play = sub.add_parser("replay", help="publish a recorded bag again")
    p_play.add_argument("dir", help="run or bag directory")
    p_play.add_argument("--rate", type=float, default=1.0, help="speed factor")
    p_play.add_argument("--topics", nargs="+", default=None, help="topics to publish")
    p_play.add_argument("--wait-for-subscribers", type=int, default=0,
                        help="wait until each topic has this many subscribers")
    p_play.add_argument("--wait-for-nodes", nargs="+", default=(), metavar="NODE",
                        help="wait until these nodes have announced themselves on "
                             "/eely/ready (their inputs are matched)")
    p_bag = sub.add_parser("bag", help="bag tools")
    bag_sub = p_bag.add_subparsers(dest="bag_command", required=True)
    p_rec = bag_sub.add_parser("recover", help="rebuild a readable bag after a killed recorder")
    p_rec.add_argument("dir", help="run or bag directory")
    p_urdf = sub.add_parser("urdf", help="print the URDF generated from the parameter file")
    p_urdf.add_argument("--params", default=None, help="parameter file (default: shipped)")
    p_viz = sub.add_parser("viz", help="write RUN/viz.mcap (tf, robot description, markers) "
                                       "from a run's bag, for Foxglove or RViz")
    p_viz.add_argument("dir", help="run or bag directory")
    p_viz.add_argument("--out", default=None, help="MCAP file to write (default RUN/viz.mcap)")
    p_viz.add_argument("--path-every", type=int, default=50, metavar="N",
                       help="add a point to the head's path every N steps (default 50)")
    p_camp = sub.add_parser("campaign", help="run a robustness campaign on Dask and write "
                                             "results.parquet, results.csv and report.md")
    p_camp.add_argument("campaign", help="shipped campaign id (eely campaigns) or a YAML file")
    p_camp.add_argument("--out", required=True, help="campaign directory to write")
    where = p_camp.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                       help="worker processes of the local cluster (default: one per core)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on an existing Dask cluster (tcp://host:8786)")
    p_camp.add_argument("--resume", action="store_true",
                        help="run only the runs missing from --out")
    p_camp.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a campaign key (draws=4, seed=7) or, for any other "
                             "key, every run's scenario or gains (duration=10); repeatable")
    sub.add_parser("campaigns", help="list the shipped campaign files")
    p_rep = sub.add_parser("report", help="metrics, tables and plots again from run bags")
    p_rep.add_argument("dirs", nargs="+", help="run directories")
    p_rep.add_argument("--out", default=None, help="also write the comparison to this file")
    _plots_option(p_rep)


def _become_portable(argv: list[str]) -> None:
    """Start this command again with the pins of portable mode, unless they are in effect.

    The pins are read as numpy, scipy and glibc load, so this process, which has loaded
    them, cannot become portable itself.
    """
    import os

    from eely_bringup.portable import portable_active, portable_environment

    if portable_active():
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, "-m", "eely_bringup.cli", *argv],
              portable_environment())


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``eely`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.portable:
        _become_portable(sys.argv[1:] if argv is None else list(argv))
    if check_kernel_cache() and args.command == "sim":   # no cache yet: the first step waits
        sys.stderr.write("eely: compiling the numerical kernels (the first run after an "
                         "install or a change of them: a few minutes of a core; later runs "
                         "load them in about a second)\n")
    try:
        if args.command == "model":
            sys.stdout.write(_model_report(args.params) + "\n")
            return 0
        if args.command == "scenarios":
            return _scenarios()
        if args.command in ("laws", "tasks"):
            return _plugins(args.command, getattr(args, "gains", False))
        if args.command == "sim":
            return _sim(args)
        if args.command == "report":
            return _report(args)
        if args.command == "launch":
            return _launch(args)
        if args.command == "replay":
            return _replay(args)
        if args.command == "bag":
            return _bag(args)
        if args.command == "urdf":
            return _urdf(args)
        if args.command == "viz":
            return _viz(args)
        if args.command == "campaign":
            return _campaign(args)
        if args.command == "campaigns":
            return _campaigns()
    except (EelyModelError, ContractError) as exc:
        sys.stderr.write(f"eely: error: {exc}\n")
        return 2
    except KeyboardInterrupt:            # a Ctrl-C a command does not take itself
        sys.stderr.write("eely: interrupted (Ctrl-C); what was written is kept (a run "
                         "without its report: eely report DIR)\n")
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
