"""Against a real uvicorn on 127.0.0.1 (a subprocess on a free port): 50 concurrent
submissions, a crash and restart mid-job, a schemathesis fuzz run of the OpenAPI schema, and
the viewer page in headless Chromium."""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import pytest
from PIL import Image
from svc_helpers import DETECTIONS, HERE, ROOT, free_port

API = "/v1/reconstructions"


def post_job(url: str, options: dict, timeout: float = 60.0) -> httpx.Response:
    files = {"detections": ("d.json", json.dumps(DETECTIONS), "application/json")}
    return httpx.post(url + API, files=files, data={"options": json.dumps(options)},
                      timeout=timeout)


def poll_until_finished(url: str, job_id: str, timeout: float = 90.0) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        r = httpx.get(f"{url}{API}/{job_id}", timeout=10)
        assert r.status_code == 200, r.text
        if r.json()["status"] in ("done", "failed"):
            return r.json()
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} did not finish")


def test_fifty_concurrent_submissions_none_lost(server_factory):
    server = server_factory(workers=2, max_queue=10)
    server.start()
    with ThreadPoolExecutor(max_workers=50) as pool:
        responses = list(pool.map(lambda i: post_job(server.url, {"sleep_s": 0.3, "n": i}),
                                  range(50)))
    codes = [r.status_code for r in responses]
    assert set(codes) <= {202, 503}, codes
    accepted = [r.json()["id"] for r in responses if r.status_code == 202]
    refused = [r for r in responses if r.status_code == 503]
    assert 12 <= len(accepted) <= 50  # at least capacity (2 running + 10 queued) got in
    for r in refused:
        assert r.json()["error"]["code"] == "queue_full"
        assert int(r.headers["retry-after"]) >= 1
    assert len(set(accepted)) == len(accepted)
    finals = [poll_until_finished(server.url, job_id) for job_id in accepted]
    assert [f["status"] for f in finals] == ["done"] * len(accepted)
    # each job ran its own request: the result echoes the submission's options
    for i, response in enumerate(responses):
        if response.status_code == 202:
            result = httpx.get(f"{server.url}{API}/{response.json()['id']}/result").json()
            assert result["options"]["n"] == i
    counts = httpx.get(server.url + "/readyz").json()["jobs"]
    assert counts == {"queued": 0, "running": 0, "done": len(accepted), "failed": 0}


def test_holoscene_serve_starts_the_service(server_factory):
    server = server_factory(via_cli=True, workers=1)
    server.start()
    assert httpx.get(server.url + "/healthz").json()["status"] == "ok"
    ready = httpx.get(server.url + "/readyz").json()
    assert ready["ready"] and len(ready["workers"]) == 1  # --workers absent: HOLOSCENE_WORKERS
    r = post_job(server.url, {})
    assert r.status_code == 202
    assert poll_until_finished(server.url, r.json()["id"])["status"] == "done"
    server.stop()  # SIGTERM: uvicorn shuts the app down, then re-raises the signal
    assert "Application shutdown complete" in server.log.read_text()


def _gone(pid: int, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_crash_and_restart_mid_job(server_factory, tmp_path):
    data = tmp_path / "shared"
    first = server_factory(data_dir=data, workers=1)
    first.start()
    running = post_job(first.url, {"sleep_s": 2.0}).json()["id"]
    queued = post_job(first.url, {"sleep_s": 0.1}).json()["id"]
    end = time.monotonic() + 30
    while httpx.get(f"{first.url}{API}/{running}").json()["status"] != "running":
        assert time.monotonic() < end
        time.sleep(0.05)
    worker_pid = httpx.get(first.url + "/readyz").json()["workers"][0]["pid"]
    first.kill()  # SIGKILL: no shutdown code runs
    assert _gone(worker_pid), "the orphaned worker did not exit with its server"

    second = server_factory(data_dir=data, workers=1)
    second.start()
    body = poll_until_finished(second.url, running)
    assert body["status"] == "done" and body["attempts"] == 2
    assert "restart" in body["note"]
    assert httpx.get(f"{second.url}{API}/{running}/scene.glb").content[:4] == b"glTF"
    assert poll_until_finished(second.url, queued)["status"] == "done"


def test_openapi_fuzz_finds_no_server_error(server_factory, tmp_path):
    server = server_factory(workers=1, max_queue=100000)
    server.start()
    job_ids = [post_job(server.url, {}).json()["id"] for _ in range(2)]
    for job_id in job_ids:
        assert poll_until_finished(server.url, job_id)["status"] == "done"
    config = tmp_path / "schemathesis.toml"
    config.write_text(
        f'[parameters]\njob_id = "{job_ids[0]}"\n\n'
        f'[[operations]]\ninclude-operation-id = "deleteReconstruction"\n'
        f'parameters = {{ job_id = "{job_ids[1]}" }}\n'
    )
    st = shutil.which("st") or shutil.which("schemathesis")
    assert st, "schemathesis is not installed (pip install -e '.[dev]')"
    out = subprocess.run(
        [st, "--config-file", str(config), "run", server.url + "/openapi.json",
         "--checks", "not_a_server_error", "--max-examples", "12", "--seed", "20261212",
         "--phases", "examples,coverage,fuzzing,stateful", "--no-shrink",
         "--request-timeout", "30", "--workers", "1"],
        check=False, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "passed" in out.stdout
    assert "Traceback" not in server.log.read_text()


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                  "--disable-quic", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--window-size=1000,700",
                  "--virtual-time-budget=20000"]


def test_viewer_renders_in_headless_chromium(server_factory, tmp_path):
    browser = _chromium()
    if browser is None:
        if os.environ.get("CI"):
            pytest.fail("Debian chromium is missing: run scripts/setup.sh as root")
        pytest.skip("chromium not installed (scripts/setup.sh installs it as root)")
    server = server_factory(workers=1)
    server.start()
    job_id = post_job(server.url, {"sink": 0.12}).json()["id"]
    assert poll_until_finished(server.url, job_id)["status"] == "done"
    url = f"{server.url}{API}/{job_id}/viewer"
    flags = [*CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]

    dom = subprocess.run([browser, *flags, "--dump-dom", url], check=False, capture_output=True,
                         text=True, timeout=120).stdout
    assert 'data-state="ready"' in dom, dom[-2000:]
    assert 'data-meshes="2"' in dom and 'data-marks="1"' in dom
    assert "penetration 120.0 mm: body / object:chair_0" in dom  # the report, beside the scene

    shot = tmp_path / "viewer.png"
    print("screenshot:", shot)
    subprocess.run([browser, *flags, f"--screenshot={shot}", url], capture_output=True,
                   timeout=120, check=True)
    img = np.asarray(Image.open(io.BytesIO(shot.read_bytes())).convert("RGB")).astype(int)
    canvas = img[:, :600]  # the 3D view (the report panel is on the right)
    assert canvas.std() > 20, "the 3D view is blank"
    red = (canvas[..., 0] > 200) & (canvas[..., 1] < 80) & (canvas[..., 2] < 80)
    skin = (abs(canvas[..., 0] - 230) < 40) & (abs(canvas[..., 1] - 160) < 40) & (canvas[..., 2] < 160)
    assert red.sum() > 200, "no penetration marker drawn"
    assert skin.sum() > 2000, "the body mesh is not drawn"


def test_a_second_server_on_the_same_data_folder_says_so_in_one_line(server_factory):
    first = server_factory(via_cli=True, workers=1)
    first.start()
    env = {**os.environ, **first.env, "HOLOSCENE_DATA_DIR": str(first.data_dir),
           "PYTHONPATH": os.pathsep.join([str(ROOT), str(HERE)])}
    second = subprocess.run([sys.executable, "-m", "holoscene.cli", "serve", "--host", "127.0.0.1",
                             "--port", str(free_port())], cwd=ROOT, env=env, capture_output=True,
                            text=True, timeout=120, check=False)
    assert second.returncode == 1
    assert second.stdout == ""
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("DataDirInUse: another server process uses")
    assert httpx.get(first.url + "/healthz").status_code == 200  # the first one still serves


def test_docs_page_lists_the_routes_in_headless_chromium(server_factory, tmp_path):
    browser = _chromium()
    if browser is None:
        if os.environ.get("CI"):
            pytest.fail("Debian chromium is missing: run scripts/setup.sh as root")
        pytest.skip("chromium not installed (scripts/setup.sh installs it as root)")
    server = server_factory(workers=1)
    server.start()
    flags = [*CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run([browser, *flags, "--dump-dom", f"{server.url}/docs"], check=False,
                         capture_output=True, text=True, timeout=120).stdout
    assert 'class="swagger-ui' in dom, dom[-2000:]  # Swagger UI ran and rendered the schema
    listed = set(re.findall(r'data-path="([^"]*)"', dom))
    schema = set(httpx.get(server.url + "/openapi.json").json()["paths"])
    assert listed == schema and "/v1/reconstructions" in listed  # every route, from the schema
    assert "Submit a reconstruction job" in dom
