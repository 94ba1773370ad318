"""The synthetic scenes of the scene benchmark: bodies rest on the floor and their furniture."""

import numpy as np
import pytest

from holoscene.camera import world_from_cam
from holoscene.metrics import body_object_penetration
from holoscene.synth.scene import (
    ROOMS,
    StratifiedSceneConfig,
    SynthSceneConfig,
    make_scene,
    placed_mesh,
    sample_stratified_scene,
)


def _world(scene):
    return scene.body_vertices_cam @ world_from_cam(scene.pitch, scene.roll).numpy().T


@pytest.mark.parametrize("seed", [1, 4])
def test_a_seated_body_sits_on_its_seat_with_its_feet_on_the_floor(anny_body, seed):
    """These chairs are too high for their sitters' shins: before the toes could point down the
    lowest body points hung 8.7 cm (seed 1) and 6.6 cm (seed 4, before ground truth had to stay
    within 1 cm of its furniture: its chair is another one now) above the floor. Now the feet
    point down (plantar flexion > 5 deg) until the lowest sole point is on the floor."""
    scene = make_scene(seed, anny_body, interaction="sit")
    verts = _world(scene)
    soles = verts[anny_body.region_vertex_ids("soles").numpy()]
    assert abs(soles[:, 1].min() - scene.floor_y) < 0.005
    assert verts[:, 1].min() >= scene.floor_y - 1e-4
    seat = verts[anny_body.region_vertex_ids("seat").numpy()]
    chair = scene.objects[0]
    assert scene.floor_y + 0.3 < seat[:, 1].min() < chair.centre[1] + chair.size[1] / 2
    depth, _ = body_object_penetration(verts, [placed_mesh(chair.template, chair.centre, chair.size, chair.yaw)])
    assert depth <= SynthSceneConfig().max_gt_penetration_m
    foot = scene.body_params.body_pose[0, anny_body.free_bones.index("foot.L"), 0]
    assert float(foot) > np.radians(5)


def test_a_standing_body_stands_on_the_floor_and_scenes_repeat(anny_body):
    a, b = make_scene(0, anny_body), make_scene(0, anny_body)
    assert a.interaction == "stand"
    np.testing.assert_array_equal(a.body_vertices_cam, b.body_vertices_cam)
    soles = _world(a)[anny_body.region_vertex_ids("soles").numpy()]
    assert abs(soles[:, 1].min() - a.floor_y) < 0.005
    for det in a.detections.objects:
        x1, y1, x2, y2 = det.bbox
        assert 0 <= x1 < x2 <= a.intrinsics.width and 0 <= y1 < y2 <= a.intrinsics.height


def test_the_default_scenes_are_the_benchmarks_own_draws(anny_body):
    """The scene benchmark's tables (seeds 0-159) compare across changes only while the default
    draws stay the same: seed 3's values as they were before the stratified scenes existed."""
    scene = make_scene(3, anny_body)
    assert scene.interaction == "stand"
    assert scene.pitch == pytest.approx(0.117164, abs=1e-6)
    assert scene.floor_y == pytest.approx(-1.580765, abs=1e-6)
    assert [o.template for o in scene.objects] == ["desk/drawers", "chair/arms", "chair/arms"]
    assert scene.detections.camera_given and scene.intrinsics.fx == pytest.approx(800.0)


@pytest.mark.parametrize("seed", [9, 10, 11])
def test_a_stratified_scene_keeps_to_its_strata(anny_body, seed):
    """Seeds 9-11: camera not given (seed // 9 odd), the lowest camera bin, each interaction."""
    cfg = StratifiedSceneConfig()
    drawn = sample_stratified_scene(seed, anny_body, cfg)
    scene, strata = drawn.scene, drawn.strata
    assert strata["interaction"] == scene.interaction == cfg.interactions[seed % 3]
    assert strata["camera height"] == "0.6-1.1m" and 0.6 <= -scene.floor_y <= 1.1
    for dim, label in strata.items():
        assert label in cfg.stratum_labels()[dim]
    seats, tables, furniture = ROOMS[strata["room"]]
    assert all(o.category in furniture + seats + tables for o in scene.objects)
    anchor = scene.objects[0].category
    assert anchor in {"sit": seats, "hand_on_table": tables, "stand": furniture}[scene.interaction]
    # the truth's camera: a field of view in range; the detections carry none, the reader's default
    fov = np.degrees(2 * np.arctan(scene.intrinsics.width / 2 / scene.intrinsics.fx))
    assert 40.0 <= fov <= 90.0
    assert not scene.detections.camera_given
    diagonal = np.hypot(scene.intrinsics.width, scene.intrinsics.height)
    assert scene.detections.intrinsics.fx == pytest.approx(0.6 * diagonal)  # a phone's 26 mm equivalent
    assert scene.detections.intrinsics.fx != pytest.approx(scene.intrinsics.fx, rel=1e-6)  # not the truth
    # the keypoints are the true camera's pixels, whatever the detections claim
    kp = scene.body_keypoints_cam
    uv = kp[:, :2] / kp[:, 2:3] * scene.intrinsics.fx + [scene.intrinsics.cx, scene.intrinsics.cy]
    noise = float(strata["noise"][:-2])
    err = np.linalg.norm(scene.detections.people[0].keypoints[:, :2] - uv, axis=1)
    assert err.mean() < 1e-9 if noise == 0 else 0.5 * noise < err.mean() < 2.5 * noise
    again = sample_stratified_scene(seed, anny_body, cfg)
    np.testing.assert_array_equal(again.scene.body_vertices_cam, scene.body_vertices_cam)
    assert again.strata == strata


def test_a_stratified_scene_with_the_camera_given_carries_the_true_one(anny_body):
    drawn = sample_stratified_scene(0, anny_body)
    assert drawn.strata["camera"] == "given" and drawn.scene.detections.camera_given
    assert drawn.scene.detections.intrinsics == drawn.scene.intrinsics
