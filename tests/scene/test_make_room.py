"""Stage II's last step: the objects slide out of each other, and only as far as they must."""

from dataclasses import replace

import numpy as np
import torch
import trimesh

from holoscene.camera import Intrinsics
from holoscene.fit_joint import JointFitConfig, fit_joint
from holoscene.fit_scene import SceneState
from holoscene.losses.scene import projected_boxes
from holoscene.scene.boxes import box_corners_world, world_to_cam
from holoscene.scene.init import SceneInit
from holoscene.scene.templates import builtin_templates
from holoscene.synth.scene import placed_mesh

INTR = Intrinsics.default_for_image(640, 480)
PITCH, ROLL, FLOOR = 0.2, 0.0, -1.3
SIZES = np.array([[1.4, 0.76, 0.7], [0.9, 1.8, 0.35]])
TEMPLATES = [builtin_templates("desk")[0], builtin_templates("bookshelf")[0]]


def _state(gap_m: float) -> SceneState:
    """A desk and a bookshelf side by side on the floor 3.5 m away, ``gap_m`` apart along x
    (negative: the shelf's side that far inside the desk's side panel); the detected boxes are
    their own projections, so the image does not tell them apart."""
    centre = np.array([[0.3, FLOOR + 0.38, -3.5], [0.3 - 0.7 - 0.45 - gap_m, FLOOR + 0.9, -3.5]])
    yaw = np.zeros(2)
    corners = world_to_cam(box_corners_world(torch.tensor(centre), torch.tensor(SIZES), torch.tensor(yaw)),
                           PITCH, ROLL)
    boxes = projected_boxes(corners, INTR).numpy()
    init = SceneInit(centre, SIZES.copy(), yaw, PITCH, ROLL, FLOOR, np.zeros(3), np.ones(3))
    return SceneState(init, SIZES.copy(), TEMPLATES, boxes, 24, 6)


def _exact_overlap(state: SceneState) -> float:
    """The slow reference: the deepest of 20 000 surface points of each object inside the
    other's exactly placed mesh (trimesh), metres."""
    c, s, y = state.centre.detach().numpy(), state.size().detach().numpy(), state.yaw.numpy()
    meshes = [placed_mesh(t.name, c[k], s[k], float(y[k])) for k, t in enumerate(TEMPLATES)]
    pts = [trimesh.sample.sample_surface(m, 20000, seed=0)[0] for m in meshes]
    return max(trimesh.proximity.signed_distance(meshes[1], pts[0]).max(),
               trimesh.proximity.signed_distance(meshes[0], pts[1]).max())


def test_overlapping_objects_are_slid_apart_by_about_the_overlap():
    config = replace(JointFitConfig(), outer_iterations=0)  # the last step alone
    state = _state(-0.012)
    start = state.centre.detach().clone()
    assert _exact_overlap(state) > 0.01
    _, log = fit_joint(state, INTR, None, config)
    assert log["room"]["steps"] > 0 and log["room"]["before_mm"] > 10
    assert _exact_overlap(state) < config.clear_trigger_m + 1e-3
    moved = (state.centre.detach() - start)
    assert float(moved[:, 1].abs().max()) < 1e-6  # along the floor only
    # they part along x (the overlap's axis), by about the overlap, not more
    assert float(moved[1, 0] - moved[0, 0]) < -0.008
    assert float(moved[:, [0, 2]].norm(dim=1).sum()) < 0.05


def test_objects_apart_or_the_step_off_are_not_moved():
    apart = _state(0.02)
    start = apart.centre.detach().clone()
    _, log = fit_joint(apart, INTR, None, replace(JointFitConfig(), outer_iterations=0))
    assert log["room"]["steps"] == 0 and torch.equal(apart.centre.detach(), start)
    off = _state(-0.012)
    _, log = fit_joint(off, INTR, None, replace(JointFitConfig(), outer_iterations=0, clear_iterations=0))
    assert log["room"] == {} and _exact_overlap(off) > 0.01


def test_the_step_gives_up_after_a_few_steps_that_do_not_move_the_deepest_violation():
    """A violation that the first ``clear_stall_steps`` steps do not make ``clear_stall_m``
    shallower stops the step there (a sitter sunk into its seat from above: no slide lifts
    it). A shelf 5 cm into a desk, both held by their boxes, creeps out over all 60 steps; asked
    for a 1 m gain in the first ten, the step stops after 11."""
    base = replace(JointFitConfig(), outer_iterations=0)
    _, log = fit_joint(_state(-0.05), INTR, None, base)
    assert log["room"]["steps"] == base.clear_iterations and log["room"]["after_mm"] < log["room"]["before_mm"] - 1
    _, log = fit_joint(_state(-0.05), INTR, None, replace(base, clear_stall_m=1.0))
    assert log["room"]["steps"] == base.clear_stall_steps + 1
    assert log["room"]["after_mm"] < log["room"]["before_mm"]  # it moved, not by enough


def test_a_sitters_seat_region_may_rest_in_its_seat_and_nothing_else_may():
    """A sitter rests on its seat: the vertices that sit (the seat and the backs of the thighs)
    are no violation inside the seat object, the others are (a shin in the seat's front edge:
    training seed 7), at their exact depth; the seat's own points inside the body do not count."""
    from holoscene.fit_joint import _room_terms

    state = _state(0.05)
    state.on_floor = True
    top = float(state.centre[0, 1] + SIZES[0, 1] / 2)
    # a 10 cm cube "body" whose bottom is 1.5 cm inside the desk's 4 cm top
    cube = trimesh.creation.box((0.1, 0.1, 0.1))
    verts = torch.tensor(cube.vertices + [0.3, top + 0.05 - 0.015, -3.5], dtype=torch.float32)
    normals = torch.tensor(cube.vertex_normals, dtype=torch.float32)
    bottom = verts[:, 1] < top
    assert int(bottom.sum()) == 4
    terms, deepest = _room_terms(state, verts, normals, 0.0)
    assert abs(float(terms["body_in_object"]) - 4 * 0.015**2) < 1e-6  # its 4 bottom corners
    assert deepest >= 0.015 - 1e-4
    terms, deepest = _room_terms(state, verts, normals, 0.0, seat=(0, bottom))
    assert float(terms["body_in_object"]) == 0.0 and float(terms["object_in_body"]) == 0.0 and deepest <= 0.0
    half = bottom & (verts[:, 0] < 0.3)  # two of the four corners sit, two do not
    terms, deepest = _room_terms(state, verts, normals, 0.0, seat=(0, half))
    assert abs(float(terms["body_in_object"]) - 2 * 0.015**2) < 1e-6 and abs(deepest - 0.015) < 1e-3
