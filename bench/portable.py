"""Benchmark: portable mode's cost and what it buys (scenario IV, GSTA).

Prints, measured in one run on this machine:

* the in-process real-time factor of ``eely sim IV --controller gsta`` natively and with
  ``eely --portable`` (the libraries' kernel paths pinned: :mod:`eely_bringup.portable`),
  alternating the two in the same minutes, each round's ratio and the median;
* the bits: the same run as on this host and as on a host whose libraries pick older kernels
  (``OPENBLAS_CORETYPE=Sandybridge``, numpy's loops at their baseline), natively and in
  portable mode: how many of the bag's messages differ (natively they do; in portable mode
  none may).

Run: ``python bench/portable.py [--duration S] [--rounds N]`` (default 60 s, 3 rounds).
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from eely_msgs_py.bag import read_messages

OLDER = {"OPENBLAS_CORETYPE": "Sandybridge", "NPY_DISABLE_CPU_FEATURES": ""}
"""What the libraries of an older x86-64 host would pick, pinned by hand."""


def _sim(out: Path, duration: float, portable: bool, **preset: str) -> float:
    """Run ``eely [--portable] sim IV`` in a fresh process; its real-time factor."""
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **preset}
    cmd = [sys.executable, "-m", "eely_bringup.cli", *(["--portable"] if portable else []),
           "sim", "IV", "--controller", "gsta", "--duration", f"{duration:g}", "--no-plots",
           "--out", str(out)]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    got = re.search(r"real-time factor ([\d.]+)", done.stdout)
    if got is None:
        raise RuntimeError(f"no real-time factor in: {done.stdout[:300]}")
    return float(got.group(1))


def _messages(out: Path) -> list[bytes]:
    return [bytes(d) for _, _, d in read_messages(out / "bag")]


def _differ(a: list[bytes], b: list[bytes]) -> int:
    return sum(x != y for x, y in zip(a, b, strict=False)) + abs(len(a) - len(b))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        _sim(root / "warm-native", 1.0, False)            # load the kernels' caches once
        _sim(root / "warm-portable", 1.0, True)
        ratios = []
        for k in range(args.rounds):
            native = _sim(root / f"n{k}", args.duration, False)
            portable = _sim(root / f"p{k}", args.duration, True)
            ratios.append(portable / native)
            print(f"round {k + 1}: real-time factor native {native:.1f}, portable "
                  f"{portable:.1f}, portable/native {ratios[-1]:.3f}")
        print(f"portable/native real-time factor, median of {args.rounds}: "
              f"{statistics.median(ratios):.3f}")
        runs = {}
        for name, portable, preset in (("native", False, {}), ("native-older", False, OLDER),
                                       ("portable", True, {}),
                                       ("portable-older", True, OLDER)):
            _sim(root / name, args.duration, portable, **preset)
            runs[name] = _messages(root / name)
        n = len(runs["native"])
        print(f"natively, this host against an older one: "
              f"{_differ(runs['native'], runs['native-older'])} of {n} messages differ")
        print(f"in portable mode, this host against an older one: "
              f"{_differ(runs['portable'], runs['portable-older'])} of {n} messages differ "
              f"(target: 0)")


if __name__ == "__main__":
    main()
