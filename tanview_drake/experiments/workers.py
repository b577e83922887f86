"""Worker processes for experiments that run many independent simulations (accuracy runs, sweep
trials), and how many of them a machine may be asked for."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

__all__ = ["MAX_WORKERS_PER_CORE", "cpu_cores", "max_workers", "max_workers_reason", "process_pool", "workers_note"]

# A worker is one CPU-bound process (its own Drake, renderer and diagrams, one OpenCV thread), so
# workers beyond the cores only take turns on them. Up to four per core is allowed (a machine
# shared with other jobs, a trial waiting on its renderer); more is a mistake that would start that
# many spawned interpreters at once (`--workers 100000` was accepted and started a pool of that
# size), and is refused in one line.
MAX_WORKERS_PER_CORE = 4


def cpu_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS reports one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def max_workers() -> int:
    """The most local worker processes `--workers` accepts: MAX_WORKERS_PER_CORE per core."""
    return MAX_WORKERS_PER_CORE * cpu_cores()


def max_workers_reason() -> str:
    """Why `max_workers` bounds --workers, for the refusal's line (tanview's and the benchmarks')."""
    return (
        f"{MAX_WORKERS_PER_CORE} per core on this machine's {cpu_cores()}: each worker is a CPU-bound process "
        "with its own Drake, and more than the cores only take turns"
    )


def workers_note(workers: int, tasks: int | None = None) -> str:
    """A one-line note when `workers` cannot all be busy (more than the cores, or than the tasks),
    else "". The results do not depend on the number of workers, only the wall time does."""
    cores = cpu_cores()
    if tasks is not None and workers > tasks:
        return f"--workers {workers}: only {tasks} to run, so at most {tasks} workers are busy"
    if workers > cores:
        return f"--workers {workers} on {cores} cores: the workers take turns, a run is not faster than with {cores}"
    return ""


def process_pool(max_workers: int, initializer: Callable[[], None] | None = None) -> ProcessPoolExecutor:
    """A process pool whose workers are started fresh ("spawn"), never forked: a forked child
    inherits the parent's renderer (VTK over EGL) and OpenCV threads in whatever state they were,
    and was seen to hang in its first render when the parent had rendered before (the test suite,
    where one process runs many tests). Spawning costs each worker one import of the package."""
    return ProcessPoolExecutor(
        max_workers=max_workers, mp_context=multiprocessing.get_context("spawn"), initializer=initializer
    )
