"""Portable mode: the libraries' kernel paths pinned, the same bits whatever the host."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from eely_bringup.portable import (
    PORTABLE_ENV,
    cpu_model,
    kernel_settings,
    mode_environment,
    portable_active,
    portable_environment,
)
from eely_msgs_py.bag import read_messages
from tests.eely_bringup.graph_helpers import ros_env


def test_the_pins_are_all_or_nothing():
    env = portable_environment({"PATH": "/bin", "OPENBLAS_CORETYPE": "Haswell"})
    assert env["PATH"] == "/bin" and portable_active(env)
    assert all(env[k] == v for k, v in PORTABLE_ENV.items())     # the pin wins
    assert not portable_active({**env, "OPENBLAS_CORETYPE": "Haswell"})
    assert not portable_active({k: v for k, v in env.items() if k != "GLIBC_TUNABLES"})
    assert cpu_model()


def test_the_native_mode_keeps_the_users_own_settings_and_drops_only_the_pins(monkeypatch):
    """A machine that sets ``OPENBLAS_CORETYPE`` for itself keeps it in native workers (the
    kernels of an ``eely sim`` in the same shell); the pins leave; all comes back after."""
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Haswell")
    monkeypatch.setenv("NPY_DISABLE_CPU_FEATURES", PORTABLE_ENV["NPY_DISABLE_CPU_FEATURES"])
    monkeypatch.delenv("GLIBC_TUNABLES", raising=False)
    before = dict(os.environ)
    with mode_environment(False):
        assert os.environ["OPENBLAS_CORETYPE"] == "Haswell"
        assert "NPY_DISABLE_CPU_FEATURES" not in os.environ and not portable_active()
        assert kernel_settings(False) == "OPENBLAS_CORETYPE=Haswell"   # a worker's identity
    assert kernel_settings(False) == "OPENBLAS_CORETYPE=Haswell"       # what a client expects
    assert kernel_settings(False, {}) == "library defaults"
    assert kernel_settings(True) == "pinned"
    assert dict(os.environ) == before
    with mode_environment(True):
        assert portable_active()
    assert dict(os.environ) == before


def _run(tmp_path, tag, portable=True, **preset):
    """``eely [--portable] sim`` as on a host whose libraries would pick ``preset``."""
    out = tmp_path / tag
    env = {**ros_env(97), **preset}
    mode = ["--portable"] if portable else []
    done = subprocess.run([sys.executable, "-m", "eely_bringup.cli", *mode, "sim", "IV",
                           "--controller", "gsta", "--duration", "2", "--no-plots", "--out",
                           str(out)], env=env, capture_output=True, text=True, timeout=600,
                          check=False)
    assert done.returncode == 0, done.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    metrics.pop("wall_s")
    return metrics, [(t, s, bytes(d)) for t, s, d in read_messages(out / "bag")]


def test_portable_runs_give_the_same_bits_whatever_kernels_the_host_would_pick(tmp_path):
    """Scenario IV (noise, faults, saturation, lags): every message and metric equal, with
    the OpenBLAS kernels and numpy loops this host would pick for itself and with older
    ones; the command starts itself again with the pins. Natively the two differ (on this
    machine: most messages), which is what the pins are for."""
    older = {"OPENBLAS_CORETYPE": "Sandybridge", "NPY_DISABLE_CPU_FEATURES": ""}
    a = _run(tmp_path, "host")
    b = _run(tmp_path, "older", **older)
    assert len(a[1]) > 10_000
    assert a == b
    native = _run(tmp_path, "native-host", portable=False)
    native_older = _run(tmp_path, "native-older", portable=False, **older)
    assert native[1] != native_older[1] and native[1] != a[1]
