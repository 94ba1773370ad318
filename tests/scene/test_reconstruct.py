"""End to end: detections -> reconstruct -> result.json / scene.glb / overlay.png, with reduced
iteration counts (the numbers are the benchmark's business) and small SDF grids."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from holoscene.cli import main
from holoscene.fit_body import BodyFitConfig, BodyStage
from holoscene.fit_joint import JointFitConfig
from holoscene.fit_scene import SceneFitConfig
from holoscene.io import load_detections, parse_detections
from holoscene.outputs import write_outputs
from holoscene.reconstruct import ReconstructConfig, reconstruct, result_json

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "scene_sitting.json"

FAST = ReconstructConfig(
    body=replace(BodyFitConfig(), modes=("sitting",),
                 stages=(BodyStage("torso", 8, free=("global_orient", "transl"), torso_only=True, joint_limits=0.0),
                         BodyStage("pose", 10, pose_prior=60.0, shape_prior=20.0, bending=1.0))),
    stage1=replace(SceneFitConfig(), iterations=20, sdf_resolution=24),
    joint=replace(JointFitConfig(), outer_iterations=2, body_iterations=2, scene_iterations=3),
)


@pytest.fixture(scope="module")
def model():
    from holoscene.body.anny_model import get_anny_body

    return get_anny_body()


@pytest.fixture(scope="module")
def result(model, tmp_path_factory, sdf_cache):
    import os

    os.environ["HOLOSCENE_CACHE_DIR"] = str(sdf_cache)
    doc = json.loads(EXAMPLE.read_text())
    doc["objects"][0].update(source="nanodet-coco", label="chair")  # as the built-in detectors write it
    detections = parse_detections(doc)
    rec = reconstruct(detections, model, FAST)
    out = tmp_path_factory.mktemp("rec")
    paths = write_outputs(rec, out, None)
    return detections, rec, paths


def test_result_json_fields_and_frames(result):
    detections, _, paths = result
    doc = json.loads(paths["result"].read_text())
    assert [o["detection_index"] for o in doc["objects"]] == list(range(len(detections.objects)))
    assert [o["input_category"] for o in doc["objects"]] == [o.category for o in detections.objects]
    first = detections.objects[0]
    assert doc["objects"][0]["detector"] == {"name": "nanodet-coco", "label": "chair", "score": first.score}
    assert all(o["detector"] is None for o in doc["objects"][1:])  # the detections do not say
    for obj in doc["objects"]:
        corners = np.array(obj["corners"])
        assert corners.shape == (8, 3)
        np.testing.assert_allclose(corners.mean(axis=0), obj["center"], atol=1e-6)
        edges = sorted(np.linalg.norm(corners[0] - corners[k]) for k in (1, 2, 4))
        np.testing.assert_allclose(edges, sorted(obj["size"]), rtol=1e-6)
    cam = doc["camera"]
    assert {"fx", "fy", "cx", "cy", "pitch", "roll"} <= set(cam)
    normal, offset = np.array(doc["floor"]["normal"]), doc["floor"]["offset"]
    assert np.linalg.norm(normal) == pytest.approx(1.0)
    rot = np.array(doc["frames"]["world_from_camera"])
    on_floor_world = np.array([0.3, doc["floor"]["floor_y"], -3.0])
    assert normal @ (rot.T @ on_floor_world) + offset == pytest.approx(0.0, abs=1e-6)
    assert normal @ (rot.T @ np.array([0.0, 1.0, 0.0])) == pytest.approx(1.0)  # points up
    assert 0 < offset < 5 and abs(cam["pitch"]) < math.radians(60)


def test_each_person_says_which_detectors_found_it(result):
    from dataclasses import replace as dc_replace

    from holoscene.io import PersonDetection
    from holoscene.reconstruct import _detector

    detections, rec, paths = result
    doc = json.loads(paths["result"].read_text())
    assert doc["people"][0]["detector"] is None  # the example's detections do not say
    person = PersonDetection(detections.people[0].keypoints, "coco17", ("blazepose", "movenet"),
                             (("blazepose", 0.98765), ("movenet", 0.4)))
    said = _detector(person)
    assert said == {"sources": ["blazepose", "movenet"], "scores": {"blazepose": 0.9877, "movenet": 0.4}}
    assert result_json(dc_replace(rec, detectors=(said,)))["people"][0]["detector"] == said


def test_glb_nodes_follow_the_physics_check_contract(result):
    import pygltflib

    import physics_check

    detections, rec, paths = result
    gltf = pygltflib.GLTF2().load(str(paths["glb"]))
    names = [n.name for n in gltf.nodes]
    assert "body" in names and "floor" in names and "layout" in names
    objects = [n for n in gltf.nodes if n.name.startswith("object:")]
    assert len(objects) == len(detections.objects)
    assert all(n.extras["template"].split("/")[0] == n.extras["category"] for n in objects)
    scene = physics_check.load_glb(paths["glb"])
    assert scene.floor_y == pytest.approx(rec.scene.floor_y, abs=1e-5)
    assert sorted(m.name for m in scene.meshes) == sorted(["body"] + [n.name for n in objects])
    body = next(m for m in scene.meshes if m.name == "body")
    # part labels travel in the GLB, so the check builds one hull per part instead of running coacd
    assert body.part_labels is not None and len(body.part_labels) == len(rec.bodies[0].vertices)
    assert len(set(body.part_labels.tolist())) > 16 and {"foot.L", "hand.R"} <= set(body.part_names)


def test_overlay_has_the_image_and_a_top_view(result):
    from PIL import Image

    detections, _, paths = result
    img = Image.open(paths["overlay"])
    w, h = detections.intrinsics.width, detections.intrinsics.height
    assert img.size == (w + h, h)
    arr = np.asarray(img.convert("RGB"))[:, :w]
    assert (arr.sum(axis=2) < 700).mean() > 0.02  # meshes were drawn on the blank canvas


def test_body_alone_works_without_objects(model):
    doc = json.loads(EXAMPLE.read_text())
    doc["objects"] = []
    from holoscene.scene.inferred import INFERRED_SEAT, SeatConfig

    rec = reconstruct(parse_detections(doc), model, replace(FAST, seat=SeatConfig(enabled=False)))
    assert rec.categories == () and len(rec.bodies) == 1
    assert rec.scene.floor_y < 0  # the floor comes from the feet
    # by default the sitter gets a seat box, the only object
    seated = reconstruct(parse_detections(doc), model, FAST)
    assert seated.categories == ("other",) and seated.object_sources == (INFERRED_SEAT,)


def test_total_time_counts_the_body_fit_once(model):
    import time

    detections = load_detections(EXAMPLE)
    start = time.perf_counter()
    rec = reconstruct(detections, model, FAST)
    wall = time.perf_counter() - start
    t = rec.timings
    parts = t["stage1_body"] + t["scene_init"] + t["stage1_scene"] + t["stage2"]
    assert t["stage1_body"] > 0.05
    assert parts - 1e-3 <= t["total"] <= wall + 1e-3  # was wall + stage1_body: the fit counted twice


def test_objects_without_a_body(model):
    doc = json.loads(EXAMPLE.read_text())
    doc["people"] = []
    rec = reconstruct(parse_detections(doc), model, FAST)
    assert len(rec.categories) == len(doc["objects"]) and rec.bodies == ()


def _write(tmp_path, doc):
    path = tmp_path / "det.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["objects"].__setitem__(0, {**d["objects"][0], "bbox": [700, 10, 800, 50]}), "objects[0].bbox"),
    (lambda d: d["objects"].__setitem__(0, {**d["objects"][0], "bbox": [10, 10, 10, 50]}), "zero or negative area"),
    (lambda d: d.__setitem__("objects", d["objects"] * 17), "at most 50 objects"),
])
def test_cli_rejects_bad_objects_with_the_field_named(tmp_path, capsys, mutate, message):
    doc = json.loads(EXAMPLE.read_text())
    mutate(doc)
    code = main(["reconstruct", "--detections", str(_write(tmp_path, doc)), "--out", str(tmp_path / "o"), "--no-check"])
    assert code == 2
    assert message in capsys.readouterr().err


def test_unknown_category_becomes_a_generic_box(model, caplog):
    doc = json.loads(EXAMPLE.read_text())
    doc["objects"][0]["category"] = "hoverboard"
    rec = reconstruct(parse_detections(doc), model, FAST)
    assert rec.categories[0] == "other" and rec.templates[0].name == "other/box"
    assert "hoverboard" in caplog.text


def test_stage2_first_rescales_the_body_onto_the_floor(model, result):
    """With no Stage II rounds the body is only rescaled: its soles meet the floor, its image
    stays; switched off, it is the Stage I body. (One rescale pass: the body's height shape
    changes with the factor, which leaves the soles a few mm off after a 15 % rescale.)"""
    from holoscene.camera import world_from_cam
    from holoscene.fit_body import fit_people

    detections = result[0]
    # fitted in a standing pose, so that the floor carries it (a sitting one goes onto its chair)
    body_fit = fit_people(detections, model, replace(FAST.body, modes=("standing",)))
    soles = model.region_vertex_ids("soles").numpy()
    out, low_off, gaps = {}, None, {}
    for on in (True, False):
        joint = replace(FAST.joint, outer_iterations=0, body_on_floor=on, settle=False)
        out[on] = reconstruct(detections, model, replace(FAST, joint=joint), body_result=body_fit)
    for on, r in out.items():
        rot = world_from_cam(r.scene.pitch, r.scene.roll).numpy()
        low = np.sort((r.bodies[0].vertices[soles] @ rot.T)[:, 1])[:20].mean()
        gap = gaps[on] = abs(low - r.scene.floor_y)
        if not on:
            low_off = low
            assert gap > 0.01 and np.allclose(r.bodies[0].vertices, r.bodies_stage1[0].vertices)
    assert gaps[True] < 0.01 and gaps[True] < 0.1 * gaps[False]
    on = out[True]
    uv = lambda kp: kp[:, :2] / kp[:, 2:] * on.intrinsics.fx
    assert np.abs(uv(on.bodies[0].keypoints) - uv(on.bodies_stage1[0].keypoints)).mean() < 1.5
    depth_ratio = on.bodies[0].keypoints[:, 2].mean() / on.bodies_stage1[0].keypoints[:, 2].mean()
    # a scaling about the camera by k takes the soles' height y to k y: k = floor / Stage I soles
    assert depth_ratio == pytest.approx(out[False].scene.floor_y / low_off, abs=2e-3)
    assert abs(depth_ratio - 1) > 0.005  # and it moved (the Stage I soles were over 1 cm off)


def _seat_gap(r, model) -> float:
    """The mean distance (m) of a reconstruction's seat region's 20 lowest points (world) to the
    nearest object's exact mesh (trimesh)."""
    import trimesh

    from holoscene.camera import world_from_cam
    from holoscene.synth.scene import placed_mesh

    seat_ids = torch.cat([model.region_vertex_ids("seat"), model.region_vertex_ids("thighs_back")]).numpy()
    pts = r.bodies[0].vertices[seat_ids] @ world_from_cam(r.scene.pitch, r.scene.roll).numpy().T
    bottom = pts[np.argsort(pts[:, 1])[:20]]
    return min(float(np.abs(trimesh.proximity.ProximityQuery(placed_mesh(
        t.name, r.scene.centre[k], r.scene.size[k], r.scene.yaw[k])).signed_distance(bottom)).mean())
        for k, t in enumerate(r.templates))


def test_stage2_first_rescales_a_seated_body_onto_its_chair(result, model):
    """A sitting body over a chair is rescaled about the camera toward the chair, not onto the
    floor alone: its seat comes nearer the chair than on the floor's factor, its image unchanged,
    its soles no more than 3 cm under the floor (with its feet down the seat and the floor weigh
    alike)."""
    from holoscene.camera import world_from_cam
    from holoscene.fit_body import fit_people

    detections = result[0]
    body_fit = fit_people(detections, model, FAST.body)
    soles = model.region_vertex_ids("soles").numpy()
    runs = {"off": {"body_on_floor": False}, "floor": {"rescale_onto_seat": False}, "seat": {}}
    # the rescale alone: no rounds, no settle, and no last step sliding the chair out of the
    # shins (it moves the seat too). The body's camera priors soft L1 alone: the camera they give here
    # (rolled 8.6 degrees) leaves the Stage I seat a few cm over its chair (the seat's and the
    # floor's rescale factors differ by 1 %), the case under test; the
    # default's camera (the heavy-tailed solve's, rolled 1.7) puts it on the chair already
    init = replace(FAST.init, body_prior_tail="soft_l1")
    out = {k: reconstruct(detections, model, replace(FAST, init=init, joint=replace(
        FAST.joint, outer_iterations=0, settle=False, clear_iterations=0, **kw)), body_result=body_fit)
        for k, kw in runs.items()}
    seat = out["seat"]
    assert seat.stage2_log["support"] == "seat" and out["off"].stage2_log["body_rescale"] == 1.0

    def world(r, ids):
        return r.bodies[0].vertices[ids] @ world_from_cam(r.scene.pitch, r.scene.roll).numpy().T

    def seat_gap(r):
        return _seat_gap(r, model)

    floor_factor, factor = out["floor"].stage2_log["body_rescale"], seat.stage2_log["body_rescale"]
    assert factor > floor_factor * 1.003  # farther than the floor alone: the seat was above its chair
    assert seat_gap(seat) < seat_gap(out["floor"]) - 0.003
    assert float(world(seat, soles)[:, 1].min() - seat.scene.floor_y) > -0.03
    uv = lambda kp: kp[:, :2] / kp[:, 2:] * seat.intrinsics.fx
    assert np.abs(uv(seat.bodies[0].keypoints) - uv(out["off"].bodies[0].keypoints)).mean() < 1.5
    depth_ratio = seat.bodies[0].keypoints[:, 2].mean() / out["off"].bodies[0].keypoints[:, 2].mean()
    assert depth_ratio == pytest.approx(factor, abs=5e-3)


def test_a_sitter_whose_chair_drifted_in_the_rounds_is_rescaled_back_onto_it(result, model, monkeypatch):
    """The rounds move the boxes and leave the body where it was (training seed 118 of the scene
    benchmark: the chair drifted 18 cm down the ray and the floor 6 cm down, the seat ended 21 mm
    off the chair and the body 196 mm off balance). Here each round ends with the scene (boxes
    and floor) scaled 2 % about the camera, its image unchanged: with ``reseat`` the body is
    rescaled onto the seat again after the rounds (its seat as near the chair as before the
    rounds, its image unchanged); without it the seat ends twice as far off the chair."""
    import holoscene.fit_joint as FJ
    from holoscene.fit_body import fit_people

    detections = result[0]
    body_fit = fit_people(detections, model, FAST.body)
    real_step = FJ._scene_step

    def drifting_step(body, state, intr, opt, config, moves_objects):
        real_step(body, state, intr, opt, config, moves_objects)
        with torch.no_grad():  # the scene 2 % larger about the camera: its image unchanged
            state.centre.mul_(1.02)
            state.log_size.add_(math.log(1.02))
            state.floor_y.mul_(1.02)

    monkeypatch.setattr(FJ, "_scene_step", drifting_step)
    out = {}
    for reseat in (False, True):
        joint = replace(FAST.joint, outer_iterations=2, optimise_body=False, settle=False, clear_iterations=0,
                        reseat=reseat)
        cfg = replace(FAST, joint=joint)
        out[reseat] = reconstruct(detections, model, cfg, body_result=body_fit)
    out["start"] = reconstruct(detections, model, replace(cfg, joint=replace(joint, outer_iterations=0)),
                               body_result=body_fit)
    gap = {k: _seat_gap(r, model) for k, r in out.items()}
    assert out[True].stage2_log["support"] == "seat"
    assert gap[False] > gap["start"] + 0.01  # measured: 1.4 cm at the start, 2.8 after the drift
    assert gap[True] < gap["start"] + 0.003  # 1.3 cm
    # farther, after the chair and the floor (the seat's and the floor's factors: its feet are down)
    assert 1.02 < out[True].stage2_log["settle_rescale"] < 1.02 ** 2 + 0.005
    uv = lambda r: r.bodies[0].keypoints[:, :2] / r.bodies[0].keypoints[:, 2:] * r.intrinsics.fx
    assert np.abs(uv(out[True]) - uv(out[False])).mean() < 1.5


def test_settle_puts_a_standing_body_on_the_floor_with_its_image_unchanged(model):
    """After the rounds, a body on its feet is rescaled about the camera until its lowest sole
    vertex is ``support_target_m`` above the floor: the same image, the contact the check needs."""
    from holoscene.camera import world_from_cam

    detections = load_detections(EXAMPLE.parent / "standing.json")
    soles = model.region_vertex_ids("soles").numpy()
    from holoscene.scene.inferred import SeatConfig

    base = replace(FAST.joint, outer_iterations=2, settle_iterations=0)
    # FAST fits sitting poses only: no seat box under this one, so that its feet carry it
    fast = replace(FAST, seat=SeatConfig(enabled=False))
    rec = {on: reconstruct(detections, model, replace(fast, joint=replace(base, settle=on))) for on in (True, False)}
    assert rec[True].stage2_log["support"] == "feet"
    lows = {}
    for on, r in rec.items():
        rot = world_from_cam(r.scene.pitch, r.scene.roll).numpy()
        lows[on] = float((r.bodies[0].vertices[soles] @ rot.T)[:, 1].min() - r.scene.floor_y)
    assert lows[True] == pytest.approx(FAST.joint.support_target_m, abs=1e-3)
    assert abs(lows[False] - FAST.joint.support_target_m) > 3e-3  # it had something to do
    factor = rec[True].stage2_log["settle_rescale"]
    assert rec[False].stage2_log["settle_rescale"] == 1.0 and abs(factor - 1.0) > 1e-3
    uv = lambda kp: kp[:, :2] / kp[:, 2:] * rec[True].intrinsics.fx
    assert np.abs(uv(rec[True].bodies[0].keypoints) - uv(rec[False].bodies[0].keypoints)).mean() < 1.5
    depth_ratio = rec[True].bodies[0].keypoints[:, 2].mean() / rec[False].bodies[0].keypoints[:, 2].mean()
    assert depth_ratio == pytest.approx(factor, abs=5e-3)


def test_a_second_person_gets_stage2_and_stands_on_the_floor_too(model):
    """Every person after the first gets Stage II's body side in the scene the first leaves (the
    scene held): it is rescaled onto the floor like the first; without it, its Stage I fit stays
    (and floats or sinks in the physics check). Its feet join the initialiser's floor fit."""
    from holoscene.camera import world_from_cam
    from holoscene.scene.inferred import SeatConfig

    doc = json.loads((EXAMPLE.parent / "standing.json").read_text())
    kps = np.array(doc["people"][0]["keypoints"], dtype=np.float64)
    far = kps.copy()  # the same person farther away: scaled about the principal point (a level horizon)
    far[:, :2] = np.array([640.0, 360.0]) + 0.6 * (kps[:, :2] - np.array([640.0, 360.0])) + np.array([300.0, 0.0])
    doc["people"].append({"format": doc["people"][0]["format"], "keypoints": far.tolist()})
    detections = parse_detections(doc)
    fast = replace(FAST, seat=SeatConfig(enabled=False), joint=replace(FAST.joint, outer_iterations=2))
    on = reconstruct(detections, model, fast)
    off = reconstruct(detections, model, replace(fast, stage2_others=False))
    soles = model.region_vertex_ids("soles").numpy()

    def lowest(rec, k):
        rot = world_from_cam(rec.scene.pitch, rec.scene.roll).numpy()
        return float((rec.bodies[k].vertices[soles] @ rot.T)[:, 1].min() - rec.scene.floor_y)

    assert len(on.bodies) == 2 and [o["index"] for o in on.stage2_log["others"]] == [1]
    assert on.stage2_log["others"][0]["support"] == "feet"
    assert -FAST.joint.floor_tolerance_m - 1e-3 <= lowest(on, 1) <= FAST.joint.both_feet_high_m + 1e-3
    assert "others" not in off.stage2_log
    assert np.array_equal(off.bodies[1].vertices, off.bodies_stage1[1].vertices)
    assert abs(lowest(off, 1)) > 5e-3  # it had something to do
    # the first person's Stage II is the same whether or not the second gets one
    assert np.array_equal(on.bodies[0].vertices, off.bodies[0].vertices)
    # the second person's feet move the floor the initialiser fits
    alone = reconstruct(detections, model, replace(fast, others_on_floor=False, stage2_others=False))
    assert abs(alone.scene_init.floor_y - off.scene_init.floor_y) > 1e-3


def test_penetration_moves_the_scene_out_of_a_fixed_body(model):
    """The bundled seated body sits a few cm inside its chair after Stage I. With the body held
    still, Stage II's body-scene penetration term must move the objects out of it when
    it may (``scene_penetration_rounds``; exact two-way depth, trimesh) and leave them where the
    other terms put them when it may not."""
    from holoscene.camera import world_from_cam
    from holoscene.metrics import body_object_penetration
    from holoscene.synth.scene import placed_mesh

    detections = load_detections(EXAMPLE)
    depth, moved = {}, {}
    for moves in (True, False):
        joint = replace(FAST.joint, outer_iterations=4, scene_iterations=10, optimise_body=False, contact=0.0,
                        body_on_floor=False, scene_penetration_rounds=4 if moves else 0)
        rec = reconstruct(detections, model, replace(FAST, joint=joint))
        snap, body = rec.scene, rec.bodies[0]
        rot = world_from_cam(snap.pitch, snap.roll).numpy()
        meshes = [placed_mesh(t.name, snap.centre[k], snap.size[k], snap.yaw[k]) for k, t in enumerate(rec.templates)]
        depth[moves], _ = body_object_penetration(body.vertices @ rot.T, meshes, rec.body_faces)
        chair = rec.categories.index("chair")
        moved[moves] = float(np.linalg.norm(snap.centre[chair] - rec.scene_stage1.centre[chair]))
    assert depth[False] > 0.03  # the fixed body stays deep in the chair without the term's push
    assert depth[True] < depth[False] - 0.015
    assert moved[True] > moved[False]  # the chair itself gave way


def test_a_diverged_stage2_body_step_is_skipped_not_fatal(model, monkeypatch, caplog):
    """A body step whose loss ends non-finite (run_stage raises FitError) keeps the last body:
    the reconstruction finishes with the Stage I body and says so in the log."""
    import logging

    import holoscene.fit_joint as FJ
    from holoscene.errors import FitError

    def diverge(*args, **kwargs):
        raise FitError("stage pose: every start diverged (non-finite loss)")

    monkeypatch.setattr(FJ, "run_stage", diverge)
    joint = replace(FAST.joint, outer_iterations=3, body_on_floor=False, settle=False)
    with caplog.at_level(logging.WARNING, logger="holoscene.fit_joint"):
        rec = reconstruct(load_detections(EXAMPLE), model, replace(FAST, joint=joint))
    assert np.array_equal(rec.bodies[0].vertices, rec.bodies_stage1[0].vertices)
    assert sum("body step skipped" in r.getMessage() for r in caplog.records) == 3
    assert result_json(rec)["stage2"]["body_steps_skipped"] == 3


def test_stage2_without_the_physics_terms_still_rescales_the_body(result, model):
    """With every physics term off (the benchmark's 'w/o physics terms, settle' row) the body has
    no sole parts; the opening rescale still runs and the fit ends."""
    from holoscene.fit_joint import PHYSICS_TERMS

    joint = replace(FAST.joint, outer_iterations=1, settle=False, **{t: 0.0 for t in PHYSICS_TERMS})
    rec = reconstruct(result[0], model, replace(FAST, joint=joint))
    assert abs(rec.stage2_log["body_rescale"] - 1.0) > 1e-3 and rec.stage2_log["physics"] == {}


def test_a_sitter_whose_chair_was_not_detected_gets_a_seat_box(model):
    """The bundled sitter without its chair's detection: a plain box goes under its seat, says
    so in result.json, and Stage II puts the body on it; switched off, the body has no seat."""
    from holoscene.io import parse_detections
    from holoscene.scene.inferred import INFERRED_SEAT, SeatConfig

    doc = json.loads(EXAMPLE.read_text())
    doc["objects"] = [o for o in doc["objects"] if o["category"] != "chair"]
    detections = parse_detections(doc)
    rec = reconstruct(detections, model, FAST)
    assert rec.object_sources == ("detection",) * len(doc["objects"]) + (INFERRED_SEAT,)
    assert rec.stage2_log["support"] == "seat"
    objects = result_json(rec)["objects"]
    seat = objects[-1]
    assert seat["source"] == INFERRED_SEAT and seat["detection_index"] is None and seat["input_category"] is None
    assert [o["detection_index"] for o in objects[:-1]] == list(range(len(doc["objects"])))
    # a chair-like box: 45 cm square, its top near the body's seat (the example sits at 0.4-0.5 m)
    width, height, depth = seat["size"]
    assert width == pytest.approx(0.45, abs=0.05) and depth == pytest.approx(0.45, abs=0.05)
    assert 0.3 < height < 0.65
    off = reconstruct(detections, model, replace(FAST, seat=SeatConfig(enabled=False)))
    assert off.object_sources == ("detection",) * len(doc["objects"])
    assert off.stage2_log["support"] == "feet"


def _winner_with(winner, runner_up):
    """f(behind): ``winner`` at loss 100 with ``runner_up`` its only other start, ``behind`` (a
    fraction) worse."""
    def key(fit):
        return fit.mode + ("+flipped" if fit.flipped else "")

    def make(behind: float):
        return replace(winner, start_losses={key(winner): 100.0, key(runner_up): 100.0 * (1 + behind)},
                       others=(runner_up,))
    return make


def test_a_near_sitting_start_with_a_chair_under_it_replaces_a_crouching_winner(result, model):
    """The bundled sitter fitted crouching and sitting: a crouching winner whose sitting start
    scored within ``sit_switch_ratio`` gives way to it (the chair is under its seat), the scene
    starts again from it and result.json says so; 16 % behind, or with the test off, it does not."""
    from holoscene.fit_body import BodyFitResult, fit_people
    from holoscene.fit_joint import seated_alternative
    from holoscene.reconstruct import _scene_state

    detections = result[0]
    sitting = fit_people(detections, model, FAST.body).people[0]
    crouching = fit_people(detections, model, replace(FAST.body, modes=("crouching",))).people[0]
    assert sitting.mode == "sitting" and crouching.mode == "crouching"
    winner = _winner_with(crouching, sitting)

    state = _scene_state(detections, winner(0.03), model, FAST, ())[0]
    assert seated_alternative(winner(0.03), model, state, FAST.joint) is sitting
    assert seated_alternative(winner(0.16), model, state, FAST.joint) is None
    assert seated_alternative(winner(0.03), model, state, replace(FAST.joint, sit_switch_ratio=0.0)) is None
    assert seated_alternative(sitting, model, state, FAST.joint) is None  # a sitting winner stays
    empty = _scene_state(replace(detections, objects=()), winner(0.03), model, FAST, ())[0]
    assert seated_alternative(winner(0.03), model, empty, FAST.joint) is None  # nothing to sit on

    joint = replace(FAST.joint, outer_iterations=0, settle=False, clear_iterations=0)
    rec = reconstruct(detections, model, replace(FAST, joint=joint),
                      body_result=BodyFitResult((winner(0.03),), FAST.body, 0.0))
    assert rec.stage2_log["pose_from_scene"] == "sitting" and rec.stage2_log["support"] == "seat"
    np.testing.assert_allclose(rec.bodies_stage1[0].vertices, sitting.vertices, atol=1e-5)
    assert result_json(rec)["stage2"]["pose_from_scene"] == "sitting"
    kept = reconstruct(detections, model, replace(FAST, joint=joint),
                       body_result=BodyFitResult((winner(0.16),), FAST.body, 0.0))
    assert kept.stage2_log["pose_from_scene"] is None and kept.stage2_log["support"] == "feet"


def test_a_sitting_winner_on_a_table_gives_way_to_a_near_standing_start(result, model):
    """The bundled sitter with its chair's detection called a table: a table carries no sitter,
    so the sitting winner rests on no seat, and a standing start within ``stand_switch_ratio``
    replaces it (6 % behind, with the test off or with the chair named a chair, it does not);
    the sitter still rests on the table when any object may be a seat."""
    from holoscene.fit_body import BodyFitResult, fit_people
    from holoscene.fit_joint import _seat_region_world, seat_under, sittable, standing_alternative
    from holoscene.reconstruct import _scene_state

    detections = result[0]
    on_table = replace(detections, objects=tuple(replace(o, category="table") if o.category == "chair" else o
                                                 for o in detections.objects))
    sitting = fit_people(detections, model, FAST.body).people[0]
    standing = fit_people(detections, model, replace(FAST.body, modes=("standing",))).people[0]
    assert sitting.mode == "sitting" and standing.mode == "standing"
    winner = _winner_with(sitting, standing)

    state = _scene_state(on_table, winner(0.03), model, FAST, ())[0]
    assert not bool(sittable(state).any())  # a desk and two tables
    seat = _seat_region_world(sitting, model, state)
    assert seat_under(seat, state, FAST.joint)[0] is None
    any_object = replace(FAST.joint, seats_only=False)
    table, dist, _ = seat_under(seat, state, any_object)
    assert on_table.objects[table].category == "table" and dist < 0.25
    assert standing_alternative(winner(0.03), model, state, FAST.joint) is standing
    assert standing_alternative(winner(0.06), model, state, FAST.joint) is None
    assert standing_alternative(winner(0.03), model, state, replace(FAST.joint, stand_switch_ratio=0.0)) is None
    assert standing_alternative(winner(0.03), model, state, any_object) is None
    chair = _scene_state(detections, winner(0.03), model, FAST, ())[0]
    assert standing_alternative(winner(0.03), model, chair, FAST.joint) is None  # its chair carries it

    joint = replace(FAST.joint, outer_iterations=0, settle=False, clear_iterations=0)
    rec = reconstruct(on_table, model, replace(FAST, joint=joint),
                      body_result=BodyFitResult((winner(0.03),), FAST.body, 0.0))
    assert rec.stage2_log["pose_from_scene"] == "standing" and rec.stage2_log["support"] == "feet"
    np.testing.assert_allclose(rec.bodies_stage1[0].vertices, standing.vertices, atol=1e-5)


def test_fit_noise_is_the_rms_keypoint_error_over_the_keypoints_extent():
    from types import SimpleNamespace

    from holoscene.reconstruct import fit_noise

    uv = np.array([[100.0, 100.0], [130.0, 140.0], [160.0, 180.0], [0.0, 0.0]])
    err = np.array([3.0, 4.0, 0.0, np.nan])  # the last keypoint was not detected: not counted
    fit = SimpleNamespace(keypoint_error_px=err, keypoints2d=uv)
    assert fit_noise(fit) == pytest.approx(math.sqrt(25.0 / 3.0) / 100.0)
    assert fit_noise(SimpleNamespace(keypoint_error_px=np.full(4, np.nan), keypoints2d=uv)) is None
