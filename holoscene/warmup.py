"""Build the caches a first reconstruction needs, in parallel processes (``holoscene warmup``).

Two caches take minutes on a fresh machine: the Anny body model's (one task of about 4 minutes
on one core, most of it single-threaded) and the built-in templates' signed-distance grids (18
independent tasks of a few seconds each). They run as tasks of one process pool, Anny first:
with two cores one process builds Anny while the other builds every grid, so the grids cost no
wall time beside Anny's; with Anny cached, every process builds grids. Each task writes its
cache file atomically, so a task that fails or is interrupted leaves no half-written file.

Processes are spawned, not forked: the parent may hold torch's thread pools.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass

from holoscene.scene.sdf import DEFAULT_RESOLUTION, grid_path, load_or_build

logger = logging.getLogger(__name__)

#: The Anny task's name in :class:`TaskDone` reports.
ANNY = "anny"


@dataclass(frozen=True)
class TaskDone:
    """One finished task: ``name`` (``"anny"`` or a template's name) and its own seconds."""

    name: str
    seconds: float


@dataclass(frozen=True)
class WarmupResult:
    """What :func:`warm_caches` did.

    Attributes:
        anny_seconds: the Anny task's seconds (a build: minutes; a cached load: seconds).
        grids: built-in templates, all of whose grids are now cached.
        grids_built: of those, the grids built in this call (the rest were cached already).
        processes: worker processes used (0: everything ran in this process).
        seconds: wall-clock seconds of the whole call.
    """

    anny_seconds: float
    grids: int
    grids_built: int
    processes: int
    seconds: float


def _warm_anny() -> TaskDone:
    from holoscene.body.anny_model import warm_cache

    return TaskDone(ANNY, warm_cache())


def _warm_grid(name: str, resolution: int) -> TaskDone:
    from holoscene.scene.templates import all_builtin_templates

    t0 = time.perf_counter()
    template = next(t for t in all_builtin_templates() if t.name == name)
    load_or_build(template, resolution)
    return TaskDone(name, time.perf_counter() - t0)


def missing_grids(resolution: int = DEFAULT_RESOLUTION) -> tuple[list[str], int]:
    """(names of the built-in templates whose grid is not cached, count of all templates)."""
    from holoscene.scene.templates import all_builtin_templates

    templates = all_builtin_templates()
    return [t.name for t in templates if not grid_path(t, resolution).exists()], len(templates)


def _run_pool(missing: list[str], resolution: int, processes: int,
              on_done: Callable[[TaskDone], None]) -> float:
    """Anny and the missing grids as tasks of ``processes`` spawned workers; Anny's seconds."""
    anny_seconds = 0.0
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=processes, mp_context=context) as pool:
        futures: list[Future] = [pool.submit(_warm_anny)]  # the longest task first
        futures += [pool.submit(_warm_grid, name, resolution) for name in missing]
        for future in as_completed(futures):
            done = future.result()  # a task's error is raised here, with its own message
            if done.name == ANNY:
                anny_seconds = done.seconds
            on_done(done)
    return anny_seconds


def warm_caches(processes: int | None = None, resolution: int = DEFAULT_RESOLUTION,
                on_done: Callable[[TaskDone], None] | None = None) -> WarmupResult:
    """Build (or load) the Anny model cache and every built-in template's grid.

    Args:
        processes: worker processes at most (default: the CPUs this process may use); never more
            than there are tasks. With no grid to build, Anny loads in this process.
        resolution: the grids' lattice points per side.
        on_done: called in this process as each task finishes (e.g. to print it).

    Returns:
        A :class:`WarmupResult`.
    """
    report = on_done or (lambda done: None)
    t0 = time.perf_counter()
    missing, count = missing_grids(resolution)
    if not missing:
        done = _warm_anny()
        report(done)
        return WarmupResult(done.seconds, count, 0, 0, time.perf_counter() - t0)
    available = processes or len(os.sched_getaffinity(0))
    used = max(1, min(available, 1 + len(missing)))
    logger.info("warmup: Anny and %d template grids in %d processes", len(missing), used)
    anny_seconds = _run_pool(missing, resolution, used, report)
    return WarmupResult(anny_seconds, count, len(missing), used, time.perf_counter() - t0)
