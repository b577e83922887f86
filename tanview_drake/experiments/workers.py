"""Worker processes for experiments that run many independent simulations (accuracy runs, sweep
trials)."""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

__all__ = ["process_pool"]


def process_pool(max_workers: int, initializer: Callable[[], None] | None = None) -> ProcessPoolExecutor:
    """A process pool whose workers are started fresh ("spawn"), never forked: a forked child
    inherits the parent's renderer (VTK over EGL) and OpenCV threads in whatever state they were,
    and was seen to hang in its first render when the parent had rendered before (the test suite,
    where one process runs many tests). Spawning costs each worker one import of the package."""
    return ProcessPoolExecutor(
        max_workers=max_workers, mp_context=multiprocessing.get_context("spawn"), initializer=initializer
    )
