"""End to end: a real uvicorn with the real pipeline (``holoscene.pipeline.run_job``, the Anny
body, the built-in detectors) and the real physics check; no test tasks."""

from __future__ import annotations

import io
import json
import os
import subprocess
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
import trimesh
from PIL import Image
from svc_helpers import ROOT, Server
from test_service_server import CHROMIUM_FLAGS, _chromium

import physics_check as pc

API = "/v1/reconstructions"
EXAMPLE = ROOT / "examples" / "standing.json"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server({"HOLOSCENE_WORKERS": "2", "HOLOSCENE_MAX_QUEUE": "4",
                  "HOLOSCENE_JOB_TIME_LIMIT_S": "240"}, tmp_path_factory.mktemp("e2e"))
    srv.start(timeout=180)
    yield srv
    srv.stop()


def _photo() -> bytes:
    from skimage import data

    out = io.BytesIO()
    Image.fromarray(data.astronaut()).save(out, format="JPEG", quality=90)
    return out.getvalue()


def _finish(url: str, job_id: str, timeout: float = 240.0) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        body = httpx.get(f"{url}{API}/{job_id}", timeout=10).json()
        if body["status"] in ("done", "failed"):
            return body
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} did not finish")


@pytest.fixture(scope="module")
def jobs(server) -> dict[str, dict]:
    """Two real jobs submitted together (one per worker): detections, and a photo alone."""
    detections = EXAMPLE.read_bytes()
    r1 = httpx.post(server.url + API, files={"detections": ("d.json", detections)}, timeout=30)
    r2 = httpx.post(server.url + API, files={"image": ("p.jpg", _photo())}, timeout=30)
    assert (r1.status_code, r2.status_code) == (202, 202), (r1.text, r2.text)
    return {"detections": _finish(server.url, r1.json()["id"]),
            "photo": _finish(server.url, r2.json()["id"])}


def test_workers_warmed_the_body_model(server):
    body = httpx.get(server.url + "/readyz").json()
    assert body["ready"] and len(body["workers"]) == 2
    assert all(w["warm_error"] is None and w["warm_s"] > 0.5 for w in body["workers"])


def test_detections_job_runs_the_real_fit(server, jobs):
    job = jobs["detections"]
    assert job["status"] == "done", job
    assert job["timings"]["body_fit"] > 0.1 and job["attempts"] == 1
    result = httpx.get(f"{server.url}{API}/{job['id']}/result").json()
    person = result["people"][0]
    assert person["status"] == "fitted"
    assert person["mean_keypoint_error_px"] < 25  # a standing body fitted to its keypoints
    overlay = httpx.get(f"{server.url}{API}/{job['id']}/overlay.png")
    example = json.loads(EXAMPLE.read_text())
    width, height = Image.open(io.BytesIO(overlay.content)).size
    assert height == example["image_size"][1] and width >= example["image_size"][0]  # + the top view


def test_scene_glb_follows_the_physics_contract(server, jobs):
    glb = httpx.get(f"{server.url}{API}/{jobs['detections']['id']}/scene.glb").content
    scene = pc.load_glb(glb, floor_y=-10.0)
    body = next(m for m in scene.meshes if m.name == "body")
    assert body.role == "body" and len(body.vertices) > 1000
    height = float(np.ptp(body.world_vertices()[:, 1]))
    assert 1.2 < height < 2.1  # metres, +y up


def test_photo_alone_runs_the_built_in_detectors(server, jobs):
    job = jobs["photo"]
    assert job["status"] == "done", job
    assert job["timings"]["detections"] > 0
    result = httpx.get(f"{server.url}{API}/{job['id']}/result").json()
    assert any(p["status"] == "fitted" for p in result["people"])
    overlay = Image.open(io.BytesIO(httpx.get(f"{server.url}{API}/{job['id']}/overlay.png").content))
    assert overlay.size[1] == 512 and overlay.size[0] >= 512  # the astronaut photo, + the top view


def test_the_job_carries_the_physics_report(server, jobs):
    base = f"{server.url}{API}/{jobs['detections']['id']}"
    r = httpx.get(f"{base}/report")
    assert r.status_code == 200, r.text
    report = r.json()
    assert {"plausible", "max_penetration_mm", "pairs", "body_supported", "objects_stable",
            "reasons", "floor_y"} <= set(report)
    assert "body" in [m["name"] for m in report["meshes"]]
    picture = httpx.get(f"{base}/check.png")
    assert picture.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(picture.content)).size[0] > 100


def test_pipeline_validation_errors_name_the_field(server):
    files = {"detections": ("d.json", EXAMPLE.read_bytes())}
    r = httpx.post(server.url + API, files=files, data={"options": '{"bogus": 1}'})
    assert r.status_code == 422 and r.json()["error"]["field"] == "options.bogus"
    r = httpx.post(server.url + API, files=files, data={"options": '{"camera_from_lines": "yes"}'})
    assert r.status_code == 422 and r.json()["error"]["field"] == "options.camera_from_lines"
    scored = json.loads(EXAMPLE.read_text())
    scored["people"][0]["scores"] = {"movenet": 2.0}
    r = httpx.post(server.url + API, files={"detections": ("d.json", json.dumps(scored))})
    assert r.status_code == 422, r.text
    assert r.json()["error"]["field"].endswith("people[0].scores.movenet")
    bad = json.loads(EXAMPLE.read_text())
    bad["people"][0]["keypoints"] = bad["people"][0]["keypoints"][:5]
    r = httpx.post(server.url + API, files={"detections": ("d.json", json.dumps(bad))})
    assert r.status_code == 422, r.text
    assert r.json()["error"]["field"].startswith("detections.people[0]")
    named = json.loads(EXAMPLE.read_text())
    named["objects"] = [{"category": "chair", "bbox": [10, 10, 60, 80], "source": ["nanodet-coco"]}]  # a name, not a list
    r = httpx.post(server.url + API, files={"detections": ("d.json", json.dumps(named))})
    assert r.status_code == 422 and r.json()["error"]["field"] == "detections.objects[0].source", r.text
    bad = {**json.loads(EXAMPLE.read_text()), "camera_tilt": {"pitch": 15, "roll": 0}}  # degrees, not radians
    r = httpx.post(server.url + API, files={"detections": ("d.json", json.dumps(bad))})
    assert r.status_code == 422 and r.json()["error"]["field"] == "detections.camera_tilt.pitch", r.text
    assert "radians" in r.json()["error"]["message"]
    r = httpx.post(server.url + API, files={"detections": ("d.json", EXAMPLE.read_bytes())},
                   data={"options": '{"camera_tilt": {"pitch": 0.2}}'})
    assert r.status_code == 422 and r.json()["error"]["field"] == "options.camera_tilt.roll", r.text


def test_camera_field_reaches_the_real_validation(server):
    doc = json.loads(EXAMPLE.read_text())
    del doc["camera"]
    files = {"detections": ("d.json", json.dumps(doc))}
    r = httpx.post(server.url + API, files=files, data={"camera": '{"fx": 900, "fy": 900}'})
    assert r.status_code == 422 and r.json()["error"]["field"] == "camera.cx", r.text
    r = httpx.post(server.url + API, files={"detections": ("d.json", EXAMPLE.read_bytes())},
                   data={"camera": '{"fx": 900, "fy": 900, "cx": 640, "cy": 360}'})
    assert r.status_code == 422 and r.json()["error"]["field"] == "camera"  # given twice
    r = httpx.post(server.url + API, files={"image": ("p.jpg", _photo())},
                   data={"camera": '{"fx": 900, "fy": 900, "cx": 256, "cy": 256}'})
    assert r.status_code == 422 and r.json()["error"]["field"] == "camera"


def test_plausibility_of_the_reconstructed_scene(server, jobs):
    glb = httpx.get(f"{server.url}{API}/{jobs['detections']['id']}/scene.glb").content
    config = json.dumps({"body_decomposition": "hull", "simulate": False})
    r = httpx.post(server.url + "/v1/plausibility", files={"scene": ("s.glb", glb)},
                   data={"floor_y": "-5", "config": config}, timeout=120)
    assert r.status_code == 200, r.text
    report = r.json()
    assert report["max_penetration_mm"] == 0.0 and report["floor_y"] == -5.0
    assert [m["name"] for m in report["meshes"]] == ["body"]


def test_viewer_renders_the_real_body(server, jobs, tmp_path):
    browser = _chromium()
    if browser is None:
        if os.environ.get("CI"):
            pytest.fail("Debian chromium is missing: run scripts/setup.sh as root")
        pytest.skip("chromium not installed")
    url = f"{server.url}{API}/{jobs['detections']['id']}/viewer"
    flags = [*CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run([browser, *flags, "--dump-dom", url], check=False, capture_output=True,
                         text=True, timeout=120).stdout
    assert 'data-state="ready"' in dom, dom[-1500:]
    glb = httpx.get(f"{server.url}{API}/{jobs['detections']['id']}/scene.glb").content
    expected = len(trimesh.load(io.BytesIO(glb), file_type="glb").geometry)  # body, floor, layout
    assert f'data-meshes="{expected}"' in dom
    assert Path(tmp_path / "profile").exists()
