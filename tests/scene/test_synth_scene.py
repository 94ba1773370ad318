"""The synthetic scenes of the scene benchmark: bodies rest on the floor and their furniture."""

import numpy as np
import pytest

from holoscene.camera import world_from_cam
from holoscene.metrics import body_object_penetration
from holoscene.synth.scene import SynthSceneConfig, make_scene, placed_mesh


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
