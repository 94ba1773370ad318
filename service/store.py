"""The job store: one SQLite database (WAL mode) plus one directory of files per job.

The database is the queue as well as the record: a job is ``queued`` until a worker slot claims
it (``running``), then ``done`` or ``failed``. Every write that can race (submitting against the
capacity, claiming the next job) runs in a ``BEGIN IMMEDIATE`` transaction, so several threads
and processes may share the file. Worker processes write their progress here directly.

Each run of a job is an *attempt*; progress and results are accepted only from the attempt that
currently owns the job, so a run that was given up (time limit, restart) cannot overwrite a
newer one. Job ids come from :func:`secrets.token_urlsafe`; a path is only ever built from an id
that matches :data:`ID_PATTERN`.
"""

from __future__ import annotations

import json
import re
import secrets
import shutil
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ID_PATTERN = re.compile(r"[A-Za-z0-9_-]{22}")
STATUSES = ("queued", "running", "done", "failed")
KINDS = ("reconstruction", "plausibility")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    kind TEXT NOT NULL,
    status TEXT NOT NULL,
    stage TEXT,
    progress REAL NOT NULL DEFAULT 0,
    attempts INTEGER NOT NULL DEFAULT 0,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    error_code TEXT,
    error_message TEXT,
    error_field TEXT,
    summary TEXT,
    output_dir TEXT,
    note TEXT
);
CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs (status, seq);
"""


class QueueFull(Exception):
    """The store holds as many unfinished jobs as it may; ``unfinished`` says how many."""

    def __init__(self, unfinished: int) -> None:
        self.unfinished = unfinished
        super().__init__(f"{unfinished} unfinished jobs")


@dataclass(frozen=True)
class Job:
    """One row of the store. Times are Unix seconds; ``summary`` is the task's returned dict."""

    id: str
    kind: str
    status: str
    stage: str | None
    progress: float
    attempts: int
    created_at: float
    started_at: float | None
    finished_at: float | None
    error_code: str | None
    error_message: str | None
    error_field: str | None
    summary: dict[str, Any] | None
    output_dir: str | None
    note: str | None

    @property
    def finished(self) -> bool:
        return self.status in ("done", "failed")


def new_job_id() -> str:
    """An unguessable job id: 16 random bytes, URL-safe base64 (22 characters)."""
    return secrets.token_urlsafe(16)


def is_job_id(text: str) -> bool:
    """Whether ``text`` has the shape of a job id (the only strings that reach a path)."""
    return ID_PATTERN.fullmatch(text) is not None


def _row_to_job(row: sqlite3.Row) -> Job:
    summary = json.loads(row["summary"]) if row["summary"] else None
    return Job(
        id=row["id"], kind=row["kind"], status=row["status"], stage=row["stage"],
        progress=row["progress"], attempts=row["attempts"], created_at=row["created_at"],
        started_at=row["started_at"], finished_at=row["finished_at"],
        error_code=row["error_code"], error_message=row["error_message"],
        error_field=row["error_field"], summary=summary, output_dir=row["output_dir"],
        note=row["note"],
    )


class JobStore:
    """SQLite-backed jobs. Safe to share between threads; each process opens its own."""

    def __init__(self, db_path: Path, jobs_dir: Path) -> None:
        self.db_path = Path(db_path)
        self.jobs_dir = Path(jobs_dir)
        self._local = threading.local()
        self.db_path.parent.mkdir(parents=True, exist_ok=True)
        self.jobs_dir.mkdir(parents=True, exist_ok=True)
        for left in self.jobs_dir.glob(".deleted-*"):  # a deletion cut short by a stop
            shutil.rmtree(left, ignore_errors=True)
        conn = self._conn()
        conn.execute("PRAGMA journal_mode=WAL")
        conn.executescript(_SCHEMA)

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.db_path, timeout=30.0, isolation_level=None)
            conn.row_factory = sqlite3.Row
            conn.execute("PRAGMA busy_timeout=30000")
            conn.execute("PRAGMA synchronous=NORMAL")
            self._local.conn = conn
        return conn

    def close(self) -> None:
        """Close this thread's connection (others close when their thread ends)."""
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None

    # -- paths ---------------------------------------------------------------------------
    def job_dir(self, job_id: str) -> Path:
        """The directory of one job's files. Raises ValueError for anything but a job id."""
        if not is_job_id(job_id):
            raise ValueError("not a job id")
        return self.jobs_dir / job_id

    def new_job_dir(self) -> tuple[str, Path]:
        """A fresh id and its (created, empty) directory, before the row exists."""
        job_id = new_job_id()
        path = self.job_dir(job_id)
        path.mkdir(parents=True)
        return job_id, path

    # -- writes --------------------------------------------------------------------------
    def create(self, job_id: str, kind: str, capacity: int) -> Job:
        """Insert a queued job unless ``capacity`` jobs are already unfinished (QueueFull)."""
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        conn = self._conn()
        conn.execute("BEGIN IMMEDIATE")
        try:
            (unfinished,) = conn.execute(
                "SELECT COUNT(*) FROM jobs WHERE status IN ('queued', 'running')"
            ).fetchone()
            if unfinished >= capacity:
                raise QueueFull(unfinished)
            conn.execute(
                "INSERT INTO jobs (id, kind, status, created_at) VALUES (?, ?, 'queued', ?)",
                (job_id, kind, time.time()),
            )
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        job = self.get(job_id)
        assert job is not None
        return job

    def claim_next(self) -> Job | None:
        """Move the oldest queued job to ``running`` (a new attempt) and return it."""
        conn = self._conn()
        conn.execute("BEGIN IMMEDIATE")
        try:
            row = conn.execute(
                "SELECT id FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1"
            ).fetchone()
            if row is not None:
                conn.execute(
                    "UPDATE jobs SET status = 'running', attempts = attempts + 1, started_at = ?,"
                    " stage = 'starting', progress = 0 WHERE id = ?",
                    (time.time(), row["id"]),
                )
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        return None if row is None else self.get(row["id"])

    def set_progress(self, job_id: str, attempt: int, stage: str, fraction: float) -> bool:
        """Record progress of the running attempt; False if that attempt no longer owns it."""
        fraction = min(max(float(fraction), 0.0), 1.0)
        cur = self._conn().execute(
            "UPDATE jobs SET stage = ?, progress = ? WHERE id = ? AND status = 'running'"
            " AND attempts = ?",
            (str(stage)[:100], fraction, job_id, attempt),
        )
        return cur.rowcount == 1

    def finish_done(
        self, job_id: str, attempt: int, summary: dict[str, Any], output_dir: str
    ) -> bool:
        """Mark the attempt done with its summary and the name of its output directory."""
        cur = self._conn().execute(
            "UPDATE jobs SET status = 'done', stage = 'done', progress = 1, finished_at = ?,"
            " summary = ?, output_dir = ? WHERE id = ? AND status = 'running' AND attempts = ?",
            (time.time(), json.dumps(summary), output_dir, job_id, attempt),
        )
        return cur.rowcount == 1

    def finish_failed(
        self, job_id: str, attempt: int, code: str, message: str, field: str | None = None
    ) -> bool:
        """Mark the attempt failed with a reason (``code``, human ``message``, input ``field``)."""
        cur = self._conn().execute(
            "UPDATE jobs SET status = 'failed', finished_at = ?, error_code = ?,"
            " error_message = ?, error_field = ? WHERE id = ? AND status = 'running'"
            " AND attempts = ?",
            (time.time(), code, message, field, job_id, attempt),
        )
        return cur.rowcount == 1

    def delete(self, job_id: str) -> bool:
        """Remove a job's files and then its row. False if there was no such job.

        The directory is first renamed out of the job's place (one atomic step), so that once
        the row is gone, and the API answers 404, no file of the job is left under its id; a
        download racing with the deletion gets a 404 for the missing file, not a partial one.
        """
        if not is_job_id(job_id):
            return False
        job_dir = self.job_dir(job_id)
        trash = self.jobs_dir / f".deleted-{job_id}-{secrets.token_hex(4)}"
        try:
            job_dir.rename(trash)
        except FileNotFoundError:
            trash = None
        cur = self._conn().execute("DELETE FROM jobs WHERE id = ?", (job_id,))
        if trash is not None:
            shutil.rmtree(trash, ignore_errors=True)
        return cur.rowcount == 1

    def recover(self, on_restart: str, max_attempts: int) -> tuple[int, int]:
        """After a restart: jobs left ``running`` are queued again or failed with a reason.

        A job is queued again when ``on_restart == "rerun"`` and it has had fewer than
        ``max_attempts`` runs. Returns (queued again, failed). Queued jobs stay queued.
        """
        conn = self._conn()
        conn.execute("BEGIN IMMEDIATE")
        try:
            rerun = 0
            if on_restart == "rerun":
                rerun = conn.execute(
                    "UPDATE jobs SET status = 'queued', stage = NULL, progress = 0,"
                    " note = 'interrupted by a service restart; queued again'"
                    " WHERE status = 'running' AND attempts < ?",
                    (max_attempts,),
                ).rowcount
            failed = conn.execute(
                "UPDATE jobs SET status = 'failed', finished_at = ?, error_code = 'interrupted',"
                " error_message = 'the service stopped while this job was running'"
                " || CASE WHEN attempts > 1 THEN ' (' || attempts || ' attempts)' ELSE '' END"
                " WHERE status = 'running'",
                (time.time(),),
            ).rowcount
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        return rerun, failed

    def purge_finished_before(self, cutoff: float) -> int:
        """Delete finished jobs (rows and files) that finished before Unix time ``cutoff``."""
        ids = [r["id"] for r in self._conn().execute(
            "SELECT id FROM jobs WHERE status IN ('done', 'failed') AND finished_at < ?",
            (cutoff,))]
        for job_id in ids:
            self.delete(job_id)
        return len(ids)

    def purge_kind(self, kind: str) -> int:
        """Delete every job of ``kind`` (rows and files); returns how many."""
        ids = [r["id"] for r in self._conn().execute("SELECT id FROM jobs WHERE kind = ?", (kind,))]
        for job_id in ids:
            self.delete(job_id)
        return len(ids)

    # -- reads ---------------------------------------------------------------------------
    def get(self, job_id: str) -> Job | None:
        if not is_job_id(job_id):
            return None
        row = self._conn().execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return None if row is None else _row_to_job(row)

    def counts(self) -> dict[str, int]:
        """Number of jobs per status (every status present, 0 when none)."""
        rows = self._conn().execute("SELECT status, COUNT(*) FROM jobs GROUP BY status")
        found = {status: n for status, n in rows}
        return {status: found.get(status, 0) for status in STATUSES}

    def recent_durations(self, limit: int = 20) -> list[float]:
        """Run times in seconds of the last ``limit`` finished jobs, newest first."""
        rows = self._conn().execute(
            "SELECT finished_at - started_at FROM jobs WHERE status = 'done'"
            " AND started_at IS NOT NULL ORDER BY finished_at DESC LIMIT ?",
            (limit,),
        )
        return [float(d) for (d,) in rows]
