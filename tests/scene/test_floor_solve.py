"""The joint camera + boxes-on-the-floor solve, the templates' outlines and the body's root up."""

import math

import numpy as np
import torch

from holoscene.camera import Intrinsics, pitch_roll_from_up, world_from_cam
from holoscene.losses.scene import projected_boxes
from holoscene.scene.boxes import box_corners_world, place_points, world_to_cam
from holoscene.scene.floor_solve import CameraPrior, FloorSolveConfig, solve_on_floor
from holoscene.scene.templates import builtin_templates, stack_outlines

INTR = Intrinsics.default_for_image(640, 480)
PITCH, ROLL, FLOOR = 0.22, -0.03, -1.45
SIZES = np.array([(0.56, 0.84, 0.58), (1.36, 0.70, 0.86), (1.82, 0.84, 1.0), (0.64, 0.7, 0.5)])
XZ = np.array([(-1.0, -3.0), (0.8, -4.2), (-0.5, -5.5), (1.2, -2.8)])
YAWS = np.array([0.0, -0.4, 0.1, 0.3])


def _boxes(sizes=SIZES, pitch=PITCH, roll=ROLL, floor=FLOOR):
    centre = np.column_stack([XZ[:, 0], floor + sizes[:, 1] / 2, XZ[:, 1]])
    corners = world_to_cam(box_corners_world(torch.tensor(centre), torch.tensor(sizes), torch.tensor(YAWS)),
                           pitch, roll)
    return centre, projected_boxes(corners, INTR).numpy()


def test_boxes_on_the_floor_with_wrong_size_priors_recover_the_camera():
    centre, boxes = _boxes()
    rng = np.random.default_rng(3)
    prior = SIZES * rng.uniform(0.88, 1.12, SIZES.shape)  # priors 12 % off, as a category's spread
    start = XZ + 0.3
    sol = solve_on_floor(boxes, prior, YAWS, start, prior, PITCH + 0.03, ROLL, -1.2, INTR, True,
                         [CameraPrior(PITCH, ROLL, 0.05, 0.05)], None, FloorSolveConfig())
    assert abs(sol.floor_y - FLOOR) < 0.06
    assert abs(sol.pitch - PITCH) < math.radians(0.8)
    # every box stands on the floor, within 20 cm of the truth (it started 42 cm off)
    assert np.allclose(sol.centre[:, 1] - sol.size[:, 1] / 2, sol.floor_y, atol=1e-9)
    assert np.linalg.norm(sol.centre - centre, axis=1).max() < 0.2


def test_camera_fixed_rows_are_independent_and_costs_rank_the_right_yaw():
    _, boxes = _boxes()
    sol = solve_on_floor(boxes[1:2].repeat(2, 0), SIZES[1:2].repeat(2, 0), np.array([YAWS[1], YAWS[1] + 1.0]),
                         XZ[1:2].repeat(2, 0), SIZES[1:2].repeat(2, 0), PITCH, ROLL, FLOOR, INTR, False, [], None,
                         FloorSolveConfig())
    assert sol.floor_y == FLOOR and sol.pitch == PITCH
    assert sol.cost[0] < 0.05 < sol.cost[1]  # the true yaw fits at its prior size; 1 rad off does not
    assert np.allclose(sol.centre[0], [XZ[1, 0], FLOOR + SIZES[1, 1] / 2, XZ[1, 1]], atol=0.02)


def test_a_body_foot_on_the_floor_sets_the_height_without_objects():
    # no objects: the camera height comes from a foot point 4 m away, the angles from the prior
    rot = world_from_cam(PITCH, ROLL).numpy()
    foot = rot.T @ np.array([0.3, FLOOR, -4.0])
    sol = solve_on_floor(np.zeros((0, 4)), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2)), np.ones((0, 3)),
                         PITCH, ROLL, -1.0, INTR, True, [CameraPrior(PITCH, ROLL, 0.01, 0.01)], foot,
                         FloorSolveConfig())
    assert abs(sol.floor_y - FLOOR) < 0.01


def test_two_people_s_feet_at_two_depths_give_the_pitch_that_one_foot_cannot():
    # no objects, a weak pitch prior 6 degrees off: one foot sets the height only, two feet 2.5
    # and 6 m away (two people) pull the floor plane, hence the pitch, to the truth (before the
    # foot term held over the horizon the solve escaped to a floor above both feet, 30 deg off)
    rot = world_from_cam(PITCH, ROLL).numpy()
    feet = np.stack([rot.T @ np.array([0.3, FLOOR, -2.5]), rot.T @ np.array([-0.4, FLOOR, -6.0])])
    prior = [CameraPrior(PITCH + math.radians(6.0), ROLL, 0.15, 0.01)]

    def solve(foot):
        return solve_on_floor(np.zeros((0, 4)), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2)), np.ones((0, 3)),
                              PITCH + math.radians(6.0), ROLL, -1.0, INTR, True, prior, foot, FloorSolveConfig())

    one, two = solve(feet[0]), solve(feet)
    assert abs(one.pitch - PITCH) > math.radians(5.5)  # the prior decides it
    assert abs(two.pitch - PITCH) < math.radians(1.0)  # measured 0.78: the prior still pulls a little
    assert abs(two.floor_y - FLOOR) < 0.08
    # a (1, 3) array is the single foot point
    assert solve(feet[:1]).pitch == one.pitch


def test_the_outline_bounds_the_placed_mesh_image_box_where_the_box_corners_do_not():
    tmpl = next(t for t in builtin_templates("table") if t.name == "table/pedestal")
    centre, size, yaw = torch.tensor([[0.2, -1.0, -3.0]]), torch.tensor([[1.2, 0.75, 0.8]]), torch.tensor([0.4])
    mesh = torch.tensor(tmpl.vertices)[None]
    truth = projected_boxes(world_to_cam(place_points(mesh, centre, size, yaw), PITCH, ROLL), INTR)
    outline = torch.tensor(stack_outlines([tmpl]))
    by_outline = projected_boxes(world_to_cam(place_points(outline, centre, size, yaw), PITCH, ROLL), INTR)
    by_corners = projected_boxes(world_to_cam(box_corners_world(centre, size, yaw), PITCH, ROLL), INTR)
    assert torch.allclose(by_outline, truth, atol=1e-4)
    assert (by_corners - truth).abs().max() > 10.0  # a pedestal's foot lies inside its box's bottom


def test_stacked_outlines_pad_by_repeating_a_point():
    chair, toilet = builtin_templates("chair")[0], builtin_templates("toilet")[0]
    stacked = stack_outlines([chair, toilet])
    assert stacked.shape == (2, max(len(chair.outline), len(toilet.outline)), 3)
    assert np.all(np.abs(stacked) <= 0.5 + 1e-9)
    assert len(np.unique(stacked[0], axis=0)) == len(chair.outline)


def test_root_up_of_an_upright_body_is_the_world_up(anny_body):
    from scipy.spatial.transform import Rotation

    from holoscene.body.model import BodyParams, root_up
    from holoscene.synth.scene import _FLIP

    model = anny_body
    rwc = world_from_cam(PITCH, ROLL).numpy()
    for yaw in (0.0, 1.0, -2.0):
        rot = rwc.T @ Rotation.from_euler("y", yaw).as_matrix() @ _FLIP  # upright in the world, turned by yaw
        params = BodyParams(global_orient=torch.tensor(Rotation.from_matrix(rot).as_rotvec()[None], dtype=torch.float32),
                            transl=torch.zeros(1, 3), body_pose=model.modes["sitting"][None].clone(),
                            shape=torch.zeros(1, model.num_shape))
        up = root_up(model, params)
        p, r = pitch_roll_from_up(up)
        assert abs(p - PITCH) < math.radians(1.0) and abs(r - ROLL) < math.radians(1.0)


def test_camera_covariance_is_the_least_squares_covariance_of_a_linear_model():
    """The slow reference: for y = a t + b + c t^2 with noise sigma, the objective
    sum((residual / sigma)^2) has the covariance sigma^2 (X^T X)^-1 (X the design matrix); the
    block of two of its parameters, the third marginalised out, is that matrix's block."""
    import torch

    from holoscene.scene.floor_solve import camera_covariance

    rng = np.random.default_rng(0)
    t = np.linspace(-1.0, 2.0, 25)
    design = np.stack([t, np.ones_like(t), t * t], axis=1)
    sigma = 0.3
    y = design @ np.array([0.7, -0.2, 0.1]) + sigma * rng.standard_normal(len(t))
    fit = np.linalg.lstsq(design, y, rcond=None)[0]
    xt, yt = torch.tensor(design), torch.tensor(y)
    objective = lambda p: (((yt - xt @ p) / sigma) ** 2).sum()
    cov = camera_covariance(objective, torch.tensor(fit), slice(0, 2))
    expected = sigma**2 * np.linalg.inv(design.T @ design)[:2, :2]
    np.testing.assert_allclose(cov, expected, rtol=1e-9)
    # a parameter the objective does not see: no covariance
    assert camera_covariance(lambda p: objective(p[:3]), torch.tensor([*fit, 0.0]), slice(0, 2)) is None


def _camera_only(priors):
    return solve_on_floor(np.zeros((0, 4)), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2)), np.ones((0, 3)),
                          PITCH, ROLL, FLOOR, INTR, True, priors, None, FloorSolveConfig())


def _leaned_up(lean_rad: float, body_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World up leaned by ``lean_rad`` toward the camera about the floor axis across the ray to
    ``body_world``, and that ray, both in the camera frame."""
    from scipy.spatial.transform import Rotation

    rot = world_from_cam(PITCH, ROLL).numpy()
    flat = body_world * np.array([1.0, 0.0, 1.0])
    axis = np.cross([0.0, 1.0, 0.0], flat / np.linalg.norm(flat))
    up_world = Rotation.from_rotvec(lean_rad * axis).apply([0.0, 1.0, 0.0])
    return rot.T @ up_world, rot.T @ body_world


def test_an_up_prior_along_the_optical_axis_is_the_pitch_and_roll_prior():
    """On the axis, the elevation toward the ray is minus the pitch and the direction seen
    along it is the roll: both forms give one solution."""
    default = CameraPrior(0.15, 0.0, 0.15, 0.05)
    body = (PITCH + 0.06, ROLL - 0.02, 0.10, 0.02)
    plain = _camera_only([default, CameraPrior(*body)])
    on_axis = _camera_only([default, CameraPrior(*body, ray=(0.0, 0.0, 1.0))])
    assert abs(plain.pitch - on_axis.pitch) < 1e-7 and abs(plain.roll - on_axis.roll) < 1e-7
    assert abs(plain.roll - (ROLL - 0.02)) > 1e-3  # (both priors acted: the answer is neither's alone)


def test_a_body_leaning_along_its_own_ray_off_the_axis_does_not_roll_the_camera():
    """A body 40 degrees to the side leans 15 degrees toward the camera (the lean a 2D fit
    hardly sees): read as pitch and roll, that lean rolls the camera by degrees; along its ray
    the sharp roll spread holds the true roll."""
    body_world = np.array([3.0, FLOOR + 0.9, -3.6])  # 40 degrees off the optical axis
    up_cam, ray_cam = _leaned_up(math.radians(15.0), body_world)
    bp, br = pitch_roll_from_up(up_cam)
    assert abs(br - ROLL) > math.radians(8)  # the lean shows in the angles as a roll
    default = CameraPrior(PITCH, ROLL, 0.15, 0.05)
    # the sharp spread alone (a non-standing body's prior: nothing on the lean)
    angles = _camera_only([default, CameraPrior(bp, br, None, 0.02)])
    along = _camera_only([default, CameraPrior(bp, br, None, 0.02, ray=tuple(ray_cam))])
    assert abs(angles.roll - ROLL) > math.radians(6)
    assert abs(along.roll - ROLL) < math.radians(0.05) and abs(along.pitch - PITCH) < math.radians(0.05)
    # with the loose spread on the lean too, the lean moves the camera a little, in both angles
    # (off the axis, leaning along the ray is a turn about pitch and roll), far less than 0.02
    angles = _camera_only([default, CameraPrior(bp, br, 0.10, 0.02)])
    along = _camera_only([default, CameraPrior(bp, br, 0.10, 0.02, ray=tuple(ray_cam))])
    assert abs(along.roll - ROLL) < 0.5 * abs(angles.roll - ROLL)


def _solve_with_body_prior(body: CameraPrior | None):
    _, boxes = _boxes()
    priors = [CameraPrior(0.15, 0.0, 0.15, 0.05)] + ([] if body is None else [body])
    return solve_on_floor(boxes, SIZES, YAWS, XZ, SIZES, PITCH, ROLL, FLOOR, INTR, True, priors, None,
                          FloorSolveConfig())


def test_a_heavy_tailed_body_prior_far_from_the_boxes_lets_the_boxes_set_the_camera():
    """A body fitted leaning 20 degrees sideways (its roll prior 17 spreads off): with soft L1 it
    rolls the camera by almost all of that against four boxes and sinks the floor 39 cm; heavy
    tailed (Cauchy) its pull fades and the camera stays within half a degree of what the boxes
    and the default prior give without it. Where the prior agrees with the boxes both losses
    give the same camera."""
    boxes_only = _solve_with_body_prior(None)
    far = (PITCH, ROLL + math.radians(20.0), 0.10, 0.02)  # pitch, roll and their spreads
    soft = _solve_with_body_prior(CameraPrior(*far))
    heavy = _solve_with_body_prior(CameraPrior(*far, heavy_tailed=True))
    assert abs(soft.roll - ROLL) > math.radians(15.0) and abs(soft.floor_y - FLOOR) > 0.3
    assert abs(heavy.roll - boxes_only.roll) < math.radians(0.6)
    assert abs(heavy.floor_y - FLOOR) < 0.02
    near = (PITCH + 0.01, ROLL + 0.01, 0.10, 0.02)
    a = _solve_with_body_prior(CameraPrior(*near))
    b = _solve_with_body_prior(CameraPrior(*near, heavy_tailed=True))
    assert abs(a.roll - b.roll) < math.radians(0.1) and abs(a.pitch - b.pitch) < math.radians(0.1)
    assert abs(b.roll - boxes_only.roll) > math.radians(0.3)  # the prior acted
