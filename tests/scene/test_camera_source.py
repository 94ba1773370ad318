"""result.json says where the camera came from (camera.source, camera.intrinsics_source), and a
tilt read from the lines steers the initial camera as its spread says."""

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from holoscene.fit_scene import SceneFitConfig
from holoscene.io import parse_detections
from holoscene.reconstruct import ReconstructConfig, camera_source, reconstruct, result_json

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "scene_sitting.json"
FAST = ReconstructConfig(stage1=replace(SceneFitConfig(), iterations=5, sdf_resolution=24), stage2=False)


def _objects_only(**extra) -> dict:
    doc = json.loads(EXAMPLE.read_text())
    doc["people"] = []
    return {**doc, **extra}


@pytest.fixture(scope="module")
def model():
    from holoscene.body.anny_model import get_anny_body

    return get_anny_body()


def test_camera_source_in_result_json(model):
    lines_tilt = {"pitch": 0.10, "roll": -0.05, "sigma": 0.002, "roll_sigma": 0.001, "source": "lines"}
    cases = {
        "scene": _objects_only(),
        "lines": _objects_only(camera_tilt=lines_tilt,
                               camera={"fx": 700.0, "fy": 700.0, "cx": 320.0, "cy": 240.0, "source": "lines"}),
    }
    results = {name: result_json(reconstruct(parse_detections(doc), model, FAST)) for name, doc in cases.items()}
    assert {n: r["camera"]["source"] for n, r in results.items()} == {"scene": "scene", "lines": "lines"}
    assert results["scene"]["camera"]["intrinsics_source"] == "given"  # the example carries a camera
    assert results["lines"]["camera"]["intrinsics_source"] == "lines"
    assert results["lines"]["camera"]["fx"] == 700.0
    # a tight tilt holds the camera where it says; the scene alone (pitch about 0.27) does not
    cam = results["lines"]["camera"]
    assert abs(cam["pitch"] - 0.10) < math.radians(0.5) and abs(cam["roll"] + 0.05) < math.radians(0.5)
    assert abs(results["scene"]["camera"]["pitch"] - 0.10) > math.radians(5.0)
    # what the evidence supports: with the lines' tight tilt about its spreads (the boxes add
    # a little; the robust loss's curvature off its centre takes a little), from the scene alone
    # degrees, and the camera height's spread in centimetres
    assert 0.8 * 0.002 < cam["pitch_sigma"] <= 1.01 * 0.002 and 0.8 * 0.001 < cam["roll_sigma"] <= 1.01 * 0.001
    scene_cam, scene_floor = results["scene"]["camera"], results["scene"]["floor"]
    assert math.radians(0.5) < scene_cam["pitch_sigma"] < math.radians(10.0)
    assert math.radians(0.2) < scene_cam["roll_sigma"] < math.radians(5.0)
    assert 0.02 < scene_floor["height_sigma"] < 0.6
    assert results["lines"]["floor"]["height_sigma"] < scene_floor["height_sigma"]  # the tilt pins the height too
    measured = parse_detections(_objects_only(camera_tilt={"pitch": 0.1, "roll": 0.0}))
    assert camera_source(measured) == "tilt" and measured.camera_tilt.roll_sigma is None
    default = parse_detections({k: v for k, v in _objects_only().items() if k != "camera"})
    assert default.intrinsics_source == "default"
