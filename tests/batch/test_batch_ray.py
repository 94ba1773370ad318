"""``holoscene batch`` on a real Ray, everything on 127.0.0.1: the embedded default (one input
malformed), the resume, a worker killed mid-input, and a two-node cluster joined by address.

Each run is the command in a subprocess, as a user runs it, on the bundled standing example with
Stage I only and no physics check (about 10 s per input here). About 2-3 minutes in all.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[batch]')")

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "standing.json"
FAST = ["--no-check", "--stage1-only"]
#: Ray replaces a loopback node address by the machine's routable one (resolve_ip_for_localhost);
#: the nodes of this test stay on 127.0.0.1, so the worker node's `ray start` keeps it as given.
WORKER_NODE = ("import sys, ray._private.services as s; s.resolve_ip_for_localhost = lambda host: host; "
               "from ray.scripts.scripts import main; sys.argv[0] = 'ray'; main()")


def _env(**extra: str) -> dict:
    return {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", **extra}


def _batch(*args: str, env: dict | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "holoscene.cli", "batch", *args], capture_output=True, check=False,
                          text=True, timeout=timeout, env=env or _env(), cwd=ROOT)


def _summary(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "summary.jsonl").read_text().splitlines()]


def _inputs(folder: Path, good: list[str], bad: list[str] = ()) -> Path:
    folder.mkdir(parents=True)
    for name in good:
        shutil.copy(EXAMPLE, folder / f"{name}.json")
    for name in bad:
        (folder / f"{name}.json").write_text('{"image_size": [640, 480], "people": [{"format": "coco17", '
                                            '"keypoints": [[1, 2]]}]}')
    return folder


def test_embedded_ray_a_malformed_input_resume_and_retry(tmp_path):
    inputs = _inputs(tmp_path / "in", ["a", "b"], ["bad"])
    out = tmp_path / "out"
    first = _batch(str(inputs), "--out", str(out), "--workers", "2", *FAST)
    assert first.returncode == 1, first.stderr  # some input failed; the run itself went through
    assert "2 done, 1 failed, 0 complete before" in first.stdout
    assert "done 2, failed 1, running 0" in first.stderr  # the progress line's last state
    lines = {line["id"]: line for line in _summary(out)}
    assert sorted(lines) == ["a", "b", "bad"] and len(_summary(out)) == 3
    cli = subprocess.run([sys.executable, "-m", "holoscene.cli", "reconstruct", "--detections",
                          str(inputs / "bad.json"), "--out", str(tmp_path / "cli")], capture_output=True, check=False,
                         text=True, cwd=ROOT)
    assert cli.returncode == 2
    assert lines["bad"]["status"] == "failed" and lines["bad"]["error"]["code"] == "invalid_input"
    assert cli.stderr.strip().splitlines()[-1] == f"error: {lines['bad']['error']['message']}"
    field = lines["bad"]["error"]["field"]
    assert field.startswith("people[0]") and lines["bad"]["error"]["message"].startswith(f"{field}: ")
    for name in ("a", "b"):
        assert lines[name]["status"] == "done" and lines[name]["error"] is None
        # the work's own time, not zero: a Stage I fit took 0.9-0.95 s on the fastest machine seen
        # (2026-12-24, where "> 1.0" failed once), several seconds on slower ones
        assert lines[name]["plausible"] is None and lines[name]["seconds"] > 0.2
        assert sorted(p.name for p in (out / name).iterdir()) == ["batch.json", "overlay.png", "result.json",
                                                                   "scene.glb"]
    result_a, result_b = (json.loads((out / n / "result.json").read_text()) for n in ("a", "b"))
    assert result_a["camera"] == result_b["camera"]  # the same input on two actors: the same numbers
    assert result_a["people"][0]["keypoints3d"] == result_b["people"][0]["keypoints3d"]
    assert result_a["people"][0]["mean_keypoint_error_px"] < 20.0
    workers = {json.loads((out / n / "batch.json").read_text())["worker"]["pid"] for n in ("a", "b")}
    assert len(workers) == 2 and not (out / ".partial").exists()

    stamp = (out / "a" / "batch.json").stat().st_mtime_ns
    again = _batch(str(inputs), "--out", str(out), *FAST)  # nothing to do: Ray is not even started
    assert again.returncode == 1 and "0 done, 0 failed, 2 complete before, 1 failed before" in again.stdout
    assert "on 0 worker(s), 0 node(s)" in again.stdout and len(_summary(out)) == 3

    shutil.copy(EXAMPLE, inputs / "bad.json")  # fixed: only --retry-failed runs it, once
    retry = subprocess.Popen([sys.executable, "-m", "holoscene.cli", "batch", str(inputs), "--out", str(out),
                              "--retry-failed", "--workers", "1", *FAST], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=_env(), cwd=ROOT)
    killed = _kill_worker_mid_input(out)
    stdout, stderr = retry.communicate(timeout=300)
    assert retry.returncode == 0, stderr
    assert "1 done, 0 failed, 2 complete before, 0 failed before" in stdout
    assert killed and "died on bad" in stderr  # restarted by Ray, the input started again
    assert [line["status"] for line in _summary(out) if line["id"] == "bad"] == ["failed", "done"]
    assert len(_summary(out)) == 4 and (out / "a" / "batch.json").stat().st_mtime_ns == stamp
    assert json.loads((out / "bad" / "batch.json").read_text())["worker"]["pid"] != killed


def _kill_worker_mid_input(out: Path, timeout: float = 120) -> int | None:
    """Kill (SIGKILL) the actor process of this test's batch once it writes an input; its pid."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        partial = list(out.glob(".partial/*"))  # run_job creates it at the start of an input
        if partial:
            found = subprocess.run(["pgrep", "-f", "ray::ReconstructWorker.run"], capture_output=True,
                                   text=True, check=False)
            pids = [int(p) for p in found.stdout.split()]
            if pids:
                os.kill(pids[0], signal.SIGKILL)
                return pids[0]
        time.sleep(0.2)
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_node(cmd: list[str], env: dict, log: Path) -> subprocess.Popen:
    """``ray start ... --block`` in a process group of its own; returns once the node is up."""
    handle = log.open("w")
    proc = subprocess.Popen(cmd, stdout=handle, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    deadline = time.monotonic() + 120
    while "Ray runtime started" not in log.read_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"ray start failed: {log.read_text()[-2000:]}")
        time.sleep(0.5)
    return proc


def _stop_node(proc: subprocess.Popen) -> None:
    """Stop the node's whole process group (its raylet, workers and, on the head, the GCS)."""
    for sig, wait in ((signal.SIGTERM, 15), (signal.SIGKILL, 10)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(wait)
        except subprocess.TimeoutExpired:
            continue
        try:  # the leader is gone; its group's daemons may linger a moment
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        return


@pytest.fixture
def two_node_cluster(tmp_path):
    """A head and a second node of one CPU each, both on 127.0.0.1: yields the head's address."""
    port = _free_port()
    loopback = _env(RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0")
    temp = Path(tempfile.mkdtemp(prefix="hs-ray-", dir="/tmp"))  # short: Ray's socket paths
    nodes = []
    try:
        nodes.append(_start_node(["ray", "start", "--head", "--block", "--port", str(port), "--node-ip-address",
                                  "127.0.0.1", "--num-cpus", "1", "--include-dashboard=false",
                                  "--disable-usage-stats", "--temp-dir", str(temp)], loopback, tmp_path / "head.log"))
        nodes.append(_start_node([sys.executable, "-c", WORKER_NODE, "start", "--block", "--address",
                                  f"127.0.0.1:{port}", "--node-ip-address", "127.0.0.1", "--num-cpus", "1",
                                  "--disable-usage-stats"], _env(), tmp_path / "worker.log"))
        yield f"127.0.0.1:{port}"
    finally:
        for node in reversed(nodes):
            _stop_node(node)
        shutil.rmtree(temp, ignore_errors=True)


def test_a_two_node_cluster_joined_by_address(tmp_path, two_node_cluster):
    inputs = _inputs(tmp_path / "in", ["p", "q", "r"])
    out = tmp_path / "out"
    run = _batch(str(inputs), "--out", str(out), "--ray-address", two_node_cluster, *FAST)
    assert run.returncode == 0, run.stderr
    assert "3 done, 0 failed" in run.stdout and "on 2 worker(s), 2 node(s)" in run.stdout  # 1 CPU a node
    nodes = {json.loads((out / n / "batch.json").read_text())["worker"]["node_id"] for n in ("p", "q", "r")}
    assert len(nodes) == 2  # both nodes reconstructed (an actor loads its models before a second input ends)
    assert [line["status"] for line in _summary(out)] == ["done", "done", "done"]
