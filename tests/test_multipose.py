"""MoveNet multipose on the TF.js executor, and how it decides with BlazePose who stands.

The rules of :class:`holoscene.detect.pose.FusionConfig` are checked on hand-made candidates
(no model); the real models on committed rendered scenes (tests/data/rendered) against their
true keypoints. The model tests need the ``[detect]`` extra and skip only when its runtime is
missing, as tests/detect/test_detect_models.py does; a missing model then fails.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from holoscene.detect import models
from holoscene.detect.multipose import (
    MovenetPerson,
    MultiposeConfig,
    decode_output,
    letterbox_matrix_wh,
    tensor_size,
)
from holoscene.detect.pose import (
    COCO_IN_MEDIAPIPE,
    FusionConfig,
    PeopleCandidates,
    PersonKeypoints,
    PoseConfig,
    PoseRegion,
    fuse_people,
    region_from_movenet,
)
from holoscene.errors import ModelUnavailableError

RENDERED = Path(__file__).parent / "data" / "rendered"


# ------------------------------------------------------------------ geometry and rules (no model)


def test_tensor_size_and_letterbox_map_the_photo_into_the_tensor():
    assert tensor_size(640, 480, 256) == (256, 192)
    assert tensor_size(480, 640, 256) == (192, 256)
    assert tensor_size(1000, 300, 256) == (256, 96)  # 76.8 rows -> 96
    m = letterbox_matrix_wh(1000, 300, 256, 96)
    corners = np.array([[0, 0], [256, 96]]) @ m[:, :2].T + m[:, 2]
    assert corners[0, 0] == pytest.approx(0) and corners[1, 0] == pytest.approx(1000)
    assert corners[:, 1].mean() == pytest.approx(150)  # centred vertically
    with pytest.raises(ValueError, match="multiple of 32"):
        MultiposeConfig(input_size=250)


def test_decode_output_puts_the_normalised_rows_in_image_pixels():
    """A row (y, x, score) x 17 + (ymin, xmin, ymax, xmax, score) in tensor units -> pixels."""
    w, h, tw, th = 640, 480, 256, 192
    m = letterbox_matrix_wh(w, h, tw, th)
    raw = np.zeros((6, 56))
    raw[0, 0:3] = [0.25, 0.5, 0.9]  # nose at (320, 120)
    raw[0, 51:56] = [0.1, 0.2, 0.6, 0.4, 0.7]
    (p, *_) = decode_output(raw, m, (tw, th))
    assert p.keypoints[0] == pytest.approx([320, 120, 0.9])
    assert p.box == pytest.approx([128, 48, 256, 288]) and p.score == pytest.approx(0.7)


def _movenet(xy: np.ndarray, score: float, kp_score: float = 0.8) -> MovenetPerson:
    kps = np.column_stack([xy, np.full(17, kp_score)])
    return MovenetPerson(keypoints=kps, box=np.concatenate([xy.min(0) - 5, xy.max(0) + 5]), score=score)


def _blazepose(xy17: np.ndarray, presence: float) -> PersonKeypoints:
    kps = np.zeros((33, 3))
    kps[:, :2] = xy17.mean(0)
    kps[:, 2] = 0.9
    kps[COCO_IN_MEDIAPIPE, :2] = xy17
    region = PoseRegion(center=xy17.mean(0), side=300.0, angle=0.0, score=0.8)
    return PersonKeypoints(keypoints=kps, presence=np.ones(33), score=presence, region=region,
                           scores={"blazepose": presence})


def _skeleton(x0: float, y0: float, height: float = 200.0) -> np.ndarray:
    """17 COCO points of an upright person whose head top is at (x0, y0)."""
    rows = [0.05, 0.03, 0.03, 0.04, 0.04, 0.18, 0.18, 0.33, 0.33, 0.46, 0.46, 0.5, 0.5, 0.73, 0.73, 0.97, 0.97]
    dx = [0, 4, -4, 8, -8, 20, -20, 25, -25, 27, -27, 12, -12, 12, -12, 12, -12]
    return np.array([[x0 + d * height / 200, y0 + r * height] for r, d in zip(rows, dx)])


def test_two_cues_agreeing_stand_a_weak_one_alone_does_not():
    a, b, c = _skeleton(100, 50), _skeleton(400, 60), _skeleton(250, 40)
    cands = PeopleCandidates(
        blazepose=(_blazepose(a + 3, 0.9), _blazepose(c, 0.85)),  # c: BlazePose alone, under 0.95
        movenet=(_movenet(a, 0.3), _movenet(b, 0.6)),  # b: MoveNet alone, above 0.5, no crop
        crops=(None, None))
    people = fuse_people(cands, PoseConfig())
    assert [p.sources for p in people] == [("blazepose", "movenet"), ("movenet",)]
    assert people[0].scores == {"blazepose": 0.9, "movenet": 0.3}
    assert people[0].keypoints[0, 0] == pytest.approx(a[0, 0] + 3)  # BlazePose's keypoints kept
    mn = people[1]  # MoveNet's 17 points in their MediaPipe rows, the other 16 missing
    assert mn.format == "mediapipe33" and mn.keypoints.shape == (33, 3)
    assert np.all(mn.keypoints[COCO_IN_MEDIAPIPE, :2] == b)
    assert np.all(np.delete(mn.keypoints[:, 2], COCO_IN_MEDIAPIPE) == 0)
    strong = PeopleCandidates(blazepose=(_blazepose(c, 0.97),), movenet=(), crops=())
    assert [p.sources for p in fuse_people(strong, PoseConfig())] == [("blazepose",)]
    weak_pair = PeopleCandidates(blazepose=(_blazepose(a, 0.9),), movenet=(_movenet(a, 0.1),), crops=(None,))
    assert fuse_people(weak_pair, PoseConfig()) == []  # MoveNet under agree_movenet_score, BlazePose < 0.95
    assert fuse_people(weak_pair, PoseConfig(fusion=FusionConfig(agree_movenet_score=0.05)))[0].sources == \
        ("blazepose", "movenet")


def test_a_movenet_person_gets_blazepose_on_its_crop():
    b = _skeleton(400, 60)
    crop = _blazepose(b + 2, 0.99)
    cands = PeopleCandidates(blazepose=(), movenet=(_movenet(b, 0.3),), crops=(crop,))
    (person,) = fuse_people(cands, PoseConfig())
    assert person.sources == ("movenet", "blazepose-crop") and person.scores["movenet"] == 0.3
    assert person.keypoints[0, 0] == pytest.approx(b[0, 0] + 2)
    low = PeopleCandidates(blazepose=(), movenet=(_movenet(b, 0.15),), crops=(crop,))
    assert fuse_people(low, PoseConfig()) == []  # under crop_movenet_score


def test_a_person_box_with_a_pose_inside_stands_where_no_one_else_does():
    """Rule 5: a NanoDet person box whose crop pose lies inside it stands; one whose pose falls
    outside it, or that lies on a person of rules 1-4, does not."""
    a, d = _skeleton(100, 50), _skeleton(500, 40, height=150)
    box_d = np.array([485.0, 30.0, 535.0, 200.0])  # around d's 17 points (x 487-527, y 44-186)
    inside = _blazepose(d, 0.8)
    cands = PeopleCandidates(blazepose=(_blazepose(a, 0.97),), movenet=(), crops=(),
                             boxes=((box_d, 0.45), (np.array([80.0, 40.0, 140.0, 260.0]), 0.7)),
                             box_crops=(inside, _blazepose(a + 1, 0.9)))
    people = fuse_people(cands, PoseConfig())
    assert [p.sources for p in people] == [("blazepose",), ("nanodet", "blazepose-crop")]
    assert people[1].scores == {"nanodet": 0.45, "blazepose-crop": 0.8}
    assert people[1].keypoints[COCO_IN_MEDIAPIPE, :2] == pytest.approx(d)
    outside = PeopleCandidates(blazepose=(), movenet=(), crops=(), boxes=((box_d + [200, 0, 200, 0], 0.45),),
                               box_crops=(inside,))
    assert fuse_people(outside, PoseConfig()) == []  # the pose lies beside the box: the cues disagree
    assert fuse_people(cands, PoseConfig(fusion=FusionConfig(box_inside=1.0, box_iou=0.9)))[1:] == []


def test_region_from_movenet_is_upright_around_the_hips_and_holds_the_body():
    xy = _skeleton(300, 100, height=200)
    region = region_from_movenet(_movenet(xy, 0.5), 0.2)
    assert region.center == pytest.approx(xy[[11, 12]].mean(0))
    assert abs(region.angle) < 1e-9
    assert region.side / 2 >= np.max(np.abs(xy - region.center))  # every keypoint inside the square
    tilted = xy.copy()
    tilted[:, 0] += (xy[11, 1] - xy[:, 1]) * 0.5  # lean right above the hips
    assert region_from_movenet(_movenet(tilted, 0.5), 0.2).angle > 0.3
    no_hips = _movenet(xy, 0.5)
    no_hips.keypoints[11:, 2] = 0.0
    assert region_from_movenet(no_hips, 0.2).center == pytest.approx((no_hips.box[:2] + no_hips.box[2:]) / 2)


def test_movenet_files_missing_name_the_install_command(tmp_path, monkeypatch):
    from holoscene.detect import multipose

    monkeypatch.setenv(models.MODELS_DIR_ENV, str(tmp_path))
    multipose.load_movenet.cache_clear()
    try:
        assert not models.models_available()
        with pytest.raises(ModelUnavailableError, match="holoscene.detect.fetch"):
            multipose.detect_multipose(np.zeros((64, 64, 3), np.uint8))
    finally:
        multipose.load_movenet.cache_clear()


# ------------------------------------------------------------------ the real models


@pytest.fixture(scope="module")
def detectors():
    pytest.importorskip("ai_edge_litert", reason="the [detect] extra (ai-edge-litert) is not installed")
    assert models.models_available(), f"detector models missing: run {models.INSTALL_COMMAND}"
    from holoscene import detect

    return detect


def _scene(name: str):
    from holoscene.detect import load_image

    gt = json.loads((RENDERED / name / "gt.json").read_text())
    return load_image(RENDERED / name / "image.jpg"), gt


def _errors(person: MovenetPerson, true_uv: np.ndarray, min_score: float = 0.3) -> np.ndarray:
    ok = person.keypoints[:, 2] >= min_score
    return np.hypot(*(person.keypoints[ok, :2] - true_uv[ok]).T)


#: (scene, true person, min keypoints, median px, max px): measured 17 / 5.2 / 14.4,
#: 15 / 12.6 / 44.5, 17 / 7.1 / 14.6 (640 x 480 renders, people 170-320 px tall)
GOLDEN = [("00004", 0, 16, 8.0, 20.0), ("00004", 1, 13, 17.0, 55.0), ("00014", 0, 16, 10.0, 20.0)]


@pytest.mark.parametrize("scene,index,min_count,median_px,max_px", GOLDEN)
def test_movenet_keypoints_lie_on_the_rendered_people(detectors, scene, index, min_count, median_px, max_px):
    """MoveNet run by the torch executor: its keypoints of score >= 0.3 against the true
    projections of the rendered body (COCO order = the first 17 of keypoints2d)."""
    from holoscene.detect.multipose import detect_multipose

    image, gt = _scene(scene)
    true_uv = np.array(gt["people"][index]["keypoints2d"]["uv"])[:17]
    people = detect_multipose(image)
    best = min(people, key=lambda p: np.median(_errors(p, true_uv)) if len(_errors(p, true_uv)) else np.inf)
    err = _errors(best, true_uv)
    assert len(err) >= min_count
    assert np.median(err) < median_px and err.max() < max_px


def score_people(people: list[PersonKeypoints], gt: dict) -> tuple[int, int, int]:
    """(true people, found, false people): tests/test_rendered.py's rule (keypoint boxes of
    confidence >= 0.3 inside the image, small toes out, IoU >= 0.5, greedy)."""
    from holoscene.body.keypoints import INDEX, to_internal
    from holoscene.metrics import iou_2d

    w, h = gt["image_size"]
    keep = np.array([i for n, i in INDEX.items() if "small_toe" not in n])

    def box(k):
        k = k[keep]
        ok = (k[:, 2] >= 0.3) & (k[:, 0] >= 0) & (k[:, 0] <= w) & (k[:, 1] >= 0) & (k[:, 1] <= h)
        return None if ok.sum() < 2 else np.r_[k[ok, :2].min(0), k[ok, :2].max(0)]

    truth = [box(np.c_[np.array(p["keypoints2d"]["uv"]), np.ones(23)]) for p in gt["people"]
             if p["bbox"] is not None and p["visible_fraction"] >= 0.1 and p["visible_pixels"] >= 200]
    found = [box(to_internal(p.keypoints, p.format)) for p in people]
    pairs = sorted(((iou_2d(b, t), i, j) for i, b in enumerate(found) for j, t in enumerate(truth)
                    if b is not None and t is not None), key=lambda x: -x[0])
    used_b: set[int] = set()
    used_t: set[int] = set()
    for iou, i, j in pairs:
        if iou >= 0.5 and i not in used_b and j not in used_t:
            used_b.add(i)
            used_t.add(j)
    return len(truth), len(used_t), len(people) - len(used_b)


def test_the_person_cut_by_the_border_is_found_and_the_invented_one_is_not(detectors):
    """Scene 00013: a standing person cut by the top border, 363 px tall, whom BlazePose misses;
    scene 00017: BlazePose alone adds a person (presence 0.84) inside the seated one, and the
    standing one half behind him (57 % visible) only NanoDet's person box finds."""
    image, gt = _scene("00013")
    assert score_people(detectors.detect_people(image, PoseConfig(fusion=None)), gt)[1] == 0
    people = detectors.detect_people(image)
    assert score_people(people, gt)[1:] == (1, 0)
    assert people[0].sources == ("movenet", "blazepose-crop")
    image, gt = _scene("00017")
    assert score_people(detectors.detect_people(image, PoseConfig(fusion=None)), gt)[1:] == (1, 1)
    no_boxes = PoseConfig(fusion=FusionConfig(coco_person=None))
    assert score_people(detectors.detect_people(image, no_boxes), gt)[1:] == (1, 0)
    people = detectors.detect_people(image)
    assert score_people(people, gt)[1:] == (2, 0)
    assert ("nanodet", "blazepose-crop") in [p.sources for p in people]


def test_the_document_carries_each_person_s_detectors_and_parses(detectors):
    from holoscene.io import parse_detections

    image, _ = _scene("00004")
    doc = detectors.detections_from_image(image, camera=False)
    assert len(doc["people"]) == 2
    for person in doc["people"]:
        assert person["sources"][0] in ("blazepose", "movenet", "nanodet") and set(person["scores"]) <= \
            {"blazepose", "movenet", "nanodet", "blazepose-crop"}
        assert person["score"] in person["scores"].values()
    assert len(parse_detections(doc).people) == 2
