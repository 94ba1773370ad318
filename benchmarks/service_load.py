"""Throughput and latency of the HTTP service against a real uvicorn on 127.0.0.1.

    python benchmarks/service_load.py                 # real pipeline, 2 workers, 6 jobs
    python benchmarks/service_load.py --quick         # the tests' millisecond task: overhead only
    python benchmarks/service_load.py --url http://127.0.0.1:8000   # an already running server

Prints one table: request latency percentiles for the cheap routes under concurrency, the
submission latency (validation + store), the 503 answer of a full queue, and per-job
submit-to-done latency with the job throughput.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
from machine_info import machine_line

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "standing.json"
QUICK_TASKS = {"HOLOSCENE_RECONSTRUCT_TASK": "svc_tasks:quick_reconstruct",
               "HOLOSCENE_VALIDATE_TASK": "svc_tasks:validate",
               "HOLOSCENE_WARM_TASK": "svc_tasks:warm"}


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_server(workers: int, max_queue: int, quick: bool,
                 data_dir: str) -> tuple[subprocess.Popen, str]:
    port = free_port()
    env = {**os.environ, "HOLOSCENE_DATA_DIR": data_dir,
           "HOLOSCENE_WORKERS": str(workers), "HOLOSCENE_MAX_QUEUE": str(max_queue),
           "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests" / "service")])}
    if quick:
        env.update(QUICK_TASKS)
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "--factory", "service.app:create_app", "--host",
         "127.0.0.1", "--port", str(port), "--log-level", "warning"],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    end = time.monotonic() + 300
    while time.monotonic() < end:
        try:
            if httpx.get(url + "/readyz", timeout=2).status_code == 200:
                return proc, url
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    proc.kill()
    raise SystemExit("the server did not become ready")


def timed(fn) -> tuple[float, httpx.Response]:
    t0 = time.perf_counter()
    response = fn()
    return (time.perf_counter() - t0) * 1000.0, response


def hammer(fn, n: int, concurrency: int) -> tuple[list[float], list[int], float]:
    """Run ``fn`` n times from ``concurrency`` threads: (latencies ms, statuses, wall seconds)."""
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=concurrency) as pool:
        results = list(pool.map(lambda _: timed(fn), range(n)))
    wall = time.perf_counter() - t0
    return [r[0] for r in results], [r[1].status_code for r in results], wall


def pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(round(q / 100 * (len(ordered) - 1)), len(ordered) - 1)]


def row(name: str, latencies: list[float], rate: float, note: str = "") -> str:
    return (f"{name:<34} {len(latencies):>5} {pct(latencies, 50):>9.1f} {pct(latencies, 95):>9.1f}"
            f" {pct(latencies, 99):>9.1f} {max(latencies):>9.1f} {rate:>9.2f}  {note}")


def submit(url: str, client: httpx.Client, options: dict) -> httpx.Response:
    files = {"detections": ("d.json", EXAMPLE.read_bytes(), "application/json")}
    return client.post(url + "/v1/reconstructions", files=files,
                       data={"options": json.dumps(options)}, timeout=60)


def run_jobs(url: str, client: httpx.Client, jobs: int) -> tuple[list[float], float, int]:
    """Submit ``jobs`` at once (retrying 503s after Retry-After); submit-to-done latencies."""
    t0 = time.perf_counter()
    pending: dict[str, float] = {}
    todo, retries = jobs, 0
    done_ms: list[float] = []
    while todo or pending:
        while todo:
            r = submit(url, client, {})
            if r.status_code == 503:
                retries += 1
                break
            r.raise_for_status()
            pending[r.json()["id"]] = time.perf_counter()
            todo -= 1
        for job_id, started in list(pending.items()):
            body = client.get(f"{url}/v1/reconstructions/{job_id}").json()
            if body["status"] in ("done", "failed"):
                if body["status"] != "done":
                    raise SystemExit(f"job failed: {body['error']}")
                done_ms.append((time.perf_counter() - started) * 1000.0)
                del pending[job_id]
        time.sleep(0.1)
    return done_ms, time.perf_counter() - t0, retries


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", help="benchmark this server instead of starting one")
    parser.add_argument("--quick", action="store_true", help="the tests' millisecond task")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--jobs", type=int, default=6, help="jobs for the throughput part")
    parser.add_argument("--requests", type=int, default=1000, help="requests per cheap route")
    parser.add_argument("--concurrency", type=int, default=16)
    args = parser.parse_args()

    proc = None
    url = args.url
    data_dir = tempfile.mkdtemp(prefix="holoscene-bench-")
    if url is None:
        proc, url = start_server(args.workers, max(args.jobs, 4), args.quick, data_dir)
    try:
        client = httpx.Client(limits=httpx.Limits(max_connections=args.concurrency * 2))
        job_id = submit(url, client, {}).json()["id"]
        while client.get(f"{url}/v1/reconstructions/{job_id}").json()["status"] not in (
                "done", "failed"):
            time.sleep(0.1)
        print(machine_line())
        print(f"server {url}; workers {args.workers}; task "
              f"{'quick (tests)' if args.quick else 'real pipeline'}; {os.cpu_count()} CPUs")
        print(f"{'measurement':<34} {'n':>5} {'p50 ms':>9} {'p95 ms':>9} {'p99 ms':>9}"
              f" {'max ms':>9} {'per s':>9}")
        c = args.concurrency
        for name, path in [("GET /healthz", "/healthz"),
                           ("GET /v1/reconstructions/{id}", f"/v1/reconstructions/{job_id}"),
                           ("GET .../result", f"/v1/reconstructions/{job_id}/result")]:
            lat, codes, wall = hammer(lambda p=path: client.get(url + p), args.requests, c)
            assert set(codes) == {200}, set(codes)
            print(row(f"{name} (c={c})", lat, len(lat) / wall))
        jobs_ms, jobs_wall, retries = run_jobs(url, client, args.jobs)
        print(row(f"job submit -> done ({args.jobs} at once)", jobs_ms, len(jobs_ms) / jobs_wall,
                  f"{retries} x 503 retried" if retries else ""))
        lat, codes, wall = hammer(lambda: submit(url, client, {}), 3 * args.jobs, 4)
        accepted = [x for x, code in zip(lat, codes) if code == 202]
        refused = [x for x, code in zip(lat, codes) if code == 503]
        if accepted:
            print(row("POST -> 202 (validate + store)", accepted, len(accepted) / wall))
        if refused:
            print(row("POST -> 503 (queue full)", refused, len(refused) / wall))
        print(f"median job {statistics.median(jobs_ms) / 1000:.2f} s; throughput "
              f"{len(jobs_ms) / jobs_wall * 60:.1f} jobs/min")
    finally:
        if proc is not None:
            proc.send_signal(signal.SIGTERM)
            proc.wait(30)
        shutil.rmtree(data_dir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
