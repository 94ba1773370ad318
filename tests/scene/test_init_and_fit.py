import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from holoscene.body.model import root_up
from holoscene.camera import Intrinsics
from holoscene.fit_joint import JointFitConfig, fit_joint, floor_depth_factor, without
from holoscene.fit_scene import SceneFitConfig, SceneState, fit_scene_stage1
from holoscene.losses.scene import projected_boxes
from holoscene.scene.boxes import box_corners_world, world_to_cam
from holoscene.scene.init import SceneInitConfig, initialise_scene, layout_around, solve_boxes
from holoscene.scene.templates import builtin_templates

INTR = Intrinsics(800.0, 800.0, 320.0, 240.0, 640, 480)  # f = the diagonal: the scenes below were laid out for it
PITCH, ROLL, FLOOR = 0.25, 0.03, -1.4


def _scene(sizes, xz, yaws):
    centre = np.array([[x, FLOOR + s[1] / 2, z] for (x, z), s in zip(xz, sizes)])
    corners = world_to_cam(box_corners_world(torch.tensor(centre), torch.tensor(np.array(sizes, float)),
                                             torch.tensor(np.array(yaws, float))), PITCH, ROLL)
    return centre, projected_boxes(corners, INTR).numpy()


SIZES = [(0.56, 0.84, 0.58), (1.36, 0.70, 0.86), (1.82, 0.84, 1.0), (0.64, 0.7, 0.5)]
XZ = [(-1.0, -3.0), (0.8, -4.2), (-0.5, -5.5), (1.2, -2.8)]
YAWS = [0.0, -0.4, 0.1, 0.0]  # the small near-square pieces face the camera: see below


def test_solve_boxes_recovers_centre_and_yaw_with_the_right_size():
    centre, boxes = _scene(SIZES, XZ, YAWS)
    est, yaw = solve_boxes(boxes, np.array(SIZES), INTR, PITCH, ROLL, replace(SceneInitConfig(), yaw_candidates=24))
    assert np.abs(est - centre).max() < 0.05
    err = np.abs((yaw - np.array(YAWS) + math.pi / 2) % math.pi - math.pi / 2)
    assert np.degrees(err).max() < 10


def test_yaw_of_a_small_square_piece_is_not_identifiable_from_its_box():
    # a chair's 2D box is fitted exactly at every yaw: the prior (face the camera) decides
    from holoscene.scene.init import solve_candidates

    _, boxes = _scene(SIZES[:1], XZ[:1], [0.6])
    yaws = np.linspace(-1.2, 1.2, 7)
    _, err = solve_candidates(boxes, np.array(SIZES[:1]), yaws, INTR, PITCH, ROLL, 60)
    assert err.max() < 0.5


def test_a_diverging_yaw_candidate_does_not_spoil_the_others():
    # benchmark seed 104 with a measured tilt: solved together, some candidates of this desk and
    # bookshelf ran off to non-finite centres (the shared L-BFGS line search), and argmin picked a
    # NaN; each object alone converges
    from holoscene.scene.init import solve_candidates
    from holoscene.scene.templates import stack_outlines, templates_for

    # the exact numbers: rounded to 3 decimals they converge together too
    boxes = np.array([[14.23205169913022, 230.30417693033914, 324.44556484004886, 421.44094278317147],
                      [55.39330116840774, 33.082736558096215, 213.77301338814334, 373.1334799106316]])
    pitch, roll = 0.16997612652052493, 0.04798434610520447
    sizes = np.array([[1.38, 0.78, 0.72], [0.9, 1.8, 0.35]])
    outline = stack_outlines([templates_for("desk", None)[0], templates_for("bookshelf", None)[0]])
    yaws = -math.pi / 2 + math.pi * np.arange(12) / 12
    centres, err = solve_candidates(boxes, sizes, yaws, INTR, pitch, roll, 60, outline)
    assert np.isfinite(centres).all() and np.isfinite(err).all()
    for i in range(2):
        _, alone = solve_candidates(boxes[i:i + 1], sizes[i:i + 1], yaws, INTR, pitch, roll, 60, outline[i:i + 1])
        assert err[i].min() <= alone.min() + 0.5  # the best candidate as good as solving it alone


def test_floor_and_camera_from_object_bottoms_robust_to_one_wrong_object():
    _, boxes = _scene(SIZES, XZ, YAWS)
    # boxes alone hold the pitch weakly (the default prior, here 1.1 deg off, pulls it): 0.6 deg
    cfg = replace(SceneInitConfig(), default_pitch=PITCH + 0.02, default_roll=0.0)
    init = initialise_scene(boxes, np.array(SIZES), INTR, None, None, None, cfg)
    assert init.floor_y == pytest.approx(FLOOR, abs=0.04)
    assert init.pitch == pytest.approx(PITCH, abs=math.radians(1.0))
    assert np.abs(init.size / np.array(SIZES) - 1).max() < 0.05
    wrong = np.array(SIZES)
    wrong[1] *= 1.6  # one object's prior is badly off: its bottom lands far from the floor
    # the robust losses' work shows where the boxes are trusted (box_sigma 0.04): a quadratic
    # size cost there puts this floor 36 cm off, the Cauchy one 5 cm. (At the default 0.08 the
    # boxes give way to the priors more: 7 cm robust, and a quadratic solve happens to land close.)
    tight = replace(cfg, floor=replace(cfg.floor, box_sigma=0.04))
    init_bad = initialise_scene(boxes, wrong, INTR, None, None, None, tight)
    assert init_bad.floor_y == pytest.approx(FLOOR, abs=0.06)


def test_a_measured_camera_tilt_pins_pitch_roll_and_with_them_the_floor():
    from holoscene.scene.floor_solve import CameraPrior

    _, boxes = _scene(SIZES, XZ, YAWS)
    sizes = np.array(SIZES) * np.array([1.1, 0.9, 1.05])  # every prior a little off
    cfg = replace(SceneInitConfig(), default_pitch=PITCH + 0.1, default_roll=0.0)
    blind = initialise_scene(boxes, sizes, INTR, None, None, None, cfg)
    # boxes alone: pitch 0.7 deg, roll 1.4 deg off, and the floor 12 cm
    assert abs(blind.floor_y - FLOOR) > 0.10
    tilt = CameraPrior(PITCH + math.radians(0.3), ROLL, math.radians(1.0), math.radians(1.0))
    told = initialise_scene(boxes, sizes, INTR, None, None, None, cfg, measured_tilt=tilt)
    assert abs(math.degrees(told.pitch - PITCH)) < 0.4  # the measurement (0.3 deg off), not the default
    assert abs(math.degrees(told.roll - ROLL)) < 0.2
    assert told.floor_y == pytest.approx(FLOOR, abs=0.04)  # 3 cm


def test_layout_encloses_everything_from_the_floor_up():
    pts = np.array([[0.0, -1.0, -3.0], [2.0, 0.5, -6.0]])
    c, s = layout_around(pts, -1.4, SceneInitConfig())
    lo, hi = c - s / 2, c + s / 2
    assert lo[1] == pytest.approx(-1.4) and hi[1] == pytest.approx(-1.4 + 2.6)
    assert np.all(lo[[0, 2]] < pts.min(0)[[0, 2]]) and np.all(hi[[0, 2]] > pts.max(0)[[0, 2]])


def _state(init_centre, sizes, boxes, yaws, floor_y, prior=None):
    from holoscene.scene.init import SceneInit

    init = SceneInit(np.array(init_centre, float), np.array(sizes, float), np.array(yaws, float), PITCH, ROLL,
                     floor_y, np.zeros(3), np.ones(3))
    templates = [builtin_templates("other")[0]] * len(sizes)
    prior = np.array(sizes if prior is None else prior, float)
    return SceneState(init, prior, templates, boxes, 24, 6)


def test_stage1_refines_a_perturbed_scene_toward_the_boxes():
    centre, boxes = _scene(SIZES[:2], XZ[:2], YAWS[:2])
    start = centre + np.array([[0.15, -0.1, 0.3], [-0.2, 0.1, -0.2]])
    state = _state(start, SIZES[:2], boxes, YAWS[:2], FLOOR)
    before = float(projected_boxes(state.corners_cam(), INTR).sub(torch.tensor(boxes)).abs().mean())
    log = fit_scene_stage1(state, INTR, replace(SceneFitConfig(), iterations=60, optimise_camera=False))
    after = float(projected_boxes(state.corners_cam(), INTR).sub(torch.tensor(boxes)).abs().mean())
    assert after < 0.3 * before and log["losses"]["reprojection"] < 10


def test_stage2_without_a_body_puts_objects_on_the_floor():
    centre, boxes = _scene(SIZES[:2], XZ[:2], YAWS[:2])
    lifted = centre * 0.93  # along the viewing rays: the same boxes in the image, 7 % too close
    state = _state(lifted, np.array(SIZES[:2]) * 0.93, boxes, YAWS[:2], FLOOR, prior=SIZES[:2])
    bottom = lambda: (state.centre[:, 1] - state.size()[:, 1] / 2).detach().numpy()
    gap_before = np.abs(bottom() - FLOOR).mean()
    # lambda3 alone (the hard on-floor constraint off)
    cfg = replace(JointFitConfig(), outer_iterations=20, scene_iterations=20, lr_floor=0.0, objects_on_floor=False)
    fit_joint(state, INTR, None, cfg)
    assert np.abs(bottom() - FLOOR).mean() < 0.4 * gap_before
    state2 = _state(lifted, np.array(SIZES[:2]) * 0.93, boxes, YAWS[:2], FLOOR, prior=SIZES[:2])
    fit_joint(state2, INTR, None, without(replace(cfg, size_prior=0.0), "object_ground"))
    b2 = (state2.centre[:, 1] - state2.size()[:, 1] / 2).detach().numpy()
    assert np.abs(b2 - FLOOR).mean() > 0.8 * gap_before  # switched off: nothing pulls them down
    state3 = _state(lifted, np.array(SIZES[:2]) * 0.93, boxes, YAWS[:2], FLOOR, prior=SIZES[:2])
    fit_joint(state3, INTR, None, without(replace(cfg, size_prior=0.0, objects_on_floor=True), "object_ground"))
    b3 = (state3.centre[:, 1] - state3.size()[:, 1] / 2).detach().numpy()
    assert np.abs(b3 - FLOOR).max() < 1e-5  # the default keeps every box standing on the floor


def test_boxes_on_the_floor_follow_it_inside_the_graph():
    centre, boxes = _scene(SIZES[:2], XZ[:2], YAWS[:2])
    state = _state(centre, SIZES[:2], boxes, YAWS[:2], FLOOR)
    state.on_floor = True
    state.floor_y.requires_grad_(True)
    placed = state.box_centre()
    bottom = placed[:, 1] - state.size()[:, 1] / 2
    assert torch.allclose(bottom, torch.full((2,), FLOOR), atol=1e-6)
    # a box's reprojection pulls on the floor (it did not when the floor only re-placed the boxes
    # after each step, outside autograd) ...
    (projected_boxes(state.corners_cam(), INTR)[:, 3].sum()).backward()
    assert abs(float(state.floor_y.grad)) > 10.0  # px per metre: a lower floor moves the bottoms down
    # ... and the object-ground term has no gradient at all (it is exactly 0 by construction)
    from holoscene.losses.scene import object_ground

    state.floor_y.grad = None
    object_ground(state.box_centre(), state.size(), state.floor_y).backward()
    assert float(state.floor_y.grad) == 0.0
    assert float(state.box_centre(floor_gradient=False)[0, 1]) == pytest.approx(float(placed[0, 1]))


def test_stage2_without_a_body_moves_a_wrong_floor_back_under_the_boxes():
    centre, boxes = _scene(SIZES, XZ, YAWS)
    # the floor (and every box on it) 15 cm too high, sizes right: only the floor explains the boxes
    start = centre + np.array([0.0, 0.15, 0.0])
    state = _state(start, SIZES, boxes, YAWS, FLOOR + 0.15)
    fit_joint(state, INTR, None, replace(JointFitConfig(), outer_iterations=20, scene_iterations=20))
    # before the floor was coupled to the boxes in the graph it got only the rounding noise of
    # lambda3 (|bottom - floor| ~ 1e-8) and stayed 12-15 cm off
    assert float(state.floor_y) == pytest.approx(FLOOR, abs=0.03)
    bottoms = (state.centre[:, 1] - state.size()[:, 1] / 2).detach().numpy()
    assert np.abs(bottoms - float(state.floor_y)).max() < 1e-5


def test_without_rejects_unknown_terms():
    with pytest.raises(ValueError, match="unknown term"):
        without(JointFitConfig(), "gravity")


def _body_keypoints_cam(hips_xz, facing_world, hip_height, sitting=True):
    """23 keypoints of a crude body (camera frame): hips, and knees 0.45 m forward (sitting) or
    below the hips (standing); every other keypoint above the hips."""
    from holoscene.body.keypoints import INDEX, NAMES
    from holoscene.camera import world_from_cam

    f = np.asarray(facing_world, float) / np.linalg.norm(facing_world)
    left = np.cross([0.0, 1.0, 0.0], f)  # the body's left when it faces f (y up)
    hips = np.array([hips_xz[0], FLOOR + hip_height, hips_xz[1]])
    knee = 0.45 * f if sitting else np.array([0.0, -0.45, 0.0])
    kp = np.tile(hips + [0, 0.5, 0], (len(NAMES), 1))
    kp[INDEX["left_hip"]], kp[INDEX["right_hip"]] = hips + 0.1 * left, hips - 0.1 * left
    kp[INDEX["left_knee"]], kp[INDEX["right_knee"]] = hips + 0.1 * left + knee, hips - 0.1 * left + knee
    return kp @ world_from_cam(PITCH, ROLL).numpy()  # world -> camera (R^T x, row vectors)


def test_a_sitting_body_turns_its_seat_and_a_standing_one_does_not():
    from holoscene.scene.init import seat_from_body

    _, boxes = _scene(SIZES, XZ, YAWS)
    sizes = np.array(SIZES, float)
    cfg = SceneInitConfig()
    est, yaw = solve_boxes(boxes, sizes, INTR, PITCH, ROLL, cfg)
    seat, facing = 0, [1.0, 0.0, -0.3]  # mostly along +x: the seat's front must face there too
    hips_xz = (est[seat, 0], est[seat, 2])
    kp = _body_keypoints_cam(hips_xz, facing, 0.5)
    new_c, new_yaw = seat_from_body(est, yaw, boxes, sizes, INTR, PITCH, ROLL, FLOOR, kp, cfg)
    assert new_yaw[seat] == pytest.approx(math.atan2(1.0, -0.3), abs=1e-6)  # front = (sin, cos) of yaw
    np.testing.assert_array_equal(np.delete(new_yaw, seat), np.delete(yaw, seat))  # others untouched
    corners = world_to_cam(box_corners_world(torch.tensor(new_c[seat:seat + 1]), torch.tensor(sizes[seat:seat + 1]),
                                             torch.tensor(new_yaw[seat:seat + 1])), PITCH, ROLL)
    assert np.abs(projected_boxes(corners, INTR).numpy()[0] - boxes[seat]).max() < 25  # still fits its 2D box
    standing = _body_keypoints_cam(hips_xz, facing, 0.9, sitting=False)
    _, same_yaw = seat_from_body(est, yaw, boxes, sizes, INTR, PITCH, ROLL, FLOOR, standing, cfg)
    np.testing.assert_array_equal(same_yaw, yaw)
    far = _body_keypoints_cam((est[seat, 0], est[seat, 2] + 1.5), facing, 0.5)  # sitting on nothing we know
    _, same_yaw = seat_from_body(est, yaw, boxes, sizes, INTR, PITCH, ROLL, FLOOR, far, cfg)
    np.testing.assert_array_equal(same_yaw, yaw)


def test_floor_depth_factor_meets_the_floor_along_the_ray():
    soles = torch.tensor([[0.2, -1.2, 3.0]] * 20 + [[0.2, -1.0, 3.0]] * 50)  # 20 lowest at y = -1.2
    factor = floor_depth_factor(soles, floor_y=-1.5)
    assert factor == pytest.approx(1.25)
    assert float((soles[:20] * factor)[:, 1].mean()) == pytest.approx(-1.5)
    assert floor_depth_factor(torch.tensor([[0.0, 0.2, 2.0]]), floor_y=-1.5) == 1.0  # not below the camera


def test_support_kind_needs_a_sitting_pose_and_an_object_under_the_seat():
    from holoscene.fit_joint import support_kind

    assert support_kind("sitting", 0.03, 0.45) == "seat"
    assert support_kind("sitting+reach_left", 0.03, 0.45) == "seat"
    assert support_kind("standing", 0.03, 0.45) == "feet"  # beside a chair, not on it
    assert support_kind("sitting", math.inf, 0.45) == "feet"  # nothing under the seat (a missed chair)
    assert support_kind("sitting", 0.4, 0.45) == "feet"  # far above anything
    assert support_kind("crouching", 0.03, 0.1) == "feet"
    assert support_kind("sitting", 0.03, 0.1) == "feet"  # sitting on the floor


def test_seat_depth_factor_puts_the_seat_on_the_object_along_the_rays():
    from holoscene.fit_joint import seat_depth_factor

    # a seat surface at world y = -0.8 (signed distance y + 0.8 above it); the seat region's 20
    # lowest points at y = -0.7 and the rest higher: scaled about the camera by 0.8 / 0.7
    seat = torch.tensor([[0.1, -0.7, 3.0]] * 20 + [[0.0, -0.6, 3.1]] * 30)
    factor = seat_depth_factor(seat, lambda p: p[:, 1] + 0.8, max_log=0.25)
    assert factor == pytest.approx(0.8 / 0.7, rel=0.005)
    # bounded: a seat far below the object goes as far as the bound allows, no farther
    assert seat_depth_factor(seat, lambda p: p[:, 1] + 3.0, max_log=0.25) == pytest.approx(math.exp(0.25))
    # already resting on it: the factor stays 1
    assert seat_depth_factor(seat, lambda p: p[:, 1] + 0.7, max_log=0.25) == pytest.approx(1.0)
    # soles at y = -1.15 over a floor at -1.2: farther than 1.2 / 1.15 (+ 3 cm) puts them under it
    soles = torch.tensor([[0.1, -1.15, 2.8]])
    capped = seat_depth_factor(seat, lambda p: p[:, 1] + 0.8, max_log=0.25, soles_world=soles, floor_y=-1.2)
    assert 1.0 < capped <= 1.23 / 1.15 and capped > 1.23 / 1.15 - 0.01


def test_sole_parts_split_each_sole_into_heel_and_toe_halves(anny_body):
    from holoscene.body.keypoints import INDEX
    from holoscene.fit_joint import _sole_parts

    out = anny_body(anny_body.zero_params(1))
    ids = torch.arange(anny_body.num_vertices)
    parts = _sole_parts(anny_body, out, ids)
    soles = anny_body.region_vertex_ids("soles")
    assert set(parts[soles].tolist()) == {0, 1, 2, 3}
    assert bool((parts[torch.isin(ids, soles, invert=True)] == -1).all())
    verts, kp = out.vertices[0], out.keypoints[0]
    for k, side in enumerate(("left", "right")):
        heel, toe = verts[parts == 2 * k], verts[parts == 2 * k + 1]
        assert abs(len(heel) - len(toe)) <= 1  # split at the median
        # the heel half nearer the heel keypoint, the toe half nearer the big toe, on that foot
        assert float((heel - kp[INDEX[f"{side}_heel"]]).norm(dim=1).mean()) < \
            float((toe - kp[INDEX[f"{side}_heel"]]).norm(dim=1).mean())
        assert float((toe - kp[INDEX[f"{side}_big_toe"]]).norm(dim=1).mean()) < 0.1
    whole = _sole_parts(anny_body, out, ids, halves=False)
    assert set(whole[soles].tolist()) == {0, 1}


def test_lean_over_support_brings_the_centre_of_mass_over_the_feet_along_the_ray():
    from holoscene.body.model import axis_angle_to_matrix
    from holoscene.fit_joint import lean_over_support

    floor = -1.4
    soles = torch.tensor([[0.5, floor, -3.0], [0.7, floor, -3.0], [0.6, floor + 0.005, -3.2],
                          [0.6, floor + 0.05, -3.1]], dtype=torch.float64)  # the last one off the band
    pivot = soles[:3].mean(dim=0)
    ray = torch.tensor([pivot[0], 0.0, pivot[2]]) / torch.tensor([pivot[0], 0.0, pivot[2]]).norm()
    side = torch.linalg.cross(torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), ray)
    com = pivot + 0.12 * ray + 0.03 * side + torch.tensor([0.0, 0.9, 0.0], dtype=torch.float64)
    rotvec, got_pivot = lean_over_support(com, soles)
    assert torch.allclose(got_pivot, pivot)
    assert float(rotvec.norm()) == pytest.approx(math.atan2(0.12, 0.9), rel=1e-6)
    moved = axis_angle_to_matrix(rotvec) @ (com - pivot)
    assert float(moved @ ray) == pytest.approx(0.0, abs=1e-9)  # over the support along the ray
    assert float(moved @ side) == pytest.approx(0.03, abs=1e-9)  # across it untouched
    assert float(rotvec @ torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)) == pytest.approx(0.0, abs=1e-12)


def test_a_flat_initial_box_starts_at_a_quarter_of_its_prior():
    from holoscene.fit_scene import MIN_SIZE_FRACTION

    centre, boxes = _scene(SIZES[:2], XZ[:2], YAWS[:2])
    flat = np.array(SIZES[:2], float)
    flat[1, 1] = 7e-9  # as the initialiser gave a cabinet cut by the image's border
    state = _state(centre, flat, boxes, YAWS[:2], FLOOR, prior=SIZES[:2])
    size = state.size().numpy()
    assert size[1, 1] == pytest.approx(MIN_SIZE_FRACTION * SIZES[1][1], rel=1e-5)
    np.testing.assert_allclose(size[0], SIZES[0], rtol=1e-5)  # an ordinary box is untouched


def test_sole_bottom_spans_each_sole_from_heel_to_toes(anny_body):
    from holoscene.body.keypoints import INDEX
    from holoscene.body.model import standing_rest
    from holoscene.fit_joint import sole_bottom

    ids = torch.arange(anny_body.num_vertices)
    rel = sole_bottom(anny_body, ids, 0.008)
    on = ~torch.isnan(rel)
    soles = anny_body.region_vertex_ids("soles")
    assert bool(torch.isin(ids[on], soles).all())  # the bottom is part of the soles
    assert 300 <= int(on.sum()) <= 420  # 182 a sole
    assert float(rel[on].min()) == 0.0 and float(rel[on].max()) <= 0.008
    out = anny_body(standing_rest(anny_body, torch.zeros(anny_body.num_shape)))
    verts, kp = out.vertices[0], out.keypoints[0]
    for side in ("left", "right"):
        heel, toe = kp[INDEX[f"{side}_heel"]], kp[INDEX[f"{side}_big_toe"]]
        axis = (toe - heel) / (toe - heel).norm()
        mine = on & ((verts - heel).norm(dim=1) < 0.3)
        along = (verts[mine] - heel) @ axis
        # from the heel to within 2 cm of the big toe: not the heel pad alone
        assert float(along.min()) < 0.02 and float(along.max()) > float((toe - heel).norm()) - 0.02


def test_lean_angle_is_the_smallest_turn_that_puts_the_centre_of_mass_inside():
    from holoscene.fit_joint import lean_angle

    # a 20 x 30 cm support polygon on the floor y = 0, the centre of mass 1 m up and 15 cm
    # behind its far edge along z; the axis along x turns it in the y-z plane
    support = torch.tensor([[-0.1, -0.15], [0.1, -0.15], [0.1, 0.15], [-0.1, 0.15]], dtype=torch.float64)
    com = torch.tensor([0.0, 1.0, 0.30], dtype=torch.float64)
    pivot = torch.zeros(3, dtype=torch.float64)
    axis = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    theta = lean_angle(com, pivot, axis, support, margin_m=0.03, steps=4001)
    # slow reference: a turn about +x takes (y, z) to (y cos - z sin, y sin + z cos), so
    # z(theta) = 0.30 cos + 1.0 sin must come within 0.15 - 0.03 = 0.12 (theta < 0)
    ref = [t for t in np.linspace(-math.radians(15), math.radians(15), 4001)
           if abs(0.30 * math.cos(t) + 1.0 * math.sin(t)) <= 0.12 + 1e-12]
    want = min(ref, key=abs)
    assert theta == pytest.approx(want, abs=1e-3)
    assert theta < 0
    z = 0.30 * math.cos(theta) + 1.0 * math.sin(theta)
    assert 0.115 <= z <= 0.1205
    # already inside by the margin: no turn; out of reach: the deepest turn, at the bound
    assert lean_angle(torch.tensor([0.0, 1.0, 0.05], dtype=torch.float64), pivot, axis, support, 0.03) == 0.0
    far = lean_angle(torch.tensor([0.0, 0.3, 1.5], dtype=torch.float64), pivot, axis, support, 0.03)
    assert far == pytest.approx(-math.radians(15))


def test_both_feet_target_splits_the_feet_difference_only_when_the_higher_would_leave_the_band():
    from holoscene.fit_joint import both_feet_target

    # feet 1 mm apart: the lowest point goes to the usual 2 mm target
    assert both_feet_target((0.010, 0.011), 0.002, 0.007, 0.003) == pytest.approx(0.002)
    # 6 mm apart: the higher foot would be at 8 mm, so the lowest goes to 1 mm and it to 7 mm
    assert both_feet_target((0.040, 0.034), 0.002, 0.007, 0.003) == pytest.approx(0.001)
    # 12.3 mm apart: the lower foot goes no deeper than 3 mm into the floor (the higher at 9.3 mm)
    assert both_feet_target((0.0, 0.0123), 0.002, 0.007, 0.003) == pytest.approx(-0.003)


def test_the_last_rescale_puts_both_feet_of_a_raised_foot_body_in_the_band(anny_body):
    from holoscene.body.model import standing_rest
    from holoscene.fit_joint import (
        _ankle_rows,
        _feet_lowest,
        _make_body,
        _rescale_onto_floor,
        both_feet_target,
    )

    model = anny_body
    params = standing_rest(model, torch.zeros(model.num_shape))
    up = torch.as_tensor(root_up(model, params), dtype=torch.float32)
    rot = _rotation_taking(up, torch.tensor([0.0, 1.0, 0.0]))
    # the left foot turned a few degrees at the ankle; the body moved 3 m from the camera (the
    # rescale is about the camera, whatever the direction) with its soles below it
    pose = params.body_pose.clone()
    pose[0, _ankle_rows(model)[0], 0] += math.radians(4)
    params = params.with_(body_pose=pose)
    body = _make_body(model, params, None, rot, JointFitConfig())
    body.params = params.with_(transl=params.transl + rot.T @ torch.tensor([0.0, -0.3, -3.0]))
    left, right = _feet_lowest(body, 0.0)
    spread = abs(left - right)
    assert 0.006 < spread < 0.013  # one foot raised by a few mm over the other
    floor_y = min(left, right) - 0.05  # the floor 5 cm under the lowest sole point
    config = JointFitConfig()
    target = both_feet_target((left, right), config.support_target_m, 0.007, config.floor_tolerance_m)
    _rescale_onto_floor(body, floor_y, config, lowest=1, target_m=target, passes=2)
    after = sorted(_feet_lowest(body, floor_y))
    assert after[0] == pytest.approx(target, abs=5e-4)
    assert after[1] <= 0.008 and after[0] >= -0.0035  # both feet within the check's 1 cm band


def test_plant_feet_turns_the_ankles_alone_until_the_soles_lie_flat(anny_body):
    from types import SimpleNamespace

    from holoscene.body.model import standing_rest
    from holoscene.fit_joint import _ankle_rows, _make_body, _plant_feet

    model = anny_body
    rows = _ankle_rows(model)
    assert [model.free_bones[r] for r in rows] == ["foot.L", "foot.R"]
    params = standing_rest(model, torch.zeros(model.num_shape))
    config = JointFitConfig()
    # the world is the camera frame turned so that the rest body stands upright in it
    up = torch.as_tensor(root_up(model, params), dtype=torch.float32)
    rot = _rotation_taking(up, torch.tensor([0.0, 1.0, 0.0]))
    pose = params.body_pose.clone()
    pose[0, rows[0], 0] += math.radians(15)  # the left foot's toes up (or down) by 15 degrees
    pose[0, rows[1], 0] -= math.radians(10)
    body = _make_body(model, params.with_(body_pose=pose), None, rot, config)
    bottom = ~torch.isnan(body.subset_bottom)
    ids = body.subset[bottom]

    def heights(p):
        return (model(p, vertex_ids=ids).vertices[0] @ rot.T)[:, 1]

    floor = float(heights(params).min()) - 0.002  # where the flat rest soles stand
    state = SimpleNamespace(floor_y=torch.tensor(floor))
    before = heights(body.params) - floor
    assert float((before <= 0.01).float().mean()) < 0.6  # the turned feet touch on an edge
    _plant_feet(body, state, config)
    after = heights(body.params) - floor
    assert float((after <= 0.012).float().mean()) > 0.95  # the check's 1 cm band: nearly all of it
    assert float(after.min()) > -0.006  # not pushed into the floor
    # nothing but the ankles moved
    changed = (body.params.body_pose[0] - pose[0]).abs().sum(dim=1) > 0
    assert set(torch.nonzero(changed).squeeze(1).tolist()) <= set(rows)
    assert torch.equal(body.params.global_orient, params.global_orient)


def test_plant_feet_on_a_free_floor_lays_soles_flat_that_a_fixed_floor_too_low_tilts(anny_body):
    """A body standing 25 mm too high for its floor (the ankles higher than a flat foot allows:
    training seed 33 of the scene benchmark, whose soles lay 65-71 % in the check's 1 cm band and
    whose support polygon was a third of the true one): planted on that floor, the feet tip
    down to reach it and stand on an edge; planted on a floor free to move (``free_floor``, the
    rescale onto the floor follows) they lie flat, each sole bottom at one height."""
    from types import SimpleNamespace

    from holoscene.body.model import standing_rest
    from holoscene.fit_joint import _ankle_rows, _make_body, _plant_feet

    model = anny_body
    rows = _ankle_rows(model)
    params = standing_rest(model, torch.zeros(model.num_shape))
    config = JointFitConfig()
    up = torch.as_tensor(root_up(model, params), dtype=torch.float32)
    rot = _rotation_taking(up, torch.tensor([0.0, 1.0, 0.0]))
    pose = params.body_pose.clone()
    pose[0, rows[0], 0] += math.radians(12)
    pose[0, rows[1], 0] -= math.radians(8)
    start = params.with_(body_pose=pose)
    probe = _make_body(model, start, None, rot, config)
    ids = probe.subset[~torch.isnan(probe.subset_bottom)]  # the soles' bottoms

    def heights(p):
        return (model(p, vertex_ids=ids).vertices[0] @ rot.T)[:, 1]

    floor = float(heights(params).min()) - 0.025  # 25 mm under the flat rest soles
    state = SimpleNamespace(floor_y=torch.tensor(floor))
    flat = {}
    for free in (False, True):
        body = _make_body(model, start, None, rot, config)
        _plant_feet(body, state, config, free_floor=free)
        h = heights(body.params)
        flat[free] = float((h - h.min() <= 0.01).float().mean())
        assert torch.equal(body.params.global_orient, params.global_orient)  # the ankles alone
    assert flat[False] < 0.8  # measured 70 %: tipped down onto the floor, on toes or heels
    assert flat[True] > 0.95  # 98 %


def test_level_feet_brings_a_raised_foot_down_to_the_other_with_the_legs_alone(anny_body):
    from holoscene.body.model import standing_rest
    from holoscene.camera import project
    from holoscene.fit_joint import _feet_lowest, _leg_rows, _level_feet, _make_body

    model = anny_body
    rows = _leg_rows(model)
    assert sorted(model.free_bones[r] for r in rows) == sorted(
        f"{b}.{s}" for b in ("upperleg01", "lowerleg01", "foot") for s in "LR")
    params = standing_rest(model, torch.zeros(model.num_shape))
    up = torch.as_tensor(root_up(model, params), dtype=torch.float32)
    rot = _rotation_taking(up, torch.tensor([0.0, 1.0, 0.0]))
    pose = params.body_pose.clone()  # the left leg bent (hip 20, knee 40 degrees): its foot 14 mm up
    pose[0, model.free_bones.index("upperleg01.L"), 0] -= math.radians(20)
    pose[0, model.free_bones.index("lowerleg01.L"), 0] += math.radians(40)
    config = JointFitConfig()
    body = _make_body(model, params.with_(body_pose=pose), None, rot, config)
    body.params = body.params.with_(transl=body.params.transl + rot.T @ torch.tensor([0.0, 0.0, -3.5]))
    floor = min(_feet_lowest(body, 0.0))
    state = SimpleNamespace(floor_y=torch.tensor(floor))
    before = _feet_lowest(body, floor)
    assert 0.012 < abs(before[0] - before[1]) < 0.05  # the left foot 1-5 cm up
    intr = Intrinsics(fx=900.0, fy=900.0, cx=320.0, cy=240.0, width=640, height=480)
    with torch.no_grad():
        uv0 = project(model(body.params).keypoints[0], intr)
    spread = _level_feet(body, state, config, intr)
    after = _feet_lowest(body, floor)
    assert spread == pytest.approx(abs(before[0] - before[1]))
    assert abs(after[0] - after[1]) < 0.004  # within the last rescale's split
    with torch.no_grad():
        moved = (project(model(body.params).keypoints[0], intr) - uv0).norm(dim=1)
    # the image evidence held: the drop itself is 4 px at the feet; the bent knee and toes move
    # up to 9 px (without the hold, 0 per px^2: 30 px)
    assert float(moved.max()) < 10.0
    free = _make_body(model, params.with_(body_pose=pose), None, rot, config)
    free.params = free.params.with_(transl=free.params.transl + rot.T @ torch.tensor([0.0, 0.0, -3.5]))
    _level_feet(free, state, replace(config, level_feet_hold=0.0), intr)
    with torch.no_grad():
        assert float((project(model(free.params).keypoints[0], intr) - uv0).norm(dim=1).max()) > 20.0
    changed = (body.params.body_pose[0] - pose[0]).abs().sum(dim=1) > 0
    assert set(torch.nonzero(changed).squeeze(1).tolist()) <= set(rows)
    level = _level_feet(body, state, config, intr)  # already level: nothing to do
    assert level == 0.0


def test_onto_floor_levels_the_legs_then_rescales_both_feet_into_the_band(anny_body):
    from holoscene.body.model import standing_rest
    from holoscene.fit_joint import _feet_lowest, _make_body, _onto_floor

    model = anny_body
    params = standing_rest(model, torch.zeros(model.num_shape))
    up = torch.as_tensor(root_up(model, params), dtype=torch.float32)
    rot = _rotation_taking(up, torch.tensor([0.0, 1.0, 0.0]))
    pose = params.body_pose.clone()  # the left foot 1-5 cm up, as a lean leaves it
    pose[0, model.free_bones.index("upperleg01.L"), 0] -= math.radians(20)
    pose[0, model.free_bones.index("lowerleg01.L"), 0] += math.radians(40)
    config = JointFitConfig()
    intr = Intrinsics(fx=900.0, fy=900.0, cx=320.0, cy=240.0, width=640, height=480)

    def sunk_body():
        body = _make_body(model, params.with_(body_pose=pose), None, rot, config)
        body.params = body.params.with_(transl=body.params.transl + rot.T @ torch.tensor([0.0, 0.0, -3.5]))
        return body

    floor = min(_feet_lowest(sunk_body(), 0.0)) + 0.02  # the lower foot 20 mm into the floor
    state = SimpleNamespace(floor_y=torch.tensor(floor))
    body = sunk_body()
    factor = _onto_floor(body, state, config, intr)
    lows = _feet_lowest(body, floor)
    assert factor < 0.995  # nearer the camera: up out of the floor
    assert -config.floor_tolerance_m <= min(lows) <= config.support_target_m + 1e-4
    assert max(lows) <= config.both_feet_high_m + 1e-4  # both feet in the check's band
    unlevelled = sunk_body()  # no intrinsics: the rescale alone, which keeps the feet's difference
    _onto_floor(unlevelled, state, config, None)
    lows = _feet_lowest(unlevelled, floor)
    assert abs(lows[0] - lows[1]) > 0.012
    assert min(lows) == pytest.approx(-config.floor_tolerance_m, abs=1.5e-3)  # pressed in to split it
    resting = _make_body(model, params, None, rot, config)  # both feet 1 mm up: left as it is
    before = resting.params
    state_resting = SimpleNamespace(floor_y=torch.tensor(min(_feet_lowest(resting, 0.0)) - 0.001))
    assert _onto_floor(resting, state_resting, config, intr) == 1.0
    assert resting.params is before


def test_settle_leaves_a_body_resting_within_the_floor_tolerance():
    from holoscene.fit_joint import settle_needed

    config = JointFitConfig()  # tolerance 3 mm under, target 2 mm over, the other foot 7 mm
    assert not settle_needed((-0.0016, 0.004), 0.002, config)  # resting: left where it is
    assert settle_needed((-0.0045, 0.004), 0.002, config)  # too deep
    assert settle_needed((0.003, 0.004), 0.002, config)  # floating
    assert settle_needed((0.0, 0.009), 0.002, config)  # the other foot out of the split
    assert settle_needed((-0.0016, 0.004), 0.002, replace(config, settle_dead_band=False))


def _rotation_taking(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(3, 3) the smallest rotation taking unit ``a`` to unit ``b``."""
    from holoscene.body.model import axis_angle_to_matrix

    axis = torch.linalg.cross(a, b)
    angle = torch.atan2(axis.norm(), a @ b)
    return axis_angle_to_matrix(axis / axis.norm().clamp(min=1e-12) * angle)


def test_a_lean_into_a_table_is_cut_back_until_the_body_is_clear_of_it():
    from holoscene.body.model import axis_angle_to_matrix
    from holoscene.fit_joint import _clear_of_objects

    # a box 1.36 wide, 0.70 high, 0.86 deep; a "hand" 5 cm in front of its near face and 10 cm
    # under its top, 0.95 m in front of a pivot on the floor: leaning about x swings it along z
    size = np.array(SIZES[1], float)
    centre, boxes = _scene([tuple(size)], XZ[1:2], [0.0])
    state = _state(centre, [tuple(size)], boxes, [0.0], FLOOR)
    near_z = XZ[1][1] + size[2] / 2
    pivot = torch.tensor([XZ[1][0], FLOOR, near_z + 1.0], dtype=torch.float64)
    hand = torch.tensor([[XZ[1][0], FLOOR + 0.60, near_z + 0.05]])
    axis = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)

    def depth(points, theta):  # slow reference: depth inside the exact box, 0 outside
        turn = axis_angle_to_matrix(axis * theta)
        q = ((points.double() - pivot) @ turn.T + pivot).numpy() - centre[0]
        return float(max(0.0, (size / 2 - np.abs(q)).min(axis=1).max()))

    def expected(points, theta, allowance=0.005):  # the first of theta, theta / 2, ... (4 halvings), then 0
        limit = depth(points, 0.0) + allowance
        for k in range(5):
            if depth(points, theta / 2**k) <= limit:
                return theta / 2**k
        return 0.0

    for points, theta in ((hand, math.radians(-10)), (hand, math.radians(10)),
                          (hand + torch.tensor([0.0, 0.0, -0.07]), math.radians(-10))):
        want = expected(points, theta)
        got = _clear_of_objects(state, points, pivot, axis, theta, allowance_m=0.005)
        assert got == pytest.approx(want), (theta, got, want)
    # the cases mean something: into the table the lean is cut, away from it it is not
    assert expected(hand, math.radians(-10)) == pytest.approx(math.radians(-5))
    assert expected(hand, math.radians(10)) == pytest.approx(math.radians(10))
    # by default no deeper at all (the hand inside by 2 cm may not go in farther)
    inside = hand + torch.tensor([0.0, 0.0, -0.07])
    for points in (hand, inside):
        want = expected(points, math.radians(-10), allowance=0.0)
        assert _clear_of_objects(state, points, pivot, axis, math.radians(-10)) == pytest.approx(want)
    assert expected(inside, math.radians(-10), allowance=0.0) == 0.0


def test_support_depth_is_the_centre_of_mass_distance_inside_the_sole_polygon(anny_body):
    from types import SimpleNamespace

    from scipy.spatial import ConvexHull

    from holoscene.body.model import standing_rest
    from holoscene.fit_joint import _make_body, support_depth
    from holoscene.losses import physics as LP

    model = anny_body
    params = standing_rest(model, torch.zeros(model.num_shape))
    up = torch.as_tensor(root_up(model, params), dtype=torch.float32)
    rot = _rotation_taking(up, torch.tensor([0.0, 1.0, 0.0]))
    body = _make_body(model, params, None, rot, JointFitConfig())
    verts = (model(params, vertex_ids=body.subset).vertices[0] @ rot.T).double()
    floor = float(verts[body.subset_foot >= 0, 1].min()) - 0.001
    state = SimpleNamespace(floor_y=torch.tensor(floor))
    got = support_depth(body, state, 0.01)
    # slow reference: the distance from the centre of mass to the densely sampled boundary of the
    # hull of the in-band sole points, positive inside
    com = LP.centre_of_mass(verts, body.subset_volume.double(), body.subset_count.double())[[0, 2]].numpy()
    soles = verts[body.subset_foot >= 0].numpy()
    band = soles[soles[:, 1] - floor <= 0.01][:, [0, 2]]
    ring = band[ConvexHull(band).vertices]
    t = np.linspace(0.0, 1.0, 400)[:, None]
    boundary = np.concatenate([a + t * (b - a) for a, b in zip(ring, np.roll(ring, -1, axis=0))])
    distance = np.linalg.norm(boundary - com, axis=1).min()
    assert got == pytest.approx(distance, abs=2e-4)
    assert got > 0.02  # a body standing at rest: well inside its feet
    # 3 cm above the floor, no sole point is in the 1 cm band
    assert support_depth(body, SimpleNamespace(floor_y=torch.tensor(floor - 0.03)), 0.01) == -math.inf


def test_lean_rotation_turns_about_the_ray_only_where_it_must():
    from holoscene.body.model import axis_angle_to_matrix
    from holoscene.fit_joint import lean_rotation

    # the ray along -z (pivot at the origin, straight ahead): axis x turns in the y-z plane (along
    # the ray), side axis z turns in the x-y plane (across it); support 20 x 30 cm
    support = torch.tensor([[-0.1, -0.15], [0.1, -0.15], [0.1, 0.15], [-0.1, 0.15]], dtype=torch.float64)
    pivot = torch.zeros(3, dtype=torch.float64)
    axis, side = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64), torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64)
    com = torch.tensor([0.12, 1.0, 0.05], dtype=torch.float64)  # 2 cm outside across the ray
    rv = lean_rotation(com, pivot, axis, side, support, 0.02, math.radians(10), math.radians(5), steps=41, side_steps=21)
    # slow reference: every grid point by hand, the cheapest one 2 cm inside
    best = None
    for a in np.linspace(-math.radians(10), math.radians(10), 41):
        for s in np.linspace(-math.radians(5), math.radians(5), 21):
            v = torch.tensor(a * axis.numpy() + s * side.numpy())
            p = (axis_angle_to_matrix(v) @ com)[[0, 2]].numpy()
            inside = min(0.1 - abs(p[0]), 0.15 - abs(p[1]))
            cost = abs(a) + 3 * abs(s)
            if inside >= 0.02 and (best is None or cost < best[0] - 1e-12):
                best = (cost, v)
    assert best is not None
    assert torch.allclose(rv, best[1], atol=1e-9)
    assert abs(float(rv @ side)) > 0  # it had to turn about the ray
    # along the ray only, the same centre of mass stays outside whatever the angle
    along = lean_rotation(com, pivot, axis, side, support, 0.02, math.radians(10), 0.0, steps=41, side_steps=1)
    p = (axis_angle_to_matrix(along) @ com)[[0, 2]]
    assert float(p[0]) > 0.1 - 1e-9


def test_seat_along_ray_moves_a_sitter_to_the_nearest_depth_with_its_chair_under_it():
    from holoscene.fit_joint import seat_along_ray
    from holoscene.scene.inferred import object_under

    # a box (the "other" template, a full box) 0.56 x 0.84 x 0.58 with its top at FLOOR + 0.84;
    # a seat patch 3 cm over that height and 0.5 m nearer the camera than the box's centre, on
    # the ray through it: only farther along the ray is it over the footprint (grown 0.1 m)
    size = SIZES[0]
    centre, boxes = _scene([size], XZ[:1], [0.0])
    state = _state(centre, [size], boxes, [0.0], FLOOR)
    config = JointFitConfig()
    target = torch.tensor([XZ[0][0], FLOOR + size[1] + 0.03, XZ[0][1]], dtype=torch.float64)
    mid = target * (1.0 - 0.5 / float(target.norm()))
    offsets = torch.tensor([[dx, 0.0, dz] for dx in (-0.1, 0.0, 0.1) for dz in (-0.1, 0.0, 0.1)], dtype=torch.float64)
    seat = (mid + offsets).float()

    def reference(points, steps=51):  # the first factor by |log| whose seat centre is over the grown footprint
        logs = np.linspace(-config.max_rescale, config.max_rescale, steps)
        for f in np.exp(logs[np.argsort(np.abs(logs), kind="stable")]):
            p = points.double().numpy() * f
            if object_under(p.mean(axis=0)[[0, 2]], centre, np.array([size]), np.zeros(1), config.seat_search_m) \
                    is not None and p[:, 1].min() - FLOOR > 0.2:
                return f
        return None

    found = seat_along_ray(seat, "sitting", state, config)
    want = reference(seat)
    assert found is not None and want is not None
    factor, obj = found
    assert obj == 0 and factor == pytest.approx(want)
    # farther, by about the distance to the grown footprint's near edge over the seat's distance
    edge = (0.5 - size[2] / 2 - config.seat_search_m) / float(mid.norm())
    assert 1.0 + edge - 0.011 < factor < 1.0 + edge + 0.011
    # the seat scaled by that factor is over the object: the support test now says "seat"
    assert seat_along_ray((seat.double() * factor).float(), "sitting", state, config)[0] == pytest.approx(1.0)
    # a standing body is never moved onto a seat, and a chair beyond the rescale bound is not found
    assert seat_along_ray(seat, "standing", state, config) is None
    far = (target * (1.0 - 2.0 / float(target.norm())) + offsets).float()
    assert reference(far) is None and seat_along_ray(far, "sitting", state, config) is None


def _standing_keypoints(lean_deg: float) -> np.ndarray:
    """(23, 3) camera-frame keypoints of a straight standing body 3.5 m ahead, leaning
    ``lean_deg`` sideways (about the world z axis), every keypoint on its ankle-to-head line."""
    from holoscene.camera import world_from_cam

    up = np.array([math.sin(math.radians(lean_deg)), math.cos(math.radians(lean_deg)), 0.0])
    foot = np.array([0.3, FLOOR, -3.5])
    heights = np.full(23, 1.6)  # face
    heights[[5, 6]], heights[[11, 12]], heights[[13, 14]], heights[[15, 16]] = 1.4, 0.9, 0.5, 0.0
    heights[17:] = 0.0  # feet
    world = foot + heights[:, None] * up
    return world @ world_from_cam(PITCH, ROLL).numpy()  # world = cam @ R^T


def test_a_body_prior_far_from_the_boxes_is_gated_to_its_heavy_tailed_solve():
    """A standing body fitted leaning 20 degrees sideways rolls the camera by degrees through its
    sharp soft-L1 prior; "gated" takes the heavy-tailed solve there (the boxes' roll) and, for a
    body that agrees with the boxes, returns the soft solve bit for bit."""
    _, boxes = _scene(SIZES, XZ, YAWS)
    sizes = np.array(SIZES)
    base = replace(SceneInitConfig(), default_pitch=PITCH, default_roll=0.0)
    tails = {t: replace(base, body_prior_tail=t) for t in ("soft_l1", "cauchy", "gated")}

    def camera(kp, cfg):
        init = initialise_scene(boxes, sizes, INTR, None, kp, None, cfg)
        return init.pitch, init.roll, init.floor_y

    boxes_only = camera(None, base)
    far = _standing_keypoints(20.0)
    soft, heavy, gated = (camera(far, tails[t]) for t in ("soft_l1", "cauchy", "gated"))
    assert abs(math.degrees(soft[1] - boxes_only[1])) > 5.0
    assert gated == heavy and abs(math.degrees(gated[1] - boxes_only[1])) < 1.0
    assert abs(gated[2] - FLOOR) < abs(soft[2] - FLOOR)
    near = _standing_keypoints(0.3)
    assert camera(near, tails["gated"]) == camera(near, tails["soft_l1"])
    with pytest.raises(ValueError, match="body_prior_tail"):
        camera(near, replace(base, body_prior_tail="huber"))
