"""The worker processes of the fixtures that run whole scenarios in-process, two at a time."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager

from eely_bringup.portable import mode_environment
from eely_bringup.runner import WARM_PARTS, warm_kernels


@contextmanager
def run_pool(portable: bool = False) -> Iterator[ProcessPoolExecutor]:
    """Spawned workers, one per core (at most two: each run is single-threaded), in
    portable mode with ``portable``.

    With two, their first tasks are the two shares of :func:`warm_kernels`, so that in a
    fresh clone they compile the kernels once between them instead of each compiling all
    of them; the runs submitted next load them from the cache.
    """
    workers = max(1, min(2, os.cpu_count() or 1))
    with mode_environment(portable), ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        warm = [pool.submit(warm_kernels, part) for part in WARM_PARTS] if workers == 2 else []
        yield pool
        for f in warm:
            f.result()                      # a warm-up that failed says why
