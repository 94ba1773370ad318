"""Every route and every error of the HTTP API, through TestClient (lifespan and real worker
processes running the small tasks of ``svc_tasks``)."""

from __future__ import annotations

import io
import json
import struct
import time
import zlib

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image
from svc_helpers import DETECTIONS, assert_error, quick_settings, wait_ready, wait_status
from svc_tasks import BOX_SIZE, SPHERE_RADIUS, box_sphere_penetration

from service.app import create_app
from service.store import ID_PATTERN

API = "/v1/reconstructions"


def det_file(detections=DETECTIONS):
    return {"detections": ("d.json", json.dumps(detections), "application/json")}


def png_bytes(w: int, h: int, colour=(200, 30, 30)) -> bytes:
    out = io.BytesIO()
    Image.new("RGB", (w, h), colour).save(out, format="PNG")
    return out.getvalue()


def png_claiming_size(w: int, h: int) -> bytes:
    """A 1x1 PNG whose header claims w x h pixels (a decompression-bomb header)."""
    data = bytearray(png_bytes(1, 1))
    ihdr = data.index(b"IHDR")
    data[ihdr + 4: ihdr + 12] = struct.pack(">II", w, h)
    crc = zlib.crc32(bytes(data[ihdr: ihdr + 17])) & 0xFFFFFFFF
    data[ihdr + 17: ihdr + 21] = struct.pack(">I", crc)
    return bytes(data)


def submit(client, options=None, files=None, wait=None, headers=None):
    data = {"options": json.dumps(options)} if options is not None else {}
    url = API + (f"?wait={wait}" if wait is not None else "")
    return client.post(url, files=files or det_file(), data=data, headers=headers)


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    settings = quick_settings(tmp_path_factory.mktemp("api"), max_queue=50)
    with TestClient(create_app(settings)) as c:
        wait_ready(c)
        yield c


# -- health ---------------------------------------------------------------------------------
def test_healthz(client):
    r = client.get("/healthz")
    assert r.status_code == 200 and r.json()["status"] == "ok"


def test_readyz_reports_warm_workers(client):
    r = client.get("/readyz")
    assert r.status_code == 200
    body = r.json()
    assert body["ready"] is True
    assert [w["state"] in ("idle", "busy") for w in body["workers"]] == [True]
    assert body["workers"][0]["warm_s"] >= 0.05  # svc_tasks.warm sleeps 50 ms
    assert set(body["jobs"]) == {"queued", "running", "done", "failed"}


# -- the job life cycle ---------------------------------------------------------------------
def test_submit_answers_202_with_location_and_runs_to_done(client):
    r = submit(client, {"sleep_s": 0.5})
    assert r.status_code == 202
    body = r.json()
    assert ID_PATTERN.fullmatch(body["id"])
    assert body["status"] in ("queued", "running")
    assert r.headers["location"] == f"{API}/{body['id']}" == body["links"]["self"]
    running = wait_status(client, body["id"], ("running",))
    assert running["stage"].startswith("step") or running["stage"] == "starting"
    done = wait_status(client, body["id"])
    assert done["status"] == "done" and done["progress"] == 1.0 and done["attempts"] == 1
    assert done["timings"]["work_s"] >= 0.5
    assert done["timings"]["total_s"] >= done["timings"]["work_s"] - 1e-3
    assert done["started_at"] >= done["created_at"] and done["finished_at"] >= done["started_at"]


def test_progress_moves_through_the_stages(client):
    job_id = submit(client, {"sleep_s": 1.0}).json()["id"]
    seen = set()
    end = time.monotonic() + 20
    while time.monotonic() < end:
        body = client.get(f"{API}/{job_id}").json()
        if body["status"] == "running":
            seen.add((body["stage"], body["progress"]))
        if body["status"] == "done":
            break
        time.sleep(0.03)
    fractions = sorted(p for s, p in seen if s and s.startswith("step"))
    assert len(fractions) >= 3 and fractions[0] < fractions[-1] < 1.0


def test_wait_answers_200_with_the_result(client):
    r = submit(client, {"sink": 0.07}, wait=10)
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "done"
    assert body["result"] == {"people": 1, "options": {"sink": 0.07}, "camera": None}
    assert r.headers["location"] == body["links"]["self"]


def test_camera_field_goes_into_the_detections(client):
    camera = {"fx": 70.0, "fy": 70.0, "cx": 32.0, "cy": 24.0}
    r = client.post(f"{API}?wait=10", files=det_file(), data={"camera": json.dumps(camera)})
    assert r.status_code == 200 and r.json()["result"]["camera"] == camera
    assert_error(client.post(API, files=det_file(), data={"camera": "[1]"}), 422, "invalid_json",
                 "camera")
    with_camera = {**DETECTIONS, "camera": camera}
    assert_error(client.post(API, files=det_file(with_camera), data={"camera": json.dumps(camera)}),
                 422, "invalid_request", "camera")


def test_wait_too_short_answers_202(client):
    r = submit(client, {"sleep_s": 1.5}, wait=0.2)
    assert r.status_code == 202 and r.json()["status"] in ("queued", "running")
    wait_status(client, r.json()["id"])


def test_files_of_a_done_job(client):
    sink = 0.08
    job_id = submit(client, {"sink": sink}, wait=10).json()["id"]
    result = client.get(f"{API}/{job_id}/result")
    assert result.status_code == 200 and result.headers["content-type"] == "application/json"
    assert result.json()["people"] == 1
    glb = client.get(f"{API}/{job_id}/scene.glb")
    assert glb.headers["content-type"] == "model/gltf-binary"
    assert glb.content[:4] == b"glTF" and struct.unpack("<I", glb.content[8:12])[0] == len(glb.content)
    report = client.get(f"{API}/{job_id}/report").json()
    expected = box_sphere_penetration(BOX_SIZE / 2, np.array([0, BOX_SIZE[1] / 2 + SPHERE_RADIUS
                                                               - sink, 0]), SPHERE_RADIUS)
    assert expected == pytest.approx(sink)
    # the physics check's depth against the analytic one (the icosphere's lowest vertex lies
    # exactly on the sphere, so its hull reaches as deep)
    assert report["max_penetration_mm"] == pytest.approx(1000 * expected, abs=0.5)
    pair = next(p for p in report["pairs"] if {p["a"], p["b"]} == {"body", "object:chair_0"})
    assert pair["penetrating"] and not report["plausible"]
    overlay = client.get(f"{API}/{job_id}/overlay.png")
    assert overlay.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(overlay.content)).size == tuple(DETECTIONS["image_size"])


def test_image_upload_is_sniffed_and_used(client):
    files = {"image": ("photo.jpg", png_bytes(80, 60), "image/jpeg"), **det_file()}
    job_id = client.post(f"{API}?wait=10", files=files).json()["id"]
    overlay = Image.open(io.BytesIO(client.get(f"{API}/{job_id}/overlay.png").content))
    assert overlay.size == (80, 60)
    assert overlay.getpixel((70, 5)) == (200, 30, 30)  # the uploaded photo under the overlay


def test_image_alone_is_accepted(client):
    out = io.BytesIO()
    Image.new("RGB", (40, 30), (0, 90, 0)).save(out, format="JPEG")
    r = client.post(f"{API}?wait=10", files={"image": ("x", out.getvalue(), "text/plain")})
    assert r.status_code == 200 and r.json()["result"]["people"] == 0


def test_report_missing_is_404(client):
    job_id = submit(client, {"report": False}, wait=10).json()["id"]
    assert_error(client.get(f"{API}/{job_id}/report"), 404, "not_available")
    assert client.get(f"{API}/{job_id}/scene.glb").status_code == 200


def test_files_of_an_unfinished_job_are_409(client):
    job_id = submit(client, {"sleep_s": 1.0}).json()["id"]
    for name in ("result", "scene.glb", "report", "overlay.png"):
        assert_error(client.get(f"{API}/{job_id}/{name}"), 409, "not_ready")
    wait_status(client, job_id)


def test_delete_removes_the_job_and_its_files(client):
    job_id = submit(client, wait=10).json()["id"]
    job_dir = client.app.state.jobs.store.job_dir(job_id)
    assert (job_dir / "attempt-1" / "scene.glb").is_file()
    r = client.delete(f"{API}/{job_id}")
    assert r.status_code == 204 and r.content == b""
    assert not job_dir.exists()
    assert_error(client.get(f"{API}/{job_id}"), 404, "not_found")
    assert_error(client.delete(f"{API}/{job_id}"), 404, "not_found")


def test_delete_cancels_a_running_job(client):
    restarts = client.get("/readyz").json()["workers"][0]["restarts"]
    job_id = submit(client, {"sleep_s": 20}).json()["id"]
    wait_status(client, job_id, ("running",))
    assert client.delete(f"{API}/{job_id}").status_code == 204
    end = time.monotonic() + 20
    while client.get("/readyz").json()["workers"][0]["restarts"] == restarts:
        assert time.monotonic() < end, "the worker running the deleted job was not stopped"
        time.sleep(0.05)
    wait_ready(client)
    assert submit(client, wait=10).json()["status"] == "done"  # the pool still works
    assert not client.app.state.jobs.store.job_dir(job_id).exists()


def test_viewer_page(client):
    job_id = submit(client, wait=10).json()["id"]
    r = client.get(f"{API}/{job_id}/viewer")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "/static/vendor/three/build/three.module.js" in r.text
    assert "cdn" not in r.text.lower() and "https://" not in r.text
    js = client.get("/static/viewer.js")
    assert js.status_code == 200 and "GLTFLoader" in js.text
    three = client.get("/static/vendor/three/build/three.module.js")
    assert three.status_code == 200 and "REVISION" in three.text
    assert_error(client.get(f"{API}/{'b' * 22}/viewer"), 404, "not_found")


def test_docs_page_is_served_from_our_own_files(client, make_client, tmp_path):
    r = client.get("/docs")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "/static/vendor/swagger-ui/swagger-ui-bundle.js" in r.text and "/openapi.json" in r.text
    assert "cdn" not in r.text.lower() and "https://" not in r.text
    bundle = client.get("/static/vendor/swagger-ui/swagger-ui-bundle.js")
    assert bundle.status_code == 200 and "SwaggerUIBundle" in bundle.text
    assert client.get("/static/vendor/swagger-ui/swagger-ui.css").status_code == 200
    bare = make_client(vendor_dir=tmp_path / "no-vendor")
    assert "fetch_swagger_ui.sh" in assert_error(bare.get("/docs"), 503, "docs_unavailable")["message"]


# -- failures recorded on the job -----------------------------------------------------------
def test_input_error_inside_the_job_names_the_field(client):
    body = submit(client, {"fail": "input"}, wait=10).json()
    assert body["status"] == "failed"
    assert body["error"] == {"code": "invalid_input", "message": "asked to fail",
                             "field": "options.fail"}
    assert_error(client.get(f"{API}/{body['id']}/result"), 409, "job_failed")


def test_crash_inside_the_job_leaks_nothing(client):
    body = submit(client, {"fail": "crash"}, wait=10).json()
    assert body["status"] == "failed" and body["error"]["code"] == "internal_error"
    assert "passwd" not in json.dumps(body) and "Traceback" not in json.dumps(body)


def test_worker_exit_fails_the_job_and_the_pool_recovers(client):
    body = submit(client, {"fail": "exit"}, wait=10).json()
    assert body["status"] == "failed" and body["error"]["code"] == "worker_crashed"
    assert "code 3" in body["error"]["message"]
    wait_ready(client)
    assert submit(client, wait=10).json()["status"] == "done"


# -- request errors -------------------------------------------------------------------------
def test_no_input_is_422(client):
    assert_error(client.post(API, data={"options": "{}"}), 422, "missing_input", "detections")


@pytest.mark.parametrize(
    "content, message",
    [(b"{not json", "not valid JSON"), (b"[1, 2]", "expected a JSON object"),
     (b"\xff\xfe\x00", "not UTF-8"), (b"[" * 100000, "JSON")],
)
def test_bad_detections_json_is_422(client, content, message):
    r = client.post(API, files={"detections": ("d.json", content)})
    err = assert_error(r, 422, "invalid_json", "detections")
    assert message in err["message"]


def test_bad_options_is_422(client):
    assert_error(client.post(API, files=det_file(), data={"options": "{oops"}),
                 422, "invalid_json", "options")
    assert_error(client.post(API, files=det_file(), data={"options": "3"}),
                 422, "invalid_json", "options")


def test_validation_error_from_the_pipeline_names_the_json_path(client):
    assert_error(submit(client, {"sleep_s": "soon"}), 422, "invalid_input", "options.sleep_s")
    bad = {**DETECTIONS, "people": {"not": "a list"}}
    assert_error(client.post(API, files=det_file(bad)), 422, "invalid_input", "detections.people")
    # a path inside the detections document is reported under the multipart field's name
    assert_error(submit(client, {"raw_field": True}), 422, "invalid_input",
                 "detections.people[0].keypoints")


def test_missing_detectors_are_a_422_that_says_how_to_install(client):
    err = assert_error(submit(client, {"no_models": True}), 422, "model_unavailable", None)
    assert "pip install" in err["message"]


@pytest.mark.parametrize(
    "content, code",
    [(b"hello world", "unsupported_image"), (b"%PDF-1.4\n" + b"\0" * 50, "unsupported_image"),
     (b"GIF89a" + b"\0" * 100, "unreadable_image"),
     (b"\xff\xd8\xff" + b"\0" * 50, "unreadable_image"),
     (b"\x89PNG\r\n\x1a\n" + b"\0" * 50, "unreadable_image")],
)
def test_bad_images_are_422(client, content, code):
    r = client.post(API, files={"image": ("a.png", content, "image/png")})
    assert_error(r, 422, code, "image")


@pytest.mark.parametrize("fmt", ["WEBP", "BMP", "TIFF", "GIF"])
def test_every_format_the_cli_reads_is_accepted(client, fmt):
    out = io.BytesIO()
    Image.new("RGB", (40, 30), (0, 90, 0)).save(out, format=fmt)
    r = client.post(f"{API}?wait=10", files={"image": ("photo", out.getvalue(), "image/png")})
    assert r.status_code == 200 and r.json()["status"] == "done", r.text


def test_an_empty_upload_says_it_is_empty(client):
    for field in ("image", "detections"):
        err = assert_error(client.post(API, files={field: ("empty", b"", "image/png")}), 422,
                           "empty_upload", field)
        assert "empty" in err["message"]
    r = client.post("/v1/plausibility", files={"scene": ("scene.glb", b"", "model/gltf-binary")},
                    data={"floor_y": "0"})
    assert_error(r, 422, "empty_upload", "scene")


def test_wait_out_of_range_is_422(client):
    assert_error(submit(client, wait=-1), 422, "invalid_request", "wait")
    assert_error(submit(client, wait=10_000), 422, "invalid_request", "wait")
    assert_error(submit(client, wait="soon"), 422, "invalid_request", "wait")


@pytest.mark.parametrize("name", ["", "/result", "/scene.glb", "/report", "/overlay.png"])
def test_unknown_and_malformed_ids_are_404(client, name):
    for job_id in ["a" * 22, "..%2F..%2Fetc%2Fpasswd", "x", "%00" * 8]:
        assert_error(client.get(f"{API}/{job_id}{name}"), 404, "not_found")


def test_unknown_route_and_method(client):
    assert_error(client.get("/v1/nothing"), 404, "not_found")
    assert_error(client.put(API), 405, "method_not_allowed")


def test_unexpected_error_in_a_request_is_a_bare_500(tmp_path):
    settings = quick_settings(tmp_path)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        r = submit(c, {"validate_crash": True})
    err = assert_error(r, 500, "internal_error")
    assert "shadow" not in r.text and "RuntimeError" not in r.text
    assert err["field"] is None


def test_openapi_documents_the_contract(client):
    spec = client.get("/openapi.json").json()
    paths = spec["paths"]
    assert_error(client.get(f"{API}/{'c' * 22}/check.png"), 404, "not_found")
    for path in [API, API + "/{job_id}", API + "/{job_id}/result", API + "/{job_id}/scene.glb",
                 API + "/{job_id}/report", API + "/{job_id}/overlay.png",
                 API + "/{job_id}/viewer", "/v1/plausibility", "/healthz", "/readyz"]:
        assert path in paths, path
    post = paths[API]["post"]
    ref = post["requestBody"]["content"]["multipart/form-data"]["schema"]["$ref"]
    form = spec["components"]["schemas"][ref.rsplit("/", 1)[1]]["properties"]
    assert {"image", "detections", "options"} <= set(form)
    assert {"202", "200", "413", "422", "503"} <= set(post["responses"])
    assert "delete" in paths[API + "/{job_id}"]
    assert client.get("/redoc").status_code == 404  # FastAPI's page would load ReDoc from a CDN


# -- limits, keys, CORS, queue, time limit, restart (their own apps) ------------------------
def test_failed_warm_up_keeps_readyz_at_503_with_the_reason(tmp_path):
    settings = quick_settings(tmp_path, warm_task="svc_tasks:warm_broken")
    with TestClient(create_app(settings)) as c:
        end = time.monotonic() + 30
        while c.get("/readyz").json()["workers"][0]["warm_error"] is None:
            assert time.monotonic() < end
            time.sleep(0.05)
        r = c.get("/readyz")
        assert r.status_code == 503 and r.json()["ready"] is False
        assert "scripts/setup.sh" in r.json()["workers"][0]["warm_error"]
        assert c.get("/healthz").status_code == 200  # alive, just not ready


def test_finished_jobs_expire_after_the_ttl(make_client):
    c = make_client(job_ttl_s=2.0)
    job_id = submit(c, wait=10).json()["id"]
    job_dir = c.app.state.jobs.store.job_dir(job_id)
    assert job_dir.exists()
    end = time.monotonic() + 10
    while c.get(f"{API}/{job_id}").status_code == 200:
        assert time.monotonic() < end, "the finished job was never deleted"
        time.sleep(0.05)
    assert not job_dir.exists()


def test_one_server_per_data_directory(tmp_path):
    from service.jobs import DataDirInUse

    settings = quick_settings(tmp_path)
    with TestClient(create_app(settings)) as first:
        with pytest.raises(DataDirInUse, match="another server process"), \
                TestClient(create_app(settings)):
            pass
        assert first.get("/healthz").status_code == 200
    with TestClient(create_app(settings)) as again:  # released on shutdown
        assert again.get("/healthz").status_code == 200


def test_upload_limit_is_413(make_client):
    c = make_client(max_upload_bytes=20_000)
    big = {"image": ("a.png", b"\x89PNG\r\n\x1a\n" + b"\0" * 30_000, "image/png")}
    assert_error(c.post(API, files=big), 413, "too_large")

    def chunks():  # no Content-Length: the limit applies while the body streams in
        for _ in range(10):
            yield b"x" * 5_000

    r = c.post(API, content=chunks(), headers={"content-type": "multipart/form-data; boundary=b"})
    assert_error(r, 413, "too_large")
    assert submit(c, wait=10).status_code == 200  # small requests still pass


def test_json_limit_names_the_field(make_client):
    c = make_client(max_json_bytes=1_000)
    big = {**DETECTIONS, "padding": "x" * 2_000}
    assert_error(c.post(API, files=det_file(big)), 413, "too_large", "detections")
    assert_error(c.post(API, files=det_file(), data={"options": json.dumps({"p": "x" * 2000})}),
                 413, "too_large", "options")


def test_pixel_limit_and_bomb_headers(make_client):
    c = make_client(max_pixels=10_000)
    ok = c.post(f"{API}?wait=10", files={"image": ("a", png_bytes(100, 100))})
    assert ok.status_code == 200
    r = c.post(API, files={"image": ("a", png_bytes(101, 100))})
    assert "101x100" in assert_error(r, 422, "image_too_large", "image")["message"]
    bomb = png_claiming_size(100_000, 100_000)  # 10^10 pixels claimed by an 80-byte file
    assert len(bomb) < 200
    assert_error(c.post(API, files={"image": ("a", bomb)}), 422, "image_too_large", "image")


def test_api_key(make_client):
    c = make_client(api_key="s3cret-key")
    assert_error(submit(c), 401, "unauthorized", "X-API-Key")
    assert_error(submit(c, headers={"X-API-Key": "s3cret-kez"}), 401, "unauthorized")
    r = submit(c, headers={"X-API-Key": "s3cret-key"}, wait=10)
    assert r.status_code == 200
    job_id = r.json()["id"]
    assert_error(c.get(f"{API}/{job_id}"), 401, "unauthorized")
    assert c.get(f"{API}/{job_id}/scene.glb", headers={"X-API-Key": "s3cret-key"}).status_code == 200
    assert c.get("/healthz").status_code == 200 and c.get("/readyz").status_code == 200
    assert c.get(f"{API}/{job_id}/viewer").status_code == 200  # the key travels in #key=
    spec = c.get("/openapi.json").json()
    assert spec["components"]["securitySchemes"]["APIKeyHeader"]["name"] == "X-API-Key"


def test_cors_is_off_unless_configured(client, make_client):
    headers = {"Origin": "https://example.org"}
    assert "access-control-allow-origin" not in client.get("/healthz", headers=headers).headers
    c = make_client(cors_origins=["https://example.org"])
    r = c.get("/healthz", headers=headers)
    assert r.headers["access-control-allow-origin"] == "https://example.org"
    r = c.get("/healthz", headers={"Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in r.headers


def test_queue_full_is_503_with_retry_after_and_nothing_is_lost(make_client):
    c = make_client(workers=1, max_queue=1)
    first = submit(c, {"sleep_s": 1.5}).json()["id"]
    wait_status(c, first, ("running",))
    second = submit(c, {"sleep_s": 0.1}).json()["id"]
    r = submit(c)
    err = assert_error(r, 503, "queue_full")
    assert int(r.headers["retry-after"]) >= 1 and "full" in err["message"]
    assert wait_status(c, first)["status"] == "done"
    assert wait_status(c, second)["status"] == "done"
    assert submit(c, wait=10).status_code == 200  # room again


def test_time_limit_fails_the_job_and_a_fresh_worker_takes_over(make_client):
    c = make_client(job_time_limit_s=1.0)
    body = wait_status(c, submit(c, {"sleep_s": 10}).json()["id"], timeout=30)
    assert body["status"] == "failed" and body["error"]["code"] == "time_limit"
    assert "1 s" in body["error"]["message"]
    wait_ready(c)
    assert submit(c, wait=10).json()["status"] == "done"
    assert c.get("/readyz").json()["workers"][0]["restarts"] == 1


@pytest.mark.parametrize("policy", ["rerun", "fail"])
def test_restart_recovers_running_and_queued_jobs(tmp_path, policy):
    settings = quick_settings(tmp_path, workers=1, on_restart=policy)
    with TestClient(create_app(settings)) as c:
        wait_ready(c)
        running = submit(c, {"sleep_s": 2}).json()["id"]
        queued = submit(c).json()["id"]
        wait_status(c, running, ("running",))
    # the server stopped with one job running and one queued: start it again on the same data
    with TestClient(create_app(settings)) as c:
        wait_ready(c)
        assert wait_status(c, queued)["status"] == "done"
        body = wait_status(c, running)
        if policy == "rerun":
            assert body["status"] == "done" and body["attempts"] == 2
            assert "restart" in body["note"]
            assert c.get(f"{API}/{running}/result").json()["options"] == {"sleep_s": 2}
        else:
            assert body["status"] == "failed" and body["error"]["code"] == "interrupted"
            assert "stopped" in body["error"]["message"]
