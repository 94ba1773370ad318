"""The detectors on real photos from registry packages (scikit-image, matplotlib, Debian darknet).

Reference positions were read off the photos by eye (pixels of the original image). These tests
need the ``[detect]`` extra; they skip only when its runtime is not installed. When it is, the
models must be there too (scripts/setup.sh fetches them): a missing model fails, it does not skip.
"""

from __future__ import annotations

import numpy as np
import pytest
from detect_helpers import darknet_photo, encode, furniture_scene, png16_rgb
from PIL import Image

pytest.importorskip("ai_edge_litert", reason="the [detect] extra (ai-edge-litert) is not installed")

from holoscene.body.keypoints import MEDIAPIPE33_NAMES
from holoscene.detect import (
    INSTALL_COMMAND,
    ObjectConfig,
    PoseConfig,
    detect_objects,
    detect_people,
    detections_from_image,
    models,
    models_available,
    objects,
    preload,
    runtime,
)
from holoscene.errors import ModelUnavailableError
from holoscene.io import parse_detections

IDX = {n: i for i, n in enumerate(MEDIAPIPE33_NAMES)}
# (x, y) read off the photos; "left"/"right" are the person's own sides.
ASTRONAUT = {"nose": (226, 127), "left_eye": (247, 104), "right_eye": (203, 103),
             "left_shoulder": (308, 265), "right_shoulder": (100, 262)}
GRACE_HOPPER = {"nose": (265, 240), "left_eye": (305, 186), "right_eye": (222, 188)}
FACE = ("nose", "left_eye", "right_eye")


@pytest.fixture(scope="module", autouse=True)
def models_installed():
    assert models_available(), f"detector models missing: run {INSTALL_COMMAND}"


def error_px(person, reference, names) -> np.ndarray:
    return np.array([np.hypot(*(person.keypoints[IDX[n], :2] - reference[n])) for n in names])


def only_person(image):
    people = detect_people(image)
    assert len(people) == 1, f"expected one person, got {len(people)}"
    return people[0]


def test_cached_models_match_their_pinned_checksums():
    for name in models.REQUIRED:
        models.model_path(name, verify=True)
    preload()
    assert objects.labels()[0] == "???" and {"Chair", "Table", "Desk"} <= set(objects.labels())


@pytest.mark.parametrize("landmark_model", ["lite", "full", "heavy"])
def test_astronaut_keypoints(astronaut, landmark_model):
    (person,) = detect_people(astronaut, PoseConfig(landmark_model=landmark_model))
    assert person.keypoints.shape == (33, 3) and person.format == "mediapipe33"
    assert person.score > 0.9
    assert error_px(person, ASTRONAUT, FACE).max() < 12
    assert error_px(person, ASTRONAUT, ("left_shoulder", "right_shoulder")).max() < 35
    assert person.keypoints[IDX["nose"], 2] > 0.9  # visible
    assert person.presence[IDX["left_ankle"]] < 0.2  # below the frame


def test_grace_hopper_keypoints(grace_hopper):
    person = only_person(grace_hopper)  # 512x600 portrait: the crop spans the whole (unseen) body
    assert error_px(person, GRACE_HOPPER, FACE).max() < 20


@pytest.mark.parametrize(("name", "furniture"), [("coffee", {"table"}), ("chelsea", set()), ("rocket", set())])
def test_no_person_on_photos_without_one(name, furniture):
    """No person and no furniture on a cat, a rocket and a cup of coffee, but the wooden table
    the cup stands on (COCO's "dining table": NanoDet scores it 0.49; the SSD sees none)."""
    data = pytest.importorskip("skimage.data")
    image = getattr(data, name)()
    assert detect_people(image) == []
    assert all(b.category is None for b in objects.detect_labelled_boxes(image, ObjectConfig()))
    assert {b.category for b in detect_objects(image)} <= furniture


def test_mirrored_photo_swaps_left_and_right(astronaut):
    person = only_person(astronaut)
    mirrored = only_person(np.ascontiguousarray(astronaut[:, ::-1]))
    for name in FACE[1:] + ("left_shoulder",):
        other = name.replace("left", "right") if "left" in name else name.replace("right", "left")
        x, y = mirrored.keypoints[IDX[name], :2]
        assert abs((512 - x) - person.keypoints[IDX[other], 0]) < 15
        assert abs(y - person.keypoints[IDX[other], 1]) < 15


@pytest.mark.parametrize("quarter_turns", [1, 2])
def test_rotated_photo_rotates_the_keypoints(astronaut, quarter_turns):
    person = only_person(astronaut)
    turned = only_person(np.ascontiguousarray(np.rot90(astronaut, quarter_turns)))
    x, y = person.keypoints[:, 0], person.keypoints[:, 1]
    expected = np.column_stack([y, 512 - x]) if quarter_turns == 1 else np.column_stack([512 - x, 512 - y])
    face = [IDX[n] for n in FACE]
    assert np.abs(turned.keypoints[face, :2] - expected[face]).max() < 15


def test_encoded_variants_give_the_same_person(astronaut):
    exif = Image.Exif()
    exif[0x0112] = 6  # stored turned, EXIF says: rotate for display
    variants = {
        "exif_jpeg": encode(np.ascontiguousarray(np.rot90(astronaut, 1)), "JPEG", quality=92, exif=exif),
        "grey_png": encode(Image.fromarray(astronaut).convert("L"), "PNG"),
        "rgba_png": encode(np.dstack([astronaut, np.full((512, 512), 255, np.uint8)]), "PNG"),
        "rgb16_png": png16_rgb(astronaut.astype(np.uint16) * 257),
    }
    for name, data in variants.items():
        person = only_person(data)
        assert error_px(person, ASTRONAUT, FACE).max() < 12, name


def test_two_people_side_by_side(astronaut):
    scene = np.ascontiguousarray(np.concatenate([astronaut, astronaut[:, ::-1]], axis=1))
    people = detect_people(scene)
    assert len(people) == 2
    noses = sorted(p.keypoints[IDX["nose"], :2].tolist() for p in people)
    assert np.hypot(*(np.array(noses[0]) - ASTRONAUT["nose"])) < 15
    mirrored_nose = (1024 - ASTRONAUT["nose"][0], ASTRONAUT["nose"][1])
    assert np.hypot(*(np.array(noses[1]) - mirrored_nose)) < 15


def test_detections_document_is_accepted_by_the_parser(astronaut):
    doc = detections_from_image(astronaut)
    assert doc["image_size"] == [512, 512] and doc["objects"] == []
    (person,) = doc["people"]
    assert person["format"] == "mediapipe33" and len(person["keypoints"]) == 33
    kps = np.array(person["keypoints"])
    inside = (kps[:, 0] >= 0) & (kps[:, 0] <= 512) & (kps[:, 1] >= 0) & (kps[:, 1] <= 512)
    assert np.all(kps[~inside, 2] == 0) and np.any(~inside)  # legs below the frame: missing
    det = parse_detections(doc)
    assert len(det.people) == 1 and det.people[0].keypoints.shape == (23, 3)
    assert det.people[0].keypoints[0, :2] == pytest.approx(kps[0, :2])  # nose first in both


def test_full_body_person_from_behind():
    person = only_person(darknet_photo("person.jpg"))  # 640x424, standing, seen from the back
    kp = person.keypoints
    for side in ("left", "right"):
        assert 140 <= kp[IDX[f"{side}_shoulder"], 1] <= 180
        assert 325 <= kp[IDX[f"{side}_ankle"], 1] <= 375
    assert np.all((kp[:, 0] > 185) & (kp[:, 0] < 285))


def iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    return ix * iy / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - ix * iy)


def test_ssd_boxes_on_a_street_photo():
    path = darknet_photo("dog.jpg")  # 768x576: a dog, a bicycle, a pickup truck; no person
    from holoscene.detect.image import load_image

    image = load_image(path)
    boxes = objects.detect_labelled_boxes(image, ObjectConfig())
    best = {}
    for b in boxes:
        best.setdefault(b.label, b)
    reference = {"Dog": (130, 220, 310, 540), "Bicycle": (125, 135, 568, 420), "Car": (465, 75, 690, 170)}
    for label, box in reference.items():
        assert label in best, f"no {label} in {[b.label for b in boxes]}"
        assert iou(best[label].bbox, box) > 0.6, (label, best[label].bbox)
    assert detect_people(image) == []
    assert detect_objects(image) == []  # nothing there is furniture


@pytest.mark.parametrize("name, category", [
    ("chair", "chair"), ("chair2", "chair"), ("armchair", "chair"), ("table", "table"),
    ("roundTable", "table"), ("squareTable", "table"), ("desk", "table"),  # the desk scores as Table
])
def test_rendered_furniture_is_found_where_it_is(name, category):
    image, (truth,) = furniture_scene([name])
    boxes = detect_objects(image)
    assert [b.category for b in boxes] == [category]
    assert iou(boxes[0].bbox, truth) > 0.8 and boxes[0].score > 0.5


def test_several_pieces_of_furniture_in_one_picture():
    image, truth = furniture_scene(["armchair", "roundTable", "chair2"])
    boxes = detect_objects(image)
    assert sorted(b.category for b in boxes) == ["chair", "chair", "table"]
    for b in boxes:  # each box on its own piece, of the right category
        k = int(np.argmax([iou(b.bbox, t) for t in truth]))
        assert iou(b.bbox, truth[k]) > 0.8
        assert b.category == ("table" if k == 1 else "chair")
    doc = detections_from_image(image)
    assert [o["category"] for o in doc["objects"]] == [b.category for b in boxes]
    assert doc["people"] == [] and parse_detections(doc).objects[0].category == boxes[0].category


def test_missing_models_raise_with_the_install_command(tmp_path, monkeypatch, astronaut):
    monkeypatch.setenv(models.MODELS_DIR_ENV, str(tmp_path))
    runtime.load_model.cache_clear()
    objects.labels.cache_clear()
    try:
        with pytest.raises(ModelUnavailableError, match="holoscene.detect.fetch"):
            detect_people(astronaut)
        with pytest.raises(ModelUnavailableError, match="holoscene.detect.fetch"):
            detect_objects(astronaut)
        with pytest.raises(ModelUnavailableError, match="holoscene.detect.fetch"):
            preload()
    finally:
        runtime.load_model.cache_clear()
        objects.labels.cache_clear()


@pytest.mark.parametrize("shape", [(1, 1), (1, 999), (999, 1), (3, 5)])
def test_degenerate_image_sizes_give_empty_results(shape):
    image = np.zeros(shape + (3,), np.uint8)
    assert detections_from_image(image) == {"image_size": [shape[1], shape[0]], "people": [], "objects": []}


def test_cli_detect_writes_a_detections_file(tmp_path, astronaut, capsys):
    import json

    from holoscene.cli import main

    src = tmp_path / "astronaut.png"
    src.write_bytes(encode(astronaut, "PNG"))
    assert main(["detect", "--image", str(src), "--out", str(tmp_path / "d" / "det.json")]) == 0
    doc = json.loads((tmp_path / "d" / "det.json").read_text())
    assert len(parse_detections(doc).people) == 1
    line = capsys.readouterr().out  # what was found and by which detectors
    assert line.startswith("1 person(s) (blazepose+movenet ") and str(tmp_path / "d" / "det.json") in line
    assert ("from the lines" in line) == ("camera_tilt" in doc)
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"GIF89a broken")
    assert main(["detect", "--image", str(bad), "--out", str(tmp_path / "x.json")]) == 2
    assert "image:" in capsys.readouterr().err and not (tmp_path / "x.json").exists()


def test_big_photos_are_detected_at_a_working_resolution(astronaut):
    big = np.asarray(Image.fromarray(astronaut).resize((2048, 2048), Image.BICUBIC))  # > 1600 px
    (small_person,) = detect_people(astronaut)
    (person,) = detect_people(big)
    face = [IDX[n] for n in FACE]
    assert np.abs(person.keypoints[face, :2] / 4 - small_person.keypoints[face, :2]).max() < 6
    assert person.region.side == pytest.approx(4 * small_person.region.side, rel=0.1)
    image, truth = furniture_scene(["chair", "table"])
    h, w = image.shape[:2]
    scaled = np.asarray(Image.fromarray(image).resize((w * 3, h * 3), Image.BICUBIC))  # 2250 px wide
    boxes = detect_objects(scaled)
    assert sorted(b.category for b in boxes) == ["chair", "table"]
    for b in boxes:
        t = truth[0] if b.category == "chair" else truth[1]
        assert iou(np.array(b.bbox) / 3, t) > 0.8


def test_document_of_a_big_photo_is_in_original_pixels(astronaut):
    big = np.asarray(Image.fromarray(astronaut).resize((2048, 2048), Image.BICUBIC))
    doc = detections_from_image(big)
    assert doc["image_size"] == [2048, 2048]
    (person,) = doc["people"]
    nose = np.array(person["keypoints"][IDX["nose"]][:2]) / 4
    assert np.hypot(*(nose - ASTRONAUT["nose"])) < 12
