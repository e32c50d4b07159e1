"""The one place that chooses how the numerical kernels are compiled.

The kernels are plain numpy code compiled with numba in ``nopython`` mode and cached on
disk, so that a model evaluation runs as compiled code, not as Python.
Setting ``NUMBA_DISABLE_JIT=1`` runs exactly the same code as ordinary Python (slow, but
steppable in a debugger).

numba keys a cached kernel on its own source file only: a kernel that calls a kernel of
another module keeps the old callee compiled in after that module changes. So the caches
of every kernel-bearing package of the suite (``eely_model``, ``eely_reference``,
``eely_osf_controller``, found beside this package on disk) are dropped together whenever
any of their kernel sources changes: :func:`check_kernel_cache`, called once by each
program's entry point (the ``eely`` command, every node's ``main``, the test suite and the
benchmarks) before the first kernel runs. Importing a module never touches the cache.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])

_STAMP = "eely_kernels.stamp"


def kernel_sources(root: Path | None = None) -> list[Path]:
    """Every module of the suite's packages that defines kernels (``root``: their folder)."""
    root = Path(__file__).resolve().parent.parent if root is None else root
    sources = []
    for src in sorted(root.glob("eely_*/*.py")):
        text = src.read_bytes()                  # read once: both marks are looked for
        if b"@kernel" in text or b"@inline_kernel" in text:
            sources.append(src)
    return sources


def check_kernel_cache(root: Path | None = None) -> bool:
    """Drop the numba caches of the suite if any kernel source changed since they were built.

    One stamp (a hash over every kernel source and numba's version) covers every package,
    kept in ``eely_model/__pycache__``. Returns whether the caches were dropped. A
    read-only install is left alone (numba then uses its own user-wide cache).

    Parameters
    ----------
    root : folder holding the ``eely_*`` packages (default: the one holding this package).
    """
    sources = kernel_sources(root)
    digest = hashlib.sha256(numba.__version__.encode())
    for source in sources:
        digest.update(f"{source.parent.name}/{source.name}".encode())
        digest.update(source.read_bytes())
    stamp = digest.hexdigest()
    home = Path(__file__).resolve().parent if root is None else root / "eely_model"
    stamp_file = home / "__pycache__" / _STAMP
    try:
        if stamp_file.read_text() == stamp:
            return False
    except OSError:
        pass
    try:
        for folder in sorted({src.parent for src in sources}):
            for stale in [*(folder / "__pycache__").glob("*.nbi"),
                          *(folder / "__pycache__").glob("*.nbc")]:
                stale.unlink(missing_ok=True)
        stamp_file.parent.mkdir(exist_ok=True)
        stamp_file.write_text(stamp)
    except OSError:
        return False
    return True


def kernel(func: F) -> F:
    """Compile ``func`` as a cached, nopython numba kernel."""
    compiled: F = numba.njit(cache=True, nogil=True)(func)  # type: ignore[assignment]
    return compiled


def inline_kernel(func: F) -> F:
    """:func:`kernel` for a small helper of a hot loop, inlined into its callers by numba.

    LLVM leaves a call to another kernel out of line; where the helper runs once per
    column of a loop the calls cost more than its arithmetic (the link Jacobians' column
    transport). The same operations, the same bits.
    """
    compiled: F = numba.njit(cache=True, nogil=True, inline="always")(func)  # type: ignore[assignment]
    return compiled
