"""The service's job operations, shared by the routes: submit, look up, wait, read files.

One :class:`JobService` lives for the lifetime of the app (created in the lifespan). Blocking
calls (SQLite, file writes, validation) are made from FastAPI's thread pool, never directly on
the event loop.
"""

from __future__ import annotations

import asyncio
import fcntl
import logging
import re
import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

from starlette.concurrency import run_in_threadpool

from service.errors import ApiError
from service.runner import WorkerPool
from service.settings import Settings
from service.store import Job, JobStore, QueueFull
from service.worker import load_callable

log = logging.getLogger(__name__)

_OUTPUT_DIR = re.compile(r"attempt-[0-9]+")
#: How often ``?wait=`` looks at the store.
WAIT_POLL_S = 0.1


class DataDirInUse(RuntimeError):
    """Another server process already serves this data directory."""


def lock_data_dir(data_dir: Path) -> IO[str]:
    """Take an exclusive lock on ``data_dir``, held while the returned handle stays open.

    Restart recovery re-queues every job left ``running``, which is only right if no other
    server is running them: so one data directory, one server process (uvicorn ``--workers``
    must stay 1; the job workers are this service's own processes).

    Raises:
        DataDirInUse: another process holds the lock.
    """
    data_dir.mkdir(parents=True, exist_ok=True)
    handle = open(data_dir / "server.lock", "a+")  # noqa: SIM115 - held until stop()
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        raise DataDirInUse(f"another server process uses {data_dir}; give each server its own "
                           "HOLOSCENE_DATA_DIR (and run uvicorn with one process)") from None
    return handle


class JobService:
    """The store, the worker pool and the validation function, behind a few operations."""

    def __init__(self, settings: Settings, data_dir_lock: IO[str] | None = None) -> None:
        """``data_dir_lock``: the lock of :func:`lock_data_dir` if the caller took it already
        (``holoscene serve`` does, to refuse a second server before uvicorn starts)."""
        self.settings = settings
        self._lock = data_dir_lock or lock_data_dir(settings.data_dir)
        self.store = JobStore(settings.db_path, settings.jobs_dir)
        # A plausibility check answers one waiting request: after a restart nobody waits.
        self.store.purge_kind("plausibility")
        rerun, failed = self.store.recover(settings.on_restart, settings.max_attempts)
        if rerun or failed:
            log.warning("restart recovery: %d interrupted jobs queued again, %d failed",
                        rerun, failed)
        self.validate: Callable = load_callable(settings.validate_task)
        self.pool = WorkerPool(settings)
        self._stopping = threading.Event()

    def start(self) -> None:
        self.pool.start()
        if self.settings.job_ttl_s > 0:
            threading.Thread(target=self._expire_old_jobs, name="job-expiry", daemon=True).start()

    def stop(self) -> None:
        self._stopping.set()
        self.pool.stop()
        self.store.close()
        self._lock.close()  # releases the data directory

    def _expire_old_jobs(self) -> None:
        """Delete finished jobs older than ``job_ttl_s``, checking every ttl/4 (at most 10 min)."""
        ttl = self.settings.job_ttl_s
        store = JobStore(self.settings.db_path, self.settings.jobs_dir)
        while not self._stopping.wait(min(ttl / 4, 600.0)):
            removed = store.purge_finished_before(time.time() - ttl)
            if removed:
                log.info("deleted %d jobs older than %g s", removed, ttl)
        store.close()

    @property
    def capacity(self) -> int:
        return self.settings.workers + self.settings.max_queue

    def enqueue(self, kind: str, write_inputs: Callable[[Path], None]) -> Job:
        """Create a queued job whose inputs ``write_inputs(job_dir / "input")`` writes.

        Raises ApiError 503 (with Retry-After) when the queue is full.
        """
        job_id, job_dir = self.store.new_job_dir()
        try:
            write_inputs(job_dir / "input")
            job = self.store.create(job_id, kind, self.capacity)
        except QueueFull:
            shutil.rmtree(job_dir, ignore_errors=True)
            retry = self.pool.retry_after_s(self.store)
            raise ApiError(503, "queue_full",
                           f"the job queue is full ({self.capacity} unfinished jobs); "
                           f"try again in about {retry} s",
                           headers={"Retry-After": str(retry)}) from None
        except BaseException:
            shutil.rmtree(job_dir, ignore_errors=True)
            raise
        self.pool.notify()
        return job

    def lookup(self, job_id: str, kind: str = "reconstruction") -> Job:
        """The job with this id, or ApiError 404 (also for anything that is not an id)."""
        job = self.store.get(job_id)
        if job is None or job.kind != kind:
            raise ApiError(404, "not_found", "no such job")
        return job

    async def wait(self, job_id: str, seconds: float) -> Job | None:
        """Poll until the job finished or ``seconds`` passed; None if it was deleted."""
        deadline = time.monotonic() + seconds
        while True:
            job = await run_in_threadpool(self.store.get, job_id)
            if job is None or job.finished or time.monotonic() >= deadline:
                return job
            await asyncio.sleep(min(WAIT_POLL_S, max(deadline - time.monotonic(), 0.0)))

    def output_file(self, job: Job, name: str) -> Path:
        """Path of one output file of a done job; ApiError 409 if not done, 404 if absent."""
        if job.status != "done":
            if job.status == "failed":
                raise ApiError(409, "job_failed", f"the job failed: {job.error_message}")
            raise ApiError(409, "not_ready", f"the job is {job.status}; poll its status")
        if not job.output_dir or not _OUTPUT_DIR.fullmatch(job.output_dir):
            raise ApiError(404, "not_available", "this job has no output files")
        path = self.store.job_dir(job.id) / job.output_dir / name
        if not path.is_file():
            raise ApiError(404, "not_available", f"this job produced no {name}")
        return path
