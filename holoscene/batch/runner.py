"""A whole batch run: find the inputs, skip what is done, run the rest on Ray, keep the summary."""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from holoscene.batch.inputs import discover_inputs
from holoscene.batch.results import (
    PARTIAL,
    BatchConfig,
    BatchProgress,
    Outcome,
    SummaryWriter,
    plan_batch,
    run_input,
)

logger = logging.getLogger(__name__)

ProgressCallback = Callable[[BatchProgress], None]


@dataclass(frozen=True)
class BatchReport:
    """What a run did.

    Attributes:
        total: inputs found.
        done, failed: finished in this run.
        skipped_complete: complete before the run (not run again).
        kept_failed: failed before the run and not retried (no ``retry_failed``).
        workers: Ray actors used (0: nothing to run, Ray not started).
        nodes: Ray nodes those actors ran on.
        seconds: wall time of the run, Ray's start-up included.
    """

    total: int
    done: int
    failed: int
    skipped_complete: int
    kept_failed: int
    workers: int
    nodes: int
    seconds: float


class _Tally:
    """Writes each outcome to the summary and keeps the counts for the progress line."""

    def __init__(self, writer: SummaryWriter, total: int, skipped: int, on_progress: ProgressCallback | None):
        self.writer, self.total, self.skipped, self.on_progress = writer, total, skipped, on_progress
        self.done = self.failed = 0
        self.t0 = time.perf_counter()
        self.started = False

    def record(self, outcome: Outcome) -> None:
        self.writer.write(outcome)
        if outcome.status == "done":
            self.done += 1
        else:
            self.failed += 1
            logger.debug("%s failed: %s", outcome.id, outcome.error)

    def show(self, running: int) -> None:
        if running and not self.started:  # the rate counts from the first input on a worker
            self.t0, self.started = time.perf_counter(), True
        if self.on_progress is not None:
            self.on_progress(BatchProgress(self.total, self.skipped, self.done, self.failed, running,
                                           time.perf_counter() - self.t0))


def run_batch(sources: list[str | Path], out_root: str | Path, config: BatchConfig,
              on_progress: ProgressCallback | None = None) -> BatchReport:
    """Reconstruct every input of ``sources`` (folders, manifests) into ``out_root``.

    Inputs whose folder holds a complete result are skipped; failed ones too unless
    ``config.retry_failed``. Inputs that cannot be read are recorded as failed by this process;
    the others go to Ray actors (:mod:`holoscene.batch.ray_runner`), and Ray is not started when
    nothing is left to run.

    Args:
        sources: folders and JSON-lines manifests (:mod:`holoscene.batch.inputs`).
        out_root: the output folder (created); on a cluster, a path every node sees.
        config: the run's options.
        on_progress: called with the counts after every finished input and about twice a second.

    Returns:
        the run's counts.

    Raises:
        BatchError: no inputs or duplicate ids; RayUnavailableError: Ray missing or the cluster
        unreachable; BatchInterrupted: Ctrl-C (what finished is kept).
    """
    t0 = time.perf_counter()
    out_root = Path(out_root)
    inputs = discover_inputs(list(sources))
    out_root.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(out_root / PARTIAL, ignore_errors=True)  # left by a killed run: never a result
    plan = plan_batch(inputs, out_root, config.retry_failed)
    writer = SummaryWriter(out_root)
    workers = nodes = 0
    tally = _Tally(writer, len(inputs), len(plan.complete) + len(plan.kept_failed), on_progress)
    try:
        for outcome in plan.unlisted:
            writer.write(outcome)
        unreadable = [item for item in plan.todo if item.problem is not None]
        for item in unreadable:
            tally.record(run_input(item, out_root, config))
        runnable = [item for item in plan.todo if item.problem is None]
        tally.show(0)
        if runnable:
            from holoscene.batch.ray_runner import run_on_ray

            workers, nodes = run_on_ray(runnable, out_root, config, tally.record, tally.show)
        tally.show(0)
    finally:
        writer.close()
        try:
            (out_root / PARTIAL).rmdir()  # empty unless a worker still writes (then kept)
        except OSError:
            pass
    return BatchReport(len(inputs), tally.done, tally.failed, len(plan.complete), len(plan.kept_failed),
                       workers, nodes, time.perf_counter() - t0)
