"""Helpers for the tests that run real node processes (ROS 2, loopback only)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from eely_bringup.analysis import messages_of_run
from eely_bringup.launcher import ros_environment
from eely_msgs_py import RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.bag import read_run_info


def ros_env(domain: int) -> dict[str, str]:
    """The environment the launcher gives its processes (loopback, domain ``domain``)."""
    return ros_environment(domain)


def eely(args, domain, timeout=600, **kw):
    """Run the eely command line in a subprocess (the real console path)."""
    return subprocess.run([sys.executable, "-m", "eely_bringup.cli", *args], env=ros_env(domain),
                          capture_output=True, text=True, timeout=timeout, check=False, **kw)


def explain(proc, lines: int = 40) -> str:
    """A failed command's stderr and stdout, then the last ``lines`` lines of every node log
    of each log directory it names (a node that had to be stopped wrote its stacks there;
    the others say what they waited for)."""
    text = (proc.stderr or "") + (proc.stdout or "")
    dirs = dict.fromkeys(Path(m).parent for m in re.findall(r"(/\S+?\.log)\b", text))
    for d in dirs:
        for log in sorted(d.glob("*.log")):
            tail = log.read_text(errors="replace").splitlines()[-lines:]
            text += f"\n--- the end of {log} ---\n" + "\n".join(tail)
    return text


def spawn(args, domain, log: Path):
    fh = log.open("wb")
    return subprocess.Popen([sys.executable, *args], env=ros_env(domain), stdout=fh,
                            stderr=subprocess.STDOUT, start_new_session=True)


def stop(proc, timeout=20, group=False):
    """SIGINT to ``proc`` (to its process group with ``group``: a launcher and its nodes),
    SIGKILL if it has not ended after ``timeout`` s; its return code. Its pipes, if any,
    are drained meanwhile."""
    if proc.poll() is None:
        def send(sig):
            if group:
                os.killpg(proc.pid, sig)
            else:
                proc.send_signal(sig)
        send(signal.SIGINT)
        try:
            proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            send(signal.SIGKILL)
            proc.communicate()
    return proc.returncode


def node_pid(marker: str, role: str) -> int | None:
    """Pid of the node process ``role`` whose command line mentions ``marker``."""
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        text = [c.decode(errors="replace") for c in cmd]
        if "eely_bringup.nodes_entry" in text and role in text and any(marker in c for c in text):
            return int(d.name)
    return None


def wait_until(done: Callable[[], bool], timeout: float, every: float = 0.05,
               what: str = "", alive: Callable[[], str | None] | None = None) -> bool:
    """Poll ``done()`` every ``every`` s until it is true or ``timeout`` s have passed.

    ``what``, if given, is said on stdout every 5 s of the wait (``waiting 10 s for
    WHAT``). ``alive``, if given, is asked on every pass: None while what is waited for
    can still come, else why it cannot (raised as an AssertionError at once).
    Returns whether it became true (it is asked once more when the time is up).
    """
    start = said = time.monotonic()
    while not done():
        if alive is not None and (why := alive()) is not None:
            raise AssertionError(f"waiting for {what or 'a condition'}: {why}")
        now = time.monotonic()
        if now - start >= timeout:
            return done()
        if what and now - said >= 5.0:
            print(f"waiting {now - start:.0f} s for {what}", flush=True)
            said = now
        time.sleep(every)
    return True


def wait_for_log(path: Path, text: str, timeout: float) -> bool:
    """Whether ``text`` appeared in the file ``path`` within ``timeout`` s."""
    return wait_until(lambda: path.exists() and text in path.read_text(errors="replace"),
                      timeout, 0.2)


def wait_for_bag(run_dir: Path, min_bytes: int, timeout: float = 120.0) -> None:
    """Wait until the recorder has flushed at least ``min_bytes`` of the run's MCAP file.

    The recorder closes a chunk at least every 0.5 s of simulated time, so the file's size
    is the readiness signal that the run has got that far (about 1.2 MB a simulated second
    for scenario III).
    """
    path = run_dir / "bag" / "bag.mcap"
    if not wait_until(lambda: path.exists() and path.stat().st_size >= min_bytes, timeout,
                      0.1):
        raise AssertionError(f"{path} did not reach {min_bytes} bytes in {timeout} s")


def states(run_dir: Path) -> dict[int, np.ndarray]:
    """stamp -> state x from a run's bag (odometry + joints of the run, as the analysis
    reads them: foreign messages in the bag are left out)."""
    bag = run_dir / "bag"
    info = read_run_info(bag)
    msgs = RunMessages(info["joint_names"], info["thruster_names"], info["components"])
    od, js = {}, {}
    for topic, stamp, vals in messages_of_run(bag, info, topics={T.ODOMETRY, T.JOINTS}):
        (od if topic == T.ODOMETRY else js)[stamp] = vals
    lay = msgs.layout
    out = {}
    for t in sorted(od):
        if t in js:
            pose = np.asarray(od[t]["pose"])
            x = np.empty(lay.n_x)
            x[lay.t_b], x[lay.p_b] = pose[0:3], pose[[6, 3, 4, 5]]
            x[lay.nu_b] = od[t]["twist"]
            x[lay.q], x[lay.q_dot] = js[t]["position"], js[t]["velocity"]
            out[t] = x
    return out


def commands(run_dir: Path) -> dict[int, np.ndarray]:
    bag = run_dir / "bag"
    info = read_run_info(bag)
    return {t: np.array(v["effort"])
            for _, t, v in messages_of_run(bag, info, topics={T.ACTUATORS})}


def topic_values(run_dir: Path, topic: str) -> dict[int, dict[str, np.ndarray]]:
    """stamp -> slot values of one topic of a run's bag (the run's messages only)."""
    bag = run_dir / "bag"
    info = read_run_info(bag)
    return {t: {k: np.asarray(v) for k, v in vals.items()}
            for _, t, vals in messages_of_run(bag, info, topics={topic})}
