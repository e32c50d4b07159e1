"""Portable results: the same bits on any x86-64 machine.

``eely --portable ...`` and a campaign's ``portable: true``. The suite's kernels compute the
same bits on every x86-64 CPU whatever target numba compiles them for: they are compiled
without fast-math, so LLVM neither fuses a multiply and an add into an FMA nor reorders a
sum (on the project's reference machine, runs compiled for its own CPU, for ``generic``
x86-64 and for ``sandybridge`` give every recorded value equal). What depends on the CPU
are the libraries' own choices at run time, made when they load: OpenBLAS (numpy's and
scipy's: the linear algebra inside the kernels) picks its kernels by CPU, numpy dispatches
its loops to the SIMD level found, and glibc's libm picks FMA variants of its functions.
Portable mode pins each one to a baseline every x86-64-v2 machine has
(:data:`PORTABLE_ENV`; numpy's own wheels need x86-64-v2). The pins are environment
variables read as the libraries load, so a process is portable from its start (the
``eely`` command starts itself again with them; a campaign's workers are spawned with
them) or not at all.
"""

from __future__ import annotations

import contextlib
import functools
import os
import platform
from collections.abc import Iterator, Mapping

PORTABLE_ENV = {
    "OPENBLAS_CORETYPE": "Prescott",
    "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
    "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX,-AVX2,-FMA,-FMA4,-AVX512F,-AVX512DQ,-AVX512BW,"
                      "-AVX512VL",
}
"""The pins of portable mode: OpenBLAS's SSE3 kernels (``Prescott``), numpy's loops at its
baseline (x86-64-v2) and libm's functions without AVX or FMA."""


def portable_active(env: Mapping[str, str] | None = None) -> bool:
    """Whether ``env`` (default: this process's environment) holds every pin."""
    env = os.environ if env is None else env
    return all(env.get(k) == v for k, v in PORTABLE_ENV.items())


def portable_environment(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: this process's) with the pins of portable mode set."""
    return {**(os.environ if env is None else env), **PORTABLE_ENV}


def kernel_settings(portable: bool, env: Mapping[str, str] | None = None) -> str:
    """The settings of ``env`` (default: this process's) that choose the libraries' kernels.

    ``'pinned'`` in portable mode; natively, each variable of :data:`PORTABLE_ENV` set to a
    value of the user's own (``'OPENBLAS_CORETYPE=Haswell'``), or ``'library defaults'``:
    two processes on one kind of CPU with the same settings pick the same kernels.
    """
    if portable:
        return "pinned"
    env = os.environ if env is None else env
    own = [f"{k}={env[k]}" for k, pin in PORTABLE_ENV.items() if env.get(k, pin) != pin]
    return ", ".join(own) or "library defaults"


@functools.cache
def cpu_model() -> str:
    """The machine's CPU model (``/proc/cpuinfo``'s model name, else the platform's)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


@contextlib.contextmanager
def mode_environment(portable: bool) -> Iterator[None]:
    """The process's environment in the mode's state, while it lasts.

    Processes spawned meanwhile (a campaign's local workers, and any their nanny restarts;
    a pool's workers) run in that mode, whatever mode this process runs in. Portable: every
    pin set. Native: every variable that holds its pin's value removed, and a value of the
    user's own (``OPENBLAS_CORETYPE=Haswell`` set for the machine) kept, so that the workers
    pick the kernels an ``eely sim`` in the same shell picks.
    """
    saved = {k: os.environ.get(k) for k in PORTABLE_ENV}
    if portable:
        os.environ.update(PORTABLE_ENV)
    else:
        for k, pin in PORTABLE_ENV.items():
            if os.environ.get(k) == pin:
                del os.environ[k]
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
