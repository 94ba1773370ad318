"""``POST /v1/plausibility`` with the real physics_check in the worker processes."""

from __future__ import annotations

import json

import pytest
import trimesh
from fastapi.testclient import TestClient
from svc_helpers import assert_error, quick_settings, wait_ready

import physics_check as pc
from service.app import create_app

URL = "/v1/plausibility"
HULLS = json.dumps({"object_decomposition": "hull", "body_decomposition": "hull"})
FLOOR_Y = -1.0


def _meshes(sink: float) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A 0.3 m sphere sunk ``sink`` m into a 0.8 x 0.9 x 0.6 m box standing on the floor."""
    box = trimesh.creation.box(extents=[0.8, 0.9, 0.6])
    box.apply_translation([0.0, FLOOR_Y + 0.45, -3.0])
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    sphere.apply_translation([0.0, FLOOR_Y + 0.9 + 0.3 - sink, -3.0])
    return sphere, box


def scene_glb(sink: float) -> bytes:
    sphere, box = _meshes(sink)
    scene = pc.Scene((pc.SceneMesh("body", "body", sphere.vertices, sphere.faces),
                      pc.SceneMesh("object:box", "object", box.vertices, box.faces)), FLOOR_Y)
    return pc.scene_to_glb(scene)


def obj_bytes(mesh: trimesh.Trimesh) -> bytes:
    return mesh.export(file_type="obj").encode()


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with TestClient(create_app(quick_settings(tmp_path_factory.mktemp("pl")))) as c:
        wait_ready(c)
        yield c


def _pair(report, a, b):
    return next(p for p in report["pairs"] if {p["a"], p["b"]} == {a, b})


@pytest.mark.parametrize("sink", [0.0, 0.05, 0.15])
def test_glb_scene_depth_matches_geometry(client, sink):
    r = client.post(URL, files={"scene": ("s.glb", scene_glb(sink))}, data={"config": HULLS})
    assert r.status_code == 200, r.text
    report = r.json()
    assert report["max_penetration_mm"] == pytest.approx(1000 * sink, abs=0.5)
    pair = _pair(report, "body", "object:box")
    assert pair["penetrating"] == (sink > 0.001)
    assert report["plausible"] is False or sink * 1000 <= 20
    assert report["floor_y"] == pytest.approx(FLOOR_Y)
    assert report["config"]["object_decomposition"] == "hull"


def test_obj_meshes_give_the_same_report_as_the_glb(client):
    sphere, box = _meshes(0.1)
    files = [("meshes", ("a.obj", obj_bytes(sphere))), ("meshes", ("b.obj", obj_bytes(box)))]
    r = client.post(URL, files=files, data={"roles": '["body", "object"]', "floor_y": str(FLOOR_Y),
                                            "config": HULLS})
    assert r.status_code == 200, r.text
    from_obj = r.json()
    from_glb = client.post(URL, files={"scene": ("s.glb", scene_glb(0.1))},
                           data={"config": HULLS}).json()
    assert _pair(from_obj, "body", "object:1")["max_depth_mm"] == pytest.approx(
        _pair(from_glb, "body", "object:box")["max_depth_mm"], abs=1e-3)  # GLB is float32
    assert from_obj["max_penetration_mm"] == pytest.approx(100.0, abs=0.5)


def test_default_config_uses_coacd(client):
    r = client.post(URL, files={"scene": ("s.glb", scene_glb(0.05))})
    assert r.status_code == 200, r.text
    report = r.json()
    assert {m["decomposition"] for m in report["meshes"]} - {"hull"}  # not everything a hull
    assert report["max_penetration_mm"] == pytest.approx(50.0, abs=5.0)


def test_the_check_job_is_removed_afterwards(client):
    client.post(URL, files={"scene": ("s.glb", scene_glb(0.0))}, data={"config": HULLS})
    store = client.app.state.jobs.store
    assert store.counts() == {"queued": 0, "running": 0, "done": 0, "failed": 0}
    assert list(store.jobs_dir.iterdir()) == []


@pytest.mark.parametrize(
    "files, data, status, code, field",
    [
        ({}, {}, 422, "missing_input", "scene"),
        ({"scene": ("s", b"not a glb")}, {}, 422, "unsupported_scene", "scene"),
        ({"scene": ("s", b"glTF" + b"\0" * 40)}, {}, 422, "invalid_scene", "glb"),
        ({"meshes": ("a.obj", b"v 0 0 0\n")}, {"floor_y": "0"}, 422, "invalid_request", "roles"),
        ({"meshes": ("a.obj", b"v 0 0 0\n")}, {"roles": '["body", "object"]', "floor_y": "0"},
         422, "invalid_request", "roles"),
        ({"meshes": ("a.obj", b"v 0 0 0\n")}, {"roles": '["floor"]', "floor_y": "0"},
         422, "invalid_request", "roles[0]"),
        ({"meshes": ("a.obj", b"v 0 0 0\n")}, {"roles": '["body"]'},
         422, "missing_input", "floor_y"),
        ({"meshes": ("a.obj", b"\xff\xfe")}, {"roles": '["body"]', "floor_y": "0"},
         422, "unsupported_mesh", "meshes[0]"),
        ({"meshes": ("a.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")},
         {"roles": '["body"]', "floor_y": "0"}, 422, "invalid_scene", "<any>"),
        ({"scene": ("s", b"glTF")}, {"floor_y": "nan"}, 422, "invalid_request", "floor_y"),
        ({"scene": ("s", b"glTF")}, {"config": '{"cache_dir": "/etc"}'},
         422, "invalid_input", "config.cache_dir"),
        ({"scene": ("s", b"glTF")}, {"config": '{"friction": "high"}'},
         422, "invalid_input", "config.friction"),
        ({"scene": ("s", b"glTF")}, {"config": '{"object_sim_s": 1e6}'},
         422, "invalid_input", "config.object_sim_s"),
        ({"scene": ("s", b"glTF")}, {"config": '{"object_decomposition": "magic"}'},
         422, "invalid_input", "config.object_decomposition"),
        ({"scene": ("s", b"glTF")}, {"config": "[1]"}, 422, "invalid_json", "config"),
    ],
)
def test_bad_plausibility_requests(client, files, data, status, code, field):
    assert_error(client.post(URL, files=files or None, data=data), status, code, field)


def test_glb_without_role_nodes_names_the_problem(client):
    box = trimesh.creation.box(extents=[1, 1, 1])
    glb = trimesh.Scene({"table": box}).export(file_type="glb")  # node not named object:<n>
    err = assert_error(client.post(URL, files={"scene": ("s", glb)}, data={"floor_y": "-0.5"}),
                       422, "invalid_scene", "glb")
    assert "body" in err["message"]


def test_degenerate_floor_is_refused_with_the_field(client):
    sphere, _ = _meshes(0.0)
    scene = pc.Scene((pc.SceneMesh("body", "body", sphere.vertices, sphere.faces),), None)
    r = client.post(URL, files={"scene": ("s.glb", pc.scene_to_glb(scene))})
    assert_error(r, 422, "invalid_scene", "floor_y")


def test_objects_as_shells_are_accepted_and_echoed(client):
    # object_decomposition="shell_hulls" (any object as a shell: fast on detailed meshes)
    shells = json.dumps({"object_decomposition": "shell_hulls", "body_decomposition": "hull"})
    r = client.post(URL, files={"scene": ("s.glb", scene_glb(0.0))}, data={"config": shells})
    assert r.status_code == 200, r.text
    report = r.json()
    assert report["config"]["object_decomposition"] == "shell_hulls"
    assert [m["decomposition"] for m in report["meshes"] if m["name"] == "object:box"] == ["shell_hulls"]
    assert report["max_penetration_mm"] < 0.5  # resting: the shell's outer surface is the box's
