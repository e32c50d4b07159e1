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
    """The process's environment with exactly the pins of the mode, while it lasts.

    Processes spawned meanwhile (a campaign's local workers, and any their nanny restarts;
    a pool's workers) run in that mode, whatever mode this process runs in.
    """
    saved = {k: os.environ.get(k) for k in PORTABLE_ENV}
    for k in PORTABLE_ENV:
        os.environ.pop(k, None)
    if portable:
        os.environ.update(PORTABLE_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
