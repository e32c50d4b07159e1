"""Campaigns end to end on real Dask clusters (LocalCluster, and an external scheduler).

Every campaign here is the shipped ``IV-robustness`` cut down with ``--set`` (2 s runs,
PID and GSTA): draw 1's PID run diverges at t = 1.81 s, so a diverged run is a row. Runs
that share (seed, draw, controller) are the same run in every campaign, which lets the
killed, the interrupted-and-resumed and the plain campaign be compared row for row.
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest

from eely_bringup.campaign_report import WALL_COLUMNS
from eely_bringup.cli import main
from tests.eely_bringup.graph_helpers import wait_until

SETS = ["--set", "duration=2.0", "--set", "controllers=[pid, gsta]"]
ENV = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def campaign_argv(out: Path, draws: int, *more: str) -> list[str]:
    return ["campaign", "IV-robustness", "--out", str(out), "--set", f"draws={draws}", *SETS,
            *more]


def _terminal_ctrl_c() -> None:
    """Ctrl-C as on a terminal: a test run in the background inherits SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(out: Path, draws: int) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "eely_bringup.cli",
                             *campaign_argv(out, draws, "--workers", "2")],
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_terminal_ctrl_c)


def table(out: Path) -> pd.DataFrame:
    frame = pd.read_parquet(out / "results.parquet")
    return frame.drop(columns=[c for c in WALL_COLUMNS if c in frame.columns])


def rows_done(out: Path) -> list[Path]:
    return sorted((out / "runs").glob("*/row.json"))


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The 4-run campaign on the default LocalCluster (2 workers), in this process."""
    out = tmp_path_factory.mktemp("campaign") / "small"
    assert main(campaign_argv(out, 2, "--workers", "2")) == 0
    return out


def test_small_campaign_writes_table_report_and_plots(small, capsys):
    frame = pd.read_parquet(small / "results.parquet")
    csv = pd.read_csv(small / "results.csv")
    assert len(frame) == len(csv) == 4 and frame["run"].is_unique
    assert list(frame["run"]) == ["IV-default-pid-d0000", "IV-default-gsta-d0000",
                                  "IV-default-pid-d0001", "IV-default-gsta-d0001"]
    for col in ("campaign", "draw", "seed", "param.world.current.speed.mean", "controller",
                "status", "reason", "pass", "ame.settled.position", "sigma.min",
                "world.drawn.thruster_gain.3", "world.drawn.drag.mean", "task_wall_s",
                "command"):
        assert col in frame.columns, col
    diverged = frame[frame["status"] == "diverged"]
    assert list(diverged["run"]) == ["IV-default-pid-d0001"]
    assert "joint rate beyond" in diverged["reason"].iloc[0] and not diverged["pass"].iloc[0]
    assert (frame.loc[frame["controller"] == "gsta", "status"] == "completed").all()
    # each draw is one world for both controllers
    assert frame.groupby("draw")["seed"].nunique().eq(1).all()
    assert frame["seed"].nunique() == 2
    report = (small / "report.md").read_text()
    for g, completed in (("pid", 1), ("gsta", 2)):
        k = int(frame.loc[frame["controller"] == g, "pass"].sum())
        assert f"| {g} | 2 | {completed} | {k} | {50.0 * k:.1f} % |" in report
    assert "## Sensitivity" in report and "## Worst runs" in report
    assert report.count("`eely sim IV --controller") >= 4
    for name in ("key_metrics.png", "pass_rate.png"):
        assert (small / "plots" / name).stat().st_size > 5000
    for run in frame["run"]:                  # metrics only: no bag, metrics and command kept
        assert (small / "runs" / run / "metrics.json").is_file()
        assert not (small / "runs" / run / "bag").exists()


def test_a_row_is_reproduced_by_its_command_bit_for_bit(small, tmp_path, capsys):
    run = "IV-default-gsta-d0001"
    frame = pd.read_parquet(small / "results.parquet").set_index("run")
    words = shlex.split(frame.loc[run, "command"])
    assert words[:2] == ["eely", "sim"]
    out = tmp_path / "again"
    words[words.index("--out") + 1] = str(out)
    status = main(words[1:])
    assert status == (0 if frame.loc[run, "status"] == "completed" else 3)
    again = json.loads((out / "metrics.json").read_text())
    first = json.loads((small / "runs" / run / "metrics.json").read_text())
    again.pop("wall_s")
    first.pop("wall_s")
    assert again == first                     # every number, bit for bit (bag vs memory)


def test_a_portable_campaign_records_its_mode_and_never_mixes_with_native_rows(small, tmp_path,
                                                                             capsys):
    """``portable: true``: the local workers spawned with the pins, every row says so with
    its worker's CPU, its command is portable and reproduces it on a host whose libraries
    would pick other kernels; a native campaign's directory does not resume portable."""
    out = tmp_path / "portable"
    assert main(campaign_argv(out, 1, "--workers", "1", "--set", "portable=true")) == 0
    frame = pd.read_parquet(out / "results.parquet").set_index("run")
    assert frame["status"].isin(["completed", "diverged"]).all()   # ran in portable mode
    assert frame["portable"].all() and (frame["cpu"].str.len() > 0).all()
    run = "IV-default-gsta-d0000"
    words = shlex.split(frame.loc[run, "command"])
    assert words[:3] == ["eely", "--portable", "sim"]
    again = tmp_path / "again"
    words[words.index("--out") + 1] = str(again)
    done = subprocess.run([sys.executable, "-m", "eely_bringup.cli", *words[1:]],
                          env=dict(ENV, OPENBLAS_CORETYPE="Sandybridge"), capture_output=True,
                          text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    first, second = (json.loads((d / "metrics.json").read_text())
                     for d in (out / "runs" / run, again))
    first.pop("wall_s")
    second.pop("wall_s")
    assert first == second
    native = pd.read_parquet(small / "results.parquet").set_index("run")
    assert not native["portable"].any()
    capsys.readouterr()
    assert main(campaign_argv(small, 2, "--workers", "2", "--resume", "--set",
                              "portable=true")) == 2
    assert "holds a different campaign (differs in portable)" in capsys.readouterr().err


def test_sigkill_of_a_worker_mid_run_loses_and_duplicates_nothing(small, tmp_path):
    out = tmp_path / "killed"
    proc = start(out, 4)
    killed = None
    deadline = time.monotonic() + 120
    while killed is None and time.monotonic() < deadline and proc.poll() is None:
        for tmp in (out / "runs").glob("*.tmp-*") if (out / "runs").exists() else ():
            run_id, _, pid = tmp.name.rpartition(".tmp-")
            if not (out / "runs" / run_id).exists() and len(rows_done(out)) >= 1:
                os.kill(int(pid), signal.SIGKILL)      # mid-run: its directory is a .tmp
                killed = (run_id, int(pid))
                break
        time.sleep(0.02)
    stdout, stderr = proc.communicate(timeout=240)
    assert killed is not None, stderr
    assert proc.returncode == 0, stderr
    assert not psutil.pid_exists(killed[1]) or psutil.Process(killed[1]).status() == "zombie"
    frame = table(out)
    assert len(frame) == 8 and frame["run"].is_unique
    assert killed[0] in set(frame["run"])
    assert not list((out / "runs").glob("*.tmp-*"))
    ref = table(small)
    common = frame[frame["draw"] < 2].reset_index(drop=True)
    pd.testing.assert_frame_equal(common, ref)   # the same runs give the same rows
    (out / "killed.json").write_text(json.dumps({"run": killed[0]}))


def test_ctrl_c_keeps_what_finished_and_resume_runs_only_the_rest(small, tmp_path, capsys):
    out = tmp_path / "interrupted"
    proc = start(out, 4)
    wait_until(lambda: bool(rows_done(out)) or proc.poll() is not None, 120, 0.02)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "resume with:" in stderr and "--resume" in stderr
    kept = rows_done(out)
    assert 1 <= len(kept) < 8, stderr
    assert len(pd.read_parquet(out / "results.parquet")) == len(kept)
    stamps = {p: p.stat().st_mtime_ns for p in kept}
    assert main(campaign_argv(out, 4, "--workers", "2", "--resume")) == 0
    captured = capsys.readouterr()
    assert (f"resume: {len(kept)} of 8 runs are done; running the {8 - len(kept)} missing"
            in captured.err)
    assert f"({8 - len(kept)} run now, {len(kept)} kept)" in captured.out
    assert {p: p.stat().st_mtime_ns for p in kept} == stamps      # finished runs untouched
    sessions = json.loads((out / "timing.json").read_text())["sessions"]
    assert [s["runs"] for s in sessions] == [len(kept), 8 - len(kept)]
    frame = table(out)
    assert len(frame) == 8 and frame["run"].is_unique
    ref = table(small)
    pd.testing.assert_frame_equal(frame[frame["draw"] < 2].reset_index(drop=True), ref)
    # a directory holding a campaign is never run over, and resumes only the same campaign
    assert main(campaign_argv(out, 4)) == 2
    assert "add --resume" in capsys.readouterr().err
    assert main(campaign_argv(out, 5, "--resume")) == 2
    assert "holds a different campaign (differs in draws)" in capsys.readouterr().err


def _changed_suite(tmp_path: Path) -> Path:
    """A copy of this tree's packages with one comment added: another suite's sources."""
    import shutil

    import eely_bringup
    from eely_bringup.campaign_exec import SUITE_PACKAGES

    repo = Path(eely_bringup.__file__).resolve().parent.parent
    copy = tmp_path / "other-suite"
    for pkg in SUITE_PACKAGES:
        shutil.copytree(repo / pkg, copy / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    with (copy / "eely_bringup" / "campaign.py").open("a") as fh:
        fh.write("# a local change\n")
    return copy


def test_the_same_campaign_runs_unchanged_on_an_existing_cluster(small, tmp_path, capsys):
    """The campaign on an external scheduler, its rows those of the local cluster; a worker
    running other sources of the suite is refused, named, and given no run."""
    sched_file = tmp_path / "scheduler.json"
    worker = stranger = None
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                              "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                              "--scheduler-file", str(sched_file)], env=ENV,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_until(sched_file.exists, 60, 0.1)
        address = json.loads(sched_file.read_text())["address"]
        cmd = [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers",
               "1", "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"]
        worker = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        other = _changed_suite(tmp_path)               # imports its own copy of the suite
        stranger = subprocess.Popen([*cmd, "--name", "stranger"], cwd=other,
                                    env=dict(ENV, PYTHONPATH=str(other)),
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        from distributed import Client

        with Client(address, timeout="20s") as c:
            c.wait_for_workers(2, timeout=120)
        out = tmp_path / "external"
        assert main(campaign_argv(out, 1, "--scheduler", address)) == 0
        err = capsys.readouterr().err
        assert f"connecting to the Dask scheduler at {address}" in err
        refusal = [line for line in err.splitlines() if "refusing worker" in line]
        assert len(refusal) == 1 and "(stranger): sources '" in refusal[0], err
        assert stranger.poll() is None
        # a portable campaign refuses the native workers, naming what differs: nothing runs
        assert main(campaign_argv(tmp_path / "portable", 1, "--scheduler", address, "--set",
                                  "portable=true")) == 2
        err = capsys.readouterr().err
        assert "no worker of the cluster runs this client's suite" in err
        assert "portable 'off' (this client: 'on')" in err
        assert not (tmp_path / "portable" / "runs").exists() or not any(
            (tmp_path / "portable" / "runs").iterdir())
        frame = table(out)
        pd.testing.assert_frame_equal(frame, table(small).iloc[:2].reset_index(drop=True),
                                      check_dtype=False)   # no NaN in this one's columns
        assert sched.poll() is None and worker.poll() is None    # the cluster is left running
    finally:
        for p in (worker, stranger, sched):
            if p is not None:
                p.terminate()
                p.wait(timeout=30)


def _loaded_after_warm_up(methods):
    """Whether the constrained allocation's kernel has a signature after ``warm_up``."""
    from eely_bringup.campaign_exec import warm_up
    from eely_osf_controller import allocation

    warm_up(methods)
    return bool(allocation.level_problem.signatures)


def test_a_worker_loads_only_the_kernels_of_the_campaigns_allocation_methods():
    """The warm-up of a campaign whose runs all use the DLS allocation leaves the
    constrained allocation's kernels unloaded (a worker's memory); with it, they are."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    got = {}
    for methods in (("dls",), ("dls", "constrained")):
        with ProcessPoolExecutor(max_workers=1,
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            got[methods] = pool.submit(_loaded_after_warm_up, methods).result()
    assert got == {("dls",): False, ("dls", "constrained"): True}
