"""The committed rendered scenes (tests/data/rendered, made by benchmarks/render_scenes.py):
their ground truth is self-consistent and agrees with what Blender drew, and the built-in
detectors and the camera estimate reach stated figures on them.

The figures were measured on the committed set (see its README.md); the thresholds sit a
little below them, so a change that breaks a convention (a flipped axis, a wrong focal, a
detector's scaling) fails here.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from holoscene.body.keypoints import INDEX, NAMES, to_internal
from holoscene.camera import world_from_cam
from holoscene.io import parse_detections
from holoscene.metrics import angle_error_deg, iou_2d
from holoscene.scene.boxes import box_corners_world

DATA = Path(os.environ.get("HOLOSCENE_RENDERED_DIR", Path(__file__).parent / "data" / "rendered"))
SCENES = sorted(p.parent for p in DATA.glob("*/gt.json"))
EXPECTED_SCENES = int(os.environ.get("HOLOSCENE_RENDERED_COUNT", "24"))
MIN_VISIBLE, MIN_VISIBLE_PX = 0.1, 200  # benchmarks/render_scenes.py's countable()
BOX_KEYPOINTS = np.array([i for n, i in INDEX.items() if "small_toe" not in n])


def _gt(folder: Path) -> dict:
    return json.loads((folder / "gt.json").read_text())


def _countable(entry: dict) -> bool:
    return entry["bbox"] is not None and entry["visible_fraction"] >= MIN_VISIBLE and \
        entry["visible_pixels"] >= MIN_VISIBLE_PX


def _project(xyz: np.ndarray, cam: dict) -> np.ndarray:
    return np.stack([cam["fx"] * xyz[:, 0] / xyz[:, 2] + cam["cx"], cam["fy"] * xyz[:, 1] / xyz[:, 2] + cam["cy"]], 1)


def _keypoint_box(kps: np.ndarray, w: int, h: int, min_conf: float = 0.3) -> np.ndarray | None:
    k = kps[BOX_KEYPOINTS]
    ok = (k[:, 2] >= min_conf) & (k[:, 0] >= 0) & (k[:, 0] <= w) & (k[:, 1] >= 0) & (k[:, 1] <= h)
    if ok.sum() < 2:
        return None
    return np.array([k[ok, 0].min(), k[ok, 1].min(), k[ok, 0].max(), k[ok, 1].max()])


def test_the_set_is_complete_with_licences():
    assert len(SCENES) == EXPECTED_SCENES, f"{len(SCENES)} scenes under {DATA}"
    licences = json.loads((DATA / "LICENSES.json").read_text())["models"]
    from PIL import Image

    for folder in SCENES:
        gt = _gt(folder)
        image = Image.open(folder / "image.jpg")
        assert list(image.size) == gt["image_size"] == [640, 480]
        assert (folder / "detections_gt.json").exists()
        for obj in gt["objects"]:
            entry = licences[obj["model"]["key"]]
            assert entry["license"] and entry["category"] == obj["category"]
    kinds = [len(_gt(f)["people"]) for f in SCENES]
    assert {0, 1, 2} <= set(kinds), kinds  # scenes with no, one and two people


def test_keypoints2d_are_the_projections_of_keypoints3d():
    n = 0
    for folder in SCENES:
        gt = _gt(folder)
        for person in gt["people"]:
            assert person["keypoints2d"]["names"] == person["keypoints3d"]["names"] == list(NAMES)
            xyz = np.array(person["keypoints3d"]["xyz"])
            assert xyz.shape == (23, 3) and np.all(xyz[:, 2] > 0.3)
            np.testing.assert_allclose(np.array(person["keypoints2d"]["uv"]), _project(xyz, gt["camera"]), atol=1e-6)
            n += 1
    assert n >= 30  # every person of the 24 scenes


def test_object_boxes_in_both_frames_agree():
    for folder in SCENES:
        gt = _gt(folder)
        rot = world_from_cam(gt["camera"]["pitch"], gt["camera"]["roll"]).numpy()
        for obj in gt["objects"]:
            centre_w = np.array(obj["center_world"])
            np.testing.assert_allclose(np.array(obj["center"]), rot.T @ centre_w, atol=1e-9)
            corners_w = box_corners_world(torch.tensor(centre_w[None]), torch.tensor([obj["size"]], dtype=torch.float64),
                                          torch.tensor([obj["yaw"]], dtype=torch.float64))[0].numpy()
            np.testing.assert_allclose(np.array(obj["corners"]), corners_w @ rot, atol=1e-9)
            # standing on the floor, world up
            assert abs(corners_w[:, 1].min() - gt["floor_y"]) < 1e-6
            assert gt["floor_y"] == pytest.approx(-gt["camera"]["height"])


def test_rendered_visible_boxes_lie_inside_the_projected_boxes():
    """What Blender drew (the object-index pass) lies within the projection of each object's
    box by the gt camera: true only if the renderer's camera and gt.json's agree."""
    checked, tight = 0, []
    for folder in SCENES:
        gt = _gt(folder)
        w, h = gt["image_size"]
        for obj in gt["objects"]:
            corners = np.array(obj["corners"])
            if obj["bbox"] is None or corners[:, 2].min() < 0.1:
                continue
            uv = _project(corners, gt["camera"])
            proj = np.clip([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()], 0, [w, h, w, h])
            x1, y1, x2, y2 = obj["bbox"]
            assert x1 >= proj[0] - 1.5 and y1 >= proj[1] - 1.5 and x2 <= proj[2] + 1.5 and y2 <= proj[3] + 1.5, \
                (folder.name, obj["model"]["name"], obj["bbox"], proj.tolist())
            checked += 1
            if obj["visible_fraction"] > 0.9:
                tight.append(iou_2d(obj["bbox"], proj))
    assert checked >= 70  # measured 72
    # a fully visible piece fills much of its box's projection (a wrong focal would not)
    assert len(tight) >= 12 and np.median(tight) > 0.85, tight  # measured: 13 pieces, median 0.95


def test_people_boxes_hold_their_keypoints():
    fractions = []
    for folder in SCENES:
        gt = _gt(folder)
        w, h = gt["image_size"]
        for person in gt["people"]:
            if person["bbox"] is None or person["visible_fraction"] < 0.8:
                continue
            uv = np.array(person["keypoints2d"]["uv"])
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
            x1, y1, x2, y2 = person["bbox"]
            held = (uv[:, 0] >= x1 - 4) & (uv[:, 0] <= x2 + 4) & (uv[:, 1] >= y1 - 4) & (uv[:, 1] <= y2 + 4)
            fractions.append(held[inside].mean())
    assert len(fractions) >= 16  # measured 16
    assert min(fractions) >= 0.9, fractions


def test_detections_gt_parse_and_carry_the_truth():
    for folder in SCENES:
        gt = _gt(folder)
        doc = json.loads((folder / "detections_gt.json").read_text())
        if not doc["people"] and not doc["objects"]:
            continue
        dets = parse_detections(doc)
        assert dets.camera_given and dets.intrinsics.fx == pytest.approx(gt["camera"]["fx"])
        people = [p for p in gt["people"] if _countable(p)]
        assert len(dets.people) == len(people)
        for det, person in zip(dets.people, people):
            uv = np.array(person["keypoints2d"]["uv"])
            seen = det.keypoints[:, 2] > 0
            np.testing.assert_allclose(det.keypoints[seen, :2], uv[seen], atol=1e-3)
        objects = [o for o in gt["objects"] if _countable(o)]
        assert [o.category for o in dets.objects] == [o["category"] for o in objects]
        assert [list(o.bbox) for o in dets.objects] == [o["bbox"] for o in objects]


def _detector_ready() -> None:
    try:
        from holoscene import detect
    except ImportError as exc:  # the [detect] extra
        pytest.skip(f"holoscene.detect unavailable: {exc}")
    if not detect.models_available():
        pytest.skip(f"detector models missing: {detect.INSTALL_COMMAND}")


#: measured on the committed set (README.md there); the assertions allow a little less
#: BlazePose + MoveNet (holoscene.detect.FusionConfig): 21 of 28 (0.75); BlazePose alone found 10 (0.357)
PERSON_RECALL_MIN = 0.65
FALSE_PEOPLE_MAX = 0.1  # measured 0.04 (1 false person in 24 images; BlazePose alone: 2)


def test_the_person_detector_finds_the_rendered_people():
    _detector_ready()
    from holoscene import detect

    found = total = false = 0
    for folder in SCENES:
        gt = _gt(folder)
        w, h = gt["image_size"]
        truth = [_keypoint_box(np.c_[np.array(p["keypoints2d"]["uv"]), np.ones(23)], w, h)
                 for p in gt["people"] if _countable(p)]
        people = detect.detect_people(folder / "image.jpg")
        boxes = [_keypoint_box(to_internal(p.keypoints, "mediapipe33"), w, h) for p in people]
        used: set[int] = set()
        for t in truth:
            scores = [(iou_2d(b, t), i) for i, b in enumerate(boxes) if b is not None and i not in used]
            best = max(scores, default=(0.0, -1))
            if best[0] >= 0.5:
                found += 1
                used.add(best[1])
        total += len(truth)
        false += len(boxes) - len(used)
    recall = found / total
    print(f"person recall {recall:.3f} ({found}/{total}), false people per image {false / len(SCENES):.2f}")
    assert total >= 28
    assert recall >= PERSON_RECALL_MIN
    assert false / len(SCENES) <= FALSE_PEOPLE_MAX


#: measured on the committed set: see README.md there
CAMERA_SCENES = 4  # the first four with two or more countable objects
CAMERA_PITCH_MEDIAN_MAX_DEG = 9.5  # measured 7.88 (the prior's own pitch, 8.6 deg, is near the truth's range)
CAMERA_ROLL_MEDIAN_MAX_DEG = 4.0  # measured 2.74


def test_camera_estimate_from_true_boxes():
    """The geometric initialiser's pitch and roll from the true visible boxes, the category
    size priors and the true intrinsics (no body): within the stated median error."""
    from holoscene.scene.categories import resolve_category
    from holoscene.scene.init import SceneInitConfig, initialise_scene

    pitch_err, roll_err = [], []
    for folder in SCENES:
        doc = json.loads((folder / "detections_gt.json").read_text())
        if len(doc["objects"]) < 2 or len(pitch_err) == CAMERA_SCENES:  # a second's solve per scene
            continue
        gt = _gt(folder)
        dets = parse_detections({**doc, "people": []})
        boxes = np.array([o.bbox for o in dets.objects])
        sizes = np.array([resolve_category(o.category).size_prior for o in dets.objects])
        init = initialise_scene(boxes, sizes, dets.intrinsics, None, None, None, SceneInitConfig())
        pitch_err.append(angle_error_deg(init.pitch, gt["camera"]["pitch"]))
        roll_err.append(angle_error_deg(init.roll, gt["camera"]["roll"]))
    print(f"camera from true boxes: {len(pitch_err)} scenes, median |pitch| error {np.median(pitch_err):.2f} deg, "
          f"|roll| {np.median(roll_err):.2f} deg")
    assert len(pitch_err) == CAMERA_SCENES
    assert np.median(pitch_err) <= CAMERA_PITCH_MEDIAN_MAX_DEG
    assert np.median(roll_err) <= CAMERA_ROLL_MEDIAN_MAX_DEG
