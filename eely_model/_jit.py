"""The one place that chooses how the numerical kernels are compiled.

The kernels are plain numpy code compiled with numba in ``nopython`` mode and cached on
disk, so that a model evaluation costs tens of microseconds instead of milliseconds.
Setting ``NUMBA_DISABLE_JIT=1`` runs exactly the same code as ordinary Python (slow, but
steppable in a debugger).

numba keys a cached kernel on its own source file only: a kernel that calls a kernel of
another module keeps the old callee compiled in after that module changes. So the cache
of this package is dropped whenever any of its sources changes (a hash over all of them,
checked once at import).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])

_STAMP = "eely_kernels.stamp"


def _invalidate_stale_cache() -> None:
    package = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for source in sorted(package.glob("*.py")):
        digest.update(source.name.encode())
        digest.update(source.read_bytes())
    digest.update(numba.__version__.encode())
    stamp = digest.hexdigest()
    cache = package / "__pycache__"
    try:
        if (cache / _STAMP).read_text() == stamp:
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for stale in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            stale.unlink(missing_ok=True)
        (cache / _STAMP).write_text(stamp)
    except OSError:  # a read-only install: numba then uses its own user-wide cache
        pass


_invalidate_stale_cache()


def kernel(func: F) -> F:
    """Compile ``func`` as a cached, nopython numba kernel."""
    compiled: F = numba.njit(cache=True, nogil=True)(func)  # type: ignore[assignment]
    return compiled
