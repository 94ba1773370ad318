import json

import numpy as np
import pytest

from holoscene.body.keypoints import BODY25_NAMES, INDEX, from_internal, to_internal
from holoscene.errors import InputError
from holoscene.io import load_detections, parse_detections


def _coco(n=17, x=100.0, c=0.9):
    return [[x + i, 50.0 + 10 * i, c] for i in range(n)]


def test_coco17_round_trip_and_missing_feet():
    det = parse_detections({"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": _coco()}]})
    kps = det.people[0].keypoints
    assert kps.shape == (23, 3)
    assert kps[INDEX["left_wrist"], 0] == pytest.approx(109.0)
    assert np.all(kps[17:, 2] == 0)
    assert det.intrinsics.fx == pytest.approx(480.0) and not det.camera_given  # 0.6 x the diagonal


def test_openpose_json_maps_body25_order():
    flat = []
    for i in range(25):
        flat += [10.0 + i, 20.0 + i, 0.0 if BODY25_NAMES[i] in ("neck", "mid_hip") else 0.8]
    det = parse_detections({"people": [{"pose_keypoints_2d": flat}]}, image_size=(200, 200))
    kps = det.people[0].keypoints
    assert kps[INDEX["right_shoulder"], 0] == pytest.approx(12.0)  # BODY_25 index 2
    assert kps[INDEX["left_heel"], 0] == pytest.approx(31.0)  # BODY_25 index 21


def test_body25_neck_is_shoulder_midpoint():
    internal = np.zeros((23, 3))
    internal[INDEX["left_shoulder"]] = [10, 20, 1]
    internal[INDEX["right_shoulder"]] = [30, 40, 1]
    b25 = from_internal(internal, "body25")
    np.testing.assert_allclose(b25[1], [20, 30, 1])
    back = to_internal(b25, "body25")
    np.testing.assert_allclose(back, internal)


def test_mediapipe_foot_index_is_big_toe():
    mp = [[1.0 + i, 2.0 + i, 0.7] for i in range(33)]
    det = parse_detections({"image_size": [100, 100], "people": [{"format": "mediapipe33", "keypoints": mp}]})
    kps = det.people[0].keypoints
    assert kps[INDEX["left_big_toe"], 0] == pytest.approx(32.0)
    assert kps[INDEX["left_small_toe"], 2] == 0


@pytest.mark.parametrize("doc,field", [
    ({"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": _coco(16)}]}, "people[0].keypoints"),
    ({"image_size": [640, 480], "people": [{"format": "coco18", "keypoints": _coco()}]}, "people[0].format"),
    ({"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": _coco(c=0.0)}]}, "people[0].keypoints"),
    ({"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": _coco(x=5000.0)}]}, "people[0].keypoints[0]"),
    ({"image_size": [640, 480], "people": []}, "people"),
    ({"image_size": [640], "people": []}, "image_size"),
    ({"people": [{"format": "coco17", "keypoints": _coco()}]}, "image_size"),
    ({"image_size": [640, 480], "camera": {"fx": 1, "fy": 1, "cx": 1}, "people": []}, "camera.cy"),
    ({"image_size": [640, 480], "objects": [{"category": "chair", "bbox": [10, 10, 10, 50]}]}, "objects[0].bbox"),
    ({"image_size": [640, 480], "camera_tilt": [0.2, 0.0], "people": [{"format": "coco17", "keypoints": _coco()}]},
     "camera_tilt"),
    ({"image_size": [640, 480], "camera_tilt": {"pitch": 0.2}, "people": [{"format": "coco17", "keypoints": _coco()}]},
     "camera_tilt.roll"),
    ({"image_size": [640, 480], "camera_tilt": {"pitch": 15, "roll": 0},
      "people": [{"format": "coco17", "keypoints": _coco()}]}, "camera_tilt.pitch"),
    ({"image_size": [640, 480], "camera_tilt": {"pitch": 0.2, "roll": 0, "sigma": 0},
      "people": [{"format": "coco17", "keypoints": _coco()}]}, "camera_tilt.sigma"),
    ({"image_size": [640, 480], "camera_tilt": {"pitch": 0.2, "roll": 0, "yaw": 0},
      "people": [{"format": "coco17", "keypoints": _coco()}]}, "camera_tilt.yaw"),
    ({"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": _coco(), "sources": "movenet"}]},
     "people[0].sources"),
    ({"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": _coco(), "scores": {"movenet": 1.5}}]},
     "people[0].scores.movenet"),
    ({"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": _coco(), "scores": [0.5]}]},
     "people[0].scores"),
    ({"image_size": [640, 480], "objects": [{"category": "chair", "bbox": [10, 10, 60, 50], "source": 3}]},
     "objects[0].source"),
    ({"image_size": [640, 480], "objects": [{"category": "chair", "bbox": [10, 10, 60, 50], "label": "x" * 65}]},
     "objects[0].label"),
])
def test_bad_input_names_the_field(doc, field):
    with pytest.raises(InputError) as info:
        parse_detections(doc)
    assert info.value.field == field


def test_a_person_says_which_detectors_found_it():
    doc = {"image_size": [640, 480], "people": [
        {"format": "coco17", "keypoints": _coco(), "sources": ["blazepose", "movenet"],
         "scores": {"blazepose": 0.97, "movenet": 0.41}},
        {"format": "coco17", "keypoints": _coco()}]}
    first, second = parse_detections(doc).people
    assert first.sources == ("blazepose", "movenet")
    assert dict(first.scores) == {"blazepose": 0.97, "movenet": 0.41}
    assert second.sources == () and second.scores == ()


def test_nan_and_infinite_keypoints_are_rejected():
    kps = _coco()
    kps[3][1] = float("nan")
    with pytest.raises(InputError, match=r"people\[0\].keypoints\[3\]\[1\]"):
        parse_detections({"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": kps}]})
    kps[3][1] = float("inf")
    with pytest.raises(InputError, match="finite"):
        parse_detections({"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": kps}]})


def test_load_detections_file_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_detections(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_detections(bad)
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": _coco(x=1)}]}))
    assert len(load_detections(good).people) == 1


def test_camera_tilt_is_read_in_radians_with_a_default_spread():
    from holoscene.io import DEFAULT_TILT_SIGMA

    doc = {"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": _coco()}],
           "camera_tilt": {"pitch": 0.26, "roll": -0.02}}
    tilt = parse_detections(doc).camera_tilt
    assert (tilt.pitch, tilt.roll) == (0.26, -0.02)
    assert tilt.sigma == pytest.approx(np.radians(1.0)) and tilt.sigma == DEFAULT_TILT_SIGMA
    doc["camera_tilt"]["sigma"] = 0.05
    assert parse_detections(doc).camera_tilt.sigma == 0.05
    del doc["camera_tilt"]
    assert parse_detections(doc).camera_tilt is None
