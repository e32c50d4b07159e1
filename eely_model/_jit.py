"""The one place that chooses how the numerical kernels are compiled.

The kernels are plain numpy code compiled with numba in ``nopython`` mode and cached on
disk, so that a model evaluation costs tens of microseconds instead of milliseconds.
Setting ``NUMBA_DISABLE_JIT=1`` runs exactly the same code as ordinary Python (slow, but
steppable in a debugger).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])


def kernel(func: F) -> F:
    """Compile ``func`` as a cached, nopython numba kernel."""
    return numba.njit(cache=True, nogil=True)(func)  # type: ignore[no-any-return]
