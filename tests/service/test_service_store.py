"""The SQLite job store: ids, capacity, claim order, attempt ownership, recovery, deletion."""

from __future__ import annotations

import sqlite3
import threading

import pytest

from service.store import ID_PATTERN, JobStore, QueueFull, is_job_id, new_job_id


@pytest.fixture
def store(tmp_path) -> JobStore:
    return JobStore(tmp_path / "db.sqlite3", tmp_path / "jobs")


def _add(store: JobStore, capacity: int = 100, kind: str = "reconstruction") -> str:
    job_id, _ = store.new_job_dir()
    store.create(job_id, kind, capacity)
    return job_id


def test_ids_are_unguessable_and_path_safe():
    ids = {new_job_id() for _ in range(2000)}
    assert len(ids) == 2000
    assert all(ID_PATTERN.fullmatch(i) for i in ids)
    for bad in ["../../etc/passwd", "a" * 21, "a" * 23, "abc/def" + "x" * 15, "", "a" * 21 + "."]:
        assert not is_job_id(bad)


def test_job_dir_refuses_anything_but_an_id(store):
    with pytest.raises(ValueError):
        store.job_dir("../" + "a" * 19)
    assert store.job_dir("A" * 22).parent == store.jobs_dir


def test_wal_mode(store, tmp_path):
    conn = sqlite3.connect(tmp_path / "db.sqlite3")
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_claim_is_oldest_first_and_counts_attempts(store):
    ids = [_add(store) for _ in range(3)]
    claimed = [store.claim_next() for _ in range(3)]
    assert [j.id for j in claimed] == ids
    assert all(j.status == "running" and j.attempts == 1 for j in claimed)
    assert store.claim_next() is None
    assert store.counts() == {"queued": 0, "running": 3, "done": 0, "failed": 0}


def test_capacity_counts_queued_and_running(store):
    a = _add(store, capacity=2)
    _add(store, capacity=2)
    store.claim_next()
    with pytest.raises(QueueFull) as info:
        _add(store, capacity=2)
    assert info.value.unfinished == 2
    job = store.get(a)
    assert store.finish_done(a, job.attempts, {"timings": {}}, "attempt-1")
    _add(store, capacity=2)  # a finished job frees a place


def test_capacity_holds_under_concurrent_submits(store):
    """20 threads race for 5 places: exactly 5 get one (BEGIN IMMEDIATE serialises them)."""
    results = []
    lock = threading.Lock()

    def submit():
        local = JobStore(store.db_path, store.jobs_dir)
        try:
            _add(local, capacity=5)
            outcome = "ok"
        except QueueFull:
            outcome = "full"
        with lock:
            results.append(outcome)

    threads = [threading.Thread(target=submit) for _ in range(20)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results.count("ok") == 5 and results.count("full") == 15
    assert store.counts()["queued"] == 5


def test_only_the_owning_attempt_may_write(store):
    job_id = _add(store)
    first = store.claim_next()
    store.recover("rerun", max_attempts=3)  # as after a restart: queued again
    second = store.claim_next()
    assert (first.attempts, second.attempts) == (1, 2)
    assert not store.set_progress(job_id, 1, "stale", 0.9)
    assert not store.finish_done(job_id, 1, {}, "attempt-1")
    assert store.set_progress(job_id, 2, "fit", 0.25)
    job = store.get(job_id)
    assert (job.stage, job.progress) == ("fit", 0.25)
    assert store.finish_failed(job_id, 2, "fit_failed", "diverged", "options.x")
    assert not store.finish_done(job_id, 2, {}, "attempt-2")  # already finished
    job = store.get(job_id)
    assert (job.status, job.error_code, job.error_field) == ("failed", "fit_failed", "options.x")


def test_progress_is_clamped(store):
    job_id = _add(store)
    job = store.claim_next()
    store.set_progress(job_id, job.attempts, "x", 7.0)
    assert store.get(job_id).progress == 1.0
    store.set_progress(job_id, job.attempts, "x", -1.0)
    assert store.get(job_id).progress == 0.0


def test_recover_rerun_then_fail_after_max_attempts(store):
    queued = _add(store)
    running = _add(store)
    store.claim_next()  # 'queued' was first: claim it, then finish it
    store.finish_done(queued, 1, {}, "attempt-1")
    store.claim_next()  # 'running' now runs (attempt 1)
    assert store.recover("rerun", max_attempts=2) == (1, 0)
    job = store.get(running)
    assert job.status == "queued" and "restart" in job.note
    store.claim_next()  # attempt 2
    assert store.recover("rerun", max_attempts=2) == (0, 1)
    job = store.get(running)
    assert job.status == "failed" and job.error_code == "interrupted"
    assert "2 attempts" in job.error_message
    assert store.get(queued).status == "done"  # finished jobs are untouched


def test_recover_fail_policy_and_queued_jobs_stay(store):
    running = _add(store)
    waiting = _add(store)
    store.claim_next()
    assert store.recover("fail", max_attempts=5) == (0, 1)
    assert store.get(running).status == "failed"
    assert store.get(waiting).status == "queued"


def test_delete_removes_row_and_files(store):
    job_id = _add(store)
    (store.job_dir(job_id) / "input").mkdir()
    (store.job_dir(job_id) / "input" / "x").write_text("1")
    assert store.delete(job_id)
    assert store.get(job_id) is None
    assert not store.job_dir(job_id).exists()
    assert not store.delete(job_id)
    assert not store.delete("../../etc/passwd")


def test_kind_is_checked(store):
    job_id, _ = store.new_job_dir()
    with pytest.raises(ValueError, match="kind"):
        store.create(job_id, "mining", 10)


def test_purge_kind_removes_only_that_kind(store):
    keep = _add(store)
    gone = [_add(store, kind="plausibility") for _ in range(2)]
    assert store.purge_kind("plausibility") == 2
    assert store.get(keep) is not None
    assert all(store.get(g) is None and not store.job_dir(g).exists() for g in gone)


def test_progress_writes_are_throttled(monkeypatch):
    from service import worker

    clock = {"t": 100.0}
    monkeypatch.setattr(worker.time, "monotonic", lambda: clock["t"])
    written = []
    progress = worker._throttled(lambda stage, f: written.append((stage, f)))
    for i in range(50):  # 50 calls within 0.049 s of one stage: one write
        progress("fit", i / 100)
        clock["t"] += 0.001
    progress("export", 0.9)  # a new stage is always written
    clock["t"] += worker.PROGRESS_EVERY_S
    progress("export", 0.95)  # and the same stage again after the interval
    assert written == [("fit", 0.0), ("export", 0.9), ("export", 0.95)]


def test_a_deleted_jobs_files_are_gone_before_its_row(store, monkeypatch):
    """Whoever sees the row vanish (the API's 404) must not find the job's files after it."""
    job_id = _add(store)
    (store.job_dir(job_id) / "input").mkdir()
    (store.job_dir(job_id) / "input" / "x").write_text("1" * 100_000)
    seen = []
    real_conn = store._conn

    class Watch:
        def __init__(self, conn):
            self.conn = conn

        def execute(self, sql, *args):
            if sql.startswith("DELETE"):
                seen.append(store.job_dir(job_id).exists())
            return self.conn.execute(sql, *args)

    monkeypatch.setattr(store, "_conn", lambda: Watch(real_conn()))
    assert store.delete(job_id)
    assert seen == [False]
    monkeypatch.undo()
    assert store.get(job_id) is None
    assert not any(store.jobs_dir.iterdir())


def test_a_deletion_cut_short_is_swept_when_the_store_opens(tmp_path):
    jobs = tmp_path / "jobs"
    (jobs / ".deleted-abc-0000" / "input").mkdir(parents=True)
    (jobs / ".deleted-abc-0000" / "input" / "x").write_text("1")
    JobStore(tmp_path / "db.sqlite3", jobs)
    assert not any(jobs.iterdir())
