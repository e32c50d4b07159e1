"""Running a campaign on Dask distributed: a task per run, results as they come.

By default :func:`execute` starts a ``LocalCluster`` of single-threaded worker processes
(one per core) on the loopback interface and stops it at the end; with ``scheduler`` it
connects to an existing cluster (whose workers have the suite installed) and leaves it
running. Each worker warms the numba cache once (:class:`WarmUp`, a worker plugin: also on
a worker the nanny restarted). Each run is :func:`~eely_bringup.campaign.run_task`, which
renames its finished directory into ``DIR/runs/<id>`` with its ``row.json``: that rename is
the run's commit, so

- a worker killed mid-run (SIGKILL) leaves only a ``.tmp-<pid>`` directory; the scheduler
  gives its task to another worker (``distributed.scheduler.allowed-failures`` times, then
  the run is a row with status ``error``), and the campaign completes with every row once;
- Ctrl-C cancels what runs and keeps what finished (:class:`CampaignInterrupted`);
- ``resume`` runs exactly the runs without a ``row.json``.

Every worker must run the client's suite: the same version, the same sources (a digest of
every file of the six packages) and the same law and task plugins, in the campaign's mode
(portable or native, :mod:`eely_bringup.portable`; :func:`suite_identity`). A worker that
differs is refused, named with what differs: it warms nothing up and no run is given to
it. A portable campaign's local workers are spawned with the pins of portable mode.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from distributed import WorkerPlugin

from eely_bringup.campaign import (
    Campaign,
    CampaignError,
    CampaignRun,
    describe,
    expand,
    row_of,
    run_task,
    validate_runs,
    write_campaign,
)
from eely_bringup.portable import kernel_settings, mode_environment, portable_active
from eely_model.scenario import ALLOCATION_METHODS

WARM_STEPS = 3
SUITE_PACKAGES = ("eely_model", "eely_msgs_py", "eely_reference", "eely_osf_controller",
                  "eely_sim_node", "eely_bringup")
"""The suite's import packages, whose files make its sources digest."""
WORKER_WAIT_S = 60.0
"""Wall seconds a campaign waits for a first worker on a cluster that has none."""
SOURCES_DIGEST_CHARS = 16
"""Hex characters of the sources digest shown and compared."""


def suite_identity(portable: bool | None = None) -> dict[str, str]:
    """What this process runs: the suite's version, its sources, its plugins, its mode.

    ``version``: the installed distribution's; ``sources``: a digest of every file of the
    six packages as this process imports them (``__pycache__`` left out); ``plugins``: each
    law and task plugin's name, distribution and version; ``portable``: ``on`` if the
    process runs in portable mode (``portable`` given: that mode instead, what a client
    expects); ``kernels``: the environment's settings that choose the libraries' kernels
    (:func:`~eely_bringup.portable.kernel_settings`). Two processes with the same identity
    compute the same runs from the same inputs (in portable mode on any x86-64 machine,
    else on the same kind of CPU).
    """
    from importlib import metadata

    from eely_osf_controller import plugins

    digest = hashlib.sha256()
    for name in SUITE_PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            raise CampaignError(name, "the suite's package is not importable here")
        root = Path(next(iter(spec.submodule_search_locations)))
        for f in sorted(root.rglob("*")):
            if f.is_file() and "__pycache__" not in f.parts:
                digest.update(f"{name}/{f.relative_to(root).as_posix()}\0".encode())
                digest.update(f.read_bytes())
    try:
        version = metadata.version("eely-osf")
    except metadata.PackageNotFoundError:
        version = "not installed"
    found = [*plugins.laws().values(), *plugins.tasks().values()]
    mode = portable_active() if portable is None else portable
    return {"version": version, "sources": digest.hexdigest()[:SOURCES_DIGEST_CHARS],
            "plugins": ", ".join(sorted(f"{p.group.rpartition('.')[2]} {p.name}: "
                                        f"{p.distribution} {p.version}" for p in found)),
            "portable": "on" if mode else "off", "kernels": kernel_settings(mode)}


def identity_differences(mine: dict[str, str], theirs: dict[str, str]) -> str:
    """What differs between two :func:`suite_identity` (``''``: nothing)."""
    return "; ".join(f"{key} {theirs.get(key, '?')!r} (this client: {mine[key]!r})"
                     for key in mine if theirs.get(key) != mine[key])


class CampaignInterrupted(Exception):  # noqa: N818 - it is what happened, not a fault
    """Ctrl-C during a campaign: ``done`` of ``total`` runs are kept in the directory."""

    def __init__(self, done: int, total: int, kept: int = 0, wall_s: float = 0.0,
                 workers: int = 0) -> None:
        self.done = done
        self.total = total
        self.kept = kept                    # finished before this session
        self.wall_s = wall_s
        self.workers = workers
        super().__init__(f"interrupted: {done} of {total} runs are kept")


def warm_up(methods: Collection[str] = ALLOCATION_METHODS) -> float:
    """Load (or compile) the kernels of a run once in this process; returns seconds.

    A few steps of scenario IV for every built-in law with each allocation method of
    ``methods`` (the others' kernels stay unloaded: the constrained allocation's hold
    about 30 MiB of a worker).
    """
    from eely_bringup.runner import sim_objects, simulate
    from eely_model.jit import check_kernel_cache

    t0 = time.perf_counter()
    check_kernel_cache()
    for law in ("pid", "sta", "gsta"):
        for method in sorted(methods):
            objs = sim_objects("IV", law, {"allocation.method": method})
            simulate(objs, None, steps=WARM_STEPS)
    return time.perf_counter() - t0


class WarmUp(WorkerPlugin):
    """Worker plugin: the worker's numba kernels loaded before its first run.

    Only on a worker that runs the client's suite (``identity``): another one is left as
    it is (the client refuses it).
    """

    name = "eely-warm-up"

    def __init__(self, identity: dict[str, str] | None = None,
                 methods: Collection[str] = ALLOCATION_METHODS) -> None:
        self.identity = identity
        self.methods = tuple(sorted(methods))
        """The allocation methods whose kernels are loaded (the campaign's runs' own)."""

    def setup(self, worker: Any) -> None:
        """Run when the plugin reaches a worker (also one the nanny restarted)."""
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        if self.identity is not None and identity_differences(self.identity,
                                                              suite_identity()):
            return
        worker.eely_warm_up_s = warm_up(self.methods)


def accepted_workers(client: Any, say: Callable[[str], None], mine: dict[str, str]
                     ) -> tuple[list[str], bool]:
    """``(addresses, refused)``: the workers running the suite ``mine``; any refused.

    ``mine``: the client's :func:`suite_identity` in the campaign's mode. Every other worker
    is named with what differs; none accepted raises CampaignError (nothing ran).
    """
    if not client.scheduler_info().get("workers"):
        say(f"waiting up to {WORKER_WAIT_S:g} s for a worker to join the cluster")
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except TimeoutError:
            raise CampaignError("--scheduler", f"no worker joined the cluster within "
                                f"{WORKER_WAIT_S:g} s") from None
    theirs = client.run(suite_identity)
    names = {a: w.get("name", a) for a, w in client.scheduler_info()["workers"].items()}
    accepted, refused = [], []
    for address, identity in sorted(theirs.items()):
        why = identity_differences(mine, identity)
        if why:
            refused.append(f"{address} ({names.get(address, address)}): {why}")
        else:
            accepted.append(address)
    for line in refused:
        say(f"refusing worker {line}")
    if not accepted:
        raise CampaignError("--scheduler", (
            "no worker of the cluster runs this client's suite (install the same version, "
            "sources and plugins on the workers): " + "; ".join(refused))
            if refused else "the cluster has no worker left")
    return accepted, bool(refused)


@dataclass
class Progress:
    """Runs done, failed, running and the ETA: a live line on a terminal, lines otherwise.

    Off a terminal a line is written when another 10 % is done or 30 s have passed, so a
    long campaign never waits silently.
    """

    total: int
    kept: int = 0                   # runs finished before this session (resume)
    stream: IO[str] = field(default_factory=lambda: sys.stderr)
    start: float = field(default_factory=time.monotonic)
    _last_line: float = 0.0
    _last_frac: float = -1.0

    def __call__(self, done: int, failed: int, running: int, final: bool = False) -> None:
        """Show ``done`` runs of this session, ``failed`` of them, ``running`` now."""
        now = time.monotonic()
        all_done = self.kept + done
        elapsed = now - self.start
        remaining = self.total - all_done
        if done and remaining:
            eta = f"ETA {_duration(elapsed / done * remaining)}"
        else:
            eta = "ETA --" if remaining else f"took {_duration(elapsed)}"
        text = (f"campaign: {all_done}/{self.total} done, {failed} failed, {running} running, "
                f"{eta}")
        tty = getattr(self.stream, "isatty", lambda: False)()
        if tty:
            self.stream.write("\r" + text.ljust(78) + ("\n" if final else ""))
        else:
            frac = all_done / self.total if self.total else 1.0
            if not (final or frac >= self._last_frac + 0.1 or now - self._last_line >= 30.0):
                return
            self._last_frac, self._last_line = frac, now
            self.stream.write(text + "\n")
        self.stream.flush()


def _duration(s: float) -> str:
    s = int(round(s))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


@dataclass
class Outcome:
    """What :func:`execute` did."""

    rows: list[dict[str, Any]]
    ran: list[str]                          # ids run in this session
    kept: int                               # rows found from before
    wall_s: float
    workers: int
    dashboard: str
    startup_s: float = 0.0                  # cluster start (or connection) and warm-up
    runs_wall_s: float = 0.0                # first submission to last result


def read_rows(runs_dir: Path, runs: Sequence[CampaignRun]) -> dict[str, dict[str, Any]]:
    """The rows of the finished runs (each ``RUNS/<id>/row.json``), by id."""
    out: dict[str, dict[str, Any]] = {}
    for run in runs:
        f = runs_dir / run.id / "row.json"
        if f.exists():
            try:
                out[run.id] = json.loads(f.read_text())
            except json.JSONDecodeError:    # a row cut short: the run is missing
                continue
    return out


def prepare_directory(camp: Campaign, out: Path, resume: bool) -> None:
    """Check ``out`` against ``resume`` and record the campaign in it.

    Raises
    ------
    CampaignError
        ``out`` holds a campaign and ``resume`` is off, holds another campaign, or holds
        none and ``resume`` is on.
    """
    stored = out / "campaign.json"
    if stored.exists():
        if not resume:
            raise CampaignError("--out", f"{out} already holds a campaign: add --resume to run "
                                "what is missing, or choose another directory")
        old = {"portable": False, **json.loads(stored.read_text())}   # from before the key
        new = describe(camp)
        if old != new:
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise CampaignError("--resume", f"{out} holds a different campaign (differs in "
                                f"{', '.join(diff)}); resume with the same file and --set "
                                "values, or choose another directory")
    elif resume:
        raise CampaignError("--resume", f"{out} holds no campaign to resume "
                            f"(no {stored.name})")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    stored.write_text(json.dumps(describe(camp), indent=1) + "\n")
    write_campaign(camp, out / "campaign.yaml")
    for tmp in (out / "runs").glob("*.tmp-*"):     # a killed worker's or session's leftovers
        shutil.rmtree(tmp, ignore_errors=True)


def _error_row(camp: Campaign, run: CampaignRun, reason: str, runs_dir: Path
               ) -> dict[str, Any]:
    row = row_of(run, camp.id, None, "error", reason, camp.criteria, {})
    d = runs_dir / run.id
    d.mkdir(parents=True, exist_ok=True)
    (d / "command.txt").write_text(run.command() + "\n")
    tmp = d / "row.json.tmp"
    tmp.write_text(json.dumps(row) + "\n")
    os.replace(tmp, d / "row.json")
    return row


def _connect(scheduler: str | None, workers: int | None,
             say: Callable[[str], None], portable: bool = False) -> tuple[Any, Any]:
    """``(client, cluster)``: a client of ``scheduler``, or of a new local cluster.

    The local cluster (then returned too, to be closed) has ``workers`` processes (default:
    one per core), spawned with the pins of portable mode if ``portable`` (also a worker
    the nanny restarts).
    """
    from distributed import Client, LocalCluster

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if scheduler:
        say(f"connecting to the Dask scheduler at {scheduler}")
        return Client(scheduler, timeout="20s"), None
    n = workers or os.cpu_count() or 1
    say(f"starting a local Dask cluster: {n} worker process(es), one thread each")
    if portable:
        say("portable mode: the workers pin the libraries' kernel paths")
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:8787")
    return Client(cluster), cluster


def _run_pending(client: Any, camp: Campaign, pending: list[CampaignRun], runs_dir: Path,
                 done: dict[str, dict[str, Any]], ran: list[str], prog: Progress,
                 n_workers: int, only: list[str] | None = None) -> None:
    """Submit the pending runs; collect their rows into ``done`` (ids: ``ran``).

    ``only``: the workers the runs are restricted to (a cluster with refused workers; a
    worker that joins later, or that its nanny restarts at a new address, gets none);
    None: any worker, also one the nanny restarts. A run whose task failed (a killed
    worker, ...) gets an error row. On Ctrl-C the futures are cancelled and the interrupt
    goes on.
    """
    from distributed import wait
    from distributed.core import CommClosedError

    by_key: dict[str, CampaignRun] = {}
    futures = []
    token = f"{os.getpid()}-{time.time_ns()}"
    for run in pending:
        key = f"eely-{camp.id}-{run.id}-{token}"
        by_key[key] = run
        futures.append(client.submit(run_task, run, camp.id, str(runs_dir.resolve()),
                                     camp.record, camp.criteria, key=key, pure=False,
                                     priority=-run.index, workers=only,
                                     allow_other_workers=False))
    left = set(futures)
    failed = 0
    try:
        while left:
            try:
                res = wait(list(left), timeout=1.0, return_when="FIRST_COMPLETED")
                finished, left = set(res.done), set(res.not_done)
            except TimeoutError:
                finished = set()
            for f in finished:
                run = by_key[str(f.key)]
                if f.status == "finished":
                    row = f.result()
                else:                       # KilledWorker (the run killed its workers), ...
                    exc = f.exception()
                    row = _error_row(camp, run, f"{type(exc).__name__}: {exc}", runs_dir)
                done[run.id] = row
                ran.append(run.id)
                failed += row["status"] != "completed"
            try:
                running = sum(len(v) for v in client.processing().values())
            except (OSError, CommClosedError):
                running = 0
            prog(len(ran), failed, min(running, len(left), n_workers or 1), final=not left)
    except KeyboardInterrupt:
        client.cancel(futures)
        raise


def execute(camp: Campaign, out: str | Path, workers: int | None = None,
            scheduler: str | None = None, resume: bool = False,
            log: Callable[[str], None] | None = None,
            progress: Progress | None = None) -> Outcome:
    """Run the campaign's missing runs on Dask and return every row, in campaign order.

    ``log`` gets the lines a user should see (the dashboard address, what is resumed).

    Raises
    ------
    CampaignError
        the campaign, a run's scenario or the directory is invalid (nothing ran).
    CampaignInterrupted
        on Ctrl-C, after the cluster is stopped; the finished runs are kept.
    """
    say = log or (lambda _text: None)
    out = Path(out)
    runs = expand(camp)
    methods = validate_runs(runs)
    prepare_directory(camp, out, resume)
    runs_dir = out / "runs"
    done = read_rows(runs_dir, runs)
    pending = [r for r in runs if r.id not in done]
    if resume:
        say(f"resume: {len(done)} of {len(runs)} runs are done; running the {len(pending)} "
            "missing")
    t0 = time.monotonic()
    ran: list[str] = []
    startup = runs_wall = 0.0
    n_workers = 0
    dashboard = ""
    if pending:
        with mode_environment(camp.portable):
            client, cluster = _connect(scheduler, workers, say, camp.portable)
            try:
                dashboard = client.dashboard_link or ""
                say(f"Dask dashboard: {dashboard}")
                mine = suite_identity(camp.portable)
                accepted, refused = accepted_workers(client, say, mine)
                say("warming the numba cache on each worker")
                client.register_plugin(WarmUp(mine, methods))
                n_workers = len(accepted)
                prog = progress or Progress(len(runs), kept=len(done))
                prog.kept = len(done)
                t_runs = time.monotonic()
                startup = t_runs - t0
                try:
                    _run_pending(client, camp, pending, runs_dir, done, ran, prog, n_workers,
                                 accepted if refused else None)
                except KeyboardInterrupt:
                    raise CampaignInterrupted(len(done), len(runs), len(runs) - len(pending),
                                              time.monotonic() - t0, n_workers) from None
                runs_wall = time.monotonic() - t_runs
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    for tmp in runs_dir.glob("*.tmp-*"):     # a killed worker's run, finished elsewhere
        if tmp.name.rpartition(".tmp-")[0] in done:
            shutil.rmtree(tmp, ignore_errors=True)
    rows = [done[r.id] for r in runs if r.id in done]
    return Outcome(rows, ran, len(runs) - len(pending), time.monotonic() - t0, n_workers,
                   dashboard, startup, runs_wall)
