"""Each loss: value against a naive reference or an analytic case, and a gradient that is
non-zero and moves the estimate the right way (the released code's lesson, NOTES.md section 2)."""

import math

import numpy as np
import pytest
import torch

from holoscene.camera import Intrinsics
from holoscene.losses import joint as LJ
from holoscene.losses import scene as LS
from holoscene.scene import sdf
from holoscene.scene.boxes import box_corners_world
from holoscene.scene.templates import builtin_templates

INTR = Intrinsics(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)


def _box_grids(n):
    (box,) = builtin_templates("other")
    grid = sdf.load_or_build(box, 24)
    return sdf.stack_grids([grid] * n)


def _naive_reprojection(corners, boxes):
    total = 0.0
    for c, b in zip(corners.tolist(), boxes.tolist()):
        u = [INTR.fx * x / z + INTR.cx for x, _, z in c]
        v = [INTR.fy * y / z + INTR.cy for _, y, z in c]
        pred = [min(max(min(u), 0), 640), min(max(min(v), 0), 480), min(max(max(u), 0), 640), min(max(max(v), 0), 480)]
        for p, t in zip(pred, b):
            e = abs(p - t)
            total += 0.5 * e * e if e < 1.0 else e - 0.5
    return total / len(boxes)


def test_box_reprojection_matches_naive_and_pulls_toward_the_box():
    centre = torch.tensor([[0.2, 0.3, 4.0], [-0.5, 0.1, 3.0]], requires_grad=True)
    size = torch.tensor([[0.6, 0.8, 0.6], [1.0, 0.7, 0.5]])
    corners = box_corners_world(centre, size, torch.tensor([0.3, -0.2]))  # used as camera-frame boxes
    target = torch.tensor([[300.0, 200.0, 380.0, 330.0], [150.0, 180.0, 260.0, 300.0]])
    loss = LS.box_reprojection(corners, target, INTR)
    assert float(loss.detach()) == pytest.approx(_naive_reprojection(corners.detach(), target), rel=1e-5)
    loss.backward()
    step = centre.detach() - 1e-3 * centre.grad
    moved = LS.box_reprojection(box_corners_world(step, size, torch.tensor([0.3, -0.2])), target, INTR)
    assert float(moved) < float(loss)


def test_box_reprojection_gradient_direction():
    centre = torch.tensor([[0.0, 0.0, 4.0]], requires_grad=True)
    size = torch.tensor([[0.5, 0.5, 0.5]])
    corners = box_corners_world(centre, size, torch.zeros(1))
    # the detected box lies to the right of the projection: the box must move to +x
    LS.box_reprojection(corners, torch.tensor([[400.0, 205.0, 470.0, 275.0]]), INTR).backward()
    assert centre.grad[0, 0] < 0


def _two_overlapping(overlap):
    grids, h = _box_grids(2)
    centre = torch.tensor([[0.0, 0.0, 0.0], [1.0 - overlap, 0.0, 0.0]], requires_grad=True)
    size = torch.ones(2, 3)
    return grids, h, centre, size, torch.zeros(2)


def test_object_penetration_value_and_gradient():
    cells = LS.cell_lattice(8)
    weight = torch.ones(2, cells.shape[0])
    grids, h, centre, size, yaw = _two_overlapping(0.25)
    loss = LS.object_penetration(cells, weight, grids, h, centre, size, yaw)
    # naive: the depth of each of box 0's cells inside box 1 (centred at x = 0.75) is its distance
    # to box 1's nearest face; the sum is the same for both objects, so the mean equals it
    local = cells.numpy() - np.array([0.75, 0.0, 0.0])
    depth = 0.5 - np.abs(local).max(axis=1)  # > 0 inside box 1: distance to its nearest face
    expected = float(np.sum(depth.clip(min=0) ** 2))
    assert float(loss) == pytest.approx(expected, rel=0.1)
    loss.backward()
    assert centre.grad[0, 0] > 0 and centre.grad[1, 0] < 0  # descent pushes the boxes apart
    grids, h, centre, size, yaw = _two_overlapping(-0.05)
    assert float(LS.object_penetration(cells, weight, grids, h, centre, size, yaw)) == 0.0


def test_object_penetration_ignores_cells_outside_own_mesh():
    cells = LS.cell_lattice(8)
    grids, h, centre, size, yaw = _two_overlapping(0.25)
    weight = torch.ones(2, cells.shape[0])
    weight[:, cells[:, 0] > 0.0] = 0.0  # only the left halves count: box 1's left half overlaps
    loss = LS.object_penetration(cells, weight, grids, h, centre, size, yaw)
    assert float(loss) > 0
    weight[1] = 0.0
    weight[0, cells[:, 0] <= 0.0] = 1.0  # box 0's left half is far from box 1
    assert float(LS.object_penetration(cells, weight * (cells[:, 0] <= 0), grids, h, centre, size, yaw)) == 0.0


def test_object_ground():
    centre = torch.tensor([[0.0, -1.0, -3.0], [1.0, -1.4, -4.0]], requires_grad=True)
    size = torch.tensor([[1.0, 0.8, 1.0], [1.0, 0.4, 1.0]])
    floor = torch.tensor(-1.5, requires_grad=True)
    loss = LS.object_ground(centre, size, floor)
    assert float(loss) == pytest.approx((0.1 + 0.1) / 2)
    loss.backward()
    assert centre.grad[0, 1] > 0 and centre.grad[1, 1] < 0  # first floats (down), second sinks (up)
    assert float(floor.grad) == pytest.approx(0.0)


def test_body_ground():
    verts = torch.tensor([[0.0, -1.40, -3.0], [0.0, 0.2, -3.0]], requires_grad=True)
    floor = torch.tensor(-1.5, requires_grad=True)
    loss = LJ.body_ground(verts, floor)
    assert float(loss) == pytest.approx(0.1)
    loss.backward()
    assert verts.grad[0, 1] > 0 and float(verts.grad[1].abs().sum()) == 0.0
    assert float(floor.grad) < 0  # the floor rises toward the feet too


def test_geman_mcclure():
    r = torch.tensor([0.0, 0.01, 0.05, 10.0])
    out = LJ.geman_mcclure(r, 0.05)
    np.testing.assert_allclose(out.numpy(), [0.0, 0.0025 * 1e-4 / (1e-4 + 0.0025), 0.0025 / 2, 0.0025], rtol=1e-3)


def test_contact_pulls_facing_vertices_onto_the_surface():
    grids, h = _box_grids(1)
    centre, size, yaw = torch.zeros(1, 3), torch.ones(1, 3), torch.zeros(1)
    pts = torch.tensor([[0.0, 0.53, 0.0]], requires_grad=True)  # 3 cm above the top face
    down = torch.tensor([[0.0, -1.0, 0.0]])
    loss = LJ.contact(pts, down, grids, h, centre, size, yaw)
    assert float(loss) == pytest.approx(float(LJ.geman_mcclure(torch.tensor(0.03), 0.05)), rel=0.05)
    loss.backward()
    assert pts.grad[0, 1] > 0  # descent moves the vertex down onto the top
    up = torch.tensor([[0.0, 1.0, 0.0]])  # same vertex, normal facing away: no contact
    assert float(LJ.contact(pts, up, grids, h, centre, size, yaw)) == 0.0
    tilted = torch.tensor([[0.0, -math.cos(math.radians(60)), math.sin(math.radians(60))]])
    assert float(LJ.contact(pts, tilted, grids, h, centre, size, yaw)) == 0.0  # 60 > 45 degrees


def test_body_scene_penetration_pushes_out_through_the_nearest_face():
    grids, h = _box_grids(2)
    centre = torch.tensor([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]], requires_grad=True)
    size = torch.tensor([[2.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    verts = torch.tensor([[0.0, 0.42, 0.0], [3.0, 3.0, 3.0]], requires_grad=True)
    loss = LJ.body_scene_penetration(verts, grids, h, centre, size, torch.zeros(2))
    assert float(loss) == pytest.approx(0.08**2, rel=0.1)
    loss.backward()
    assert verts.grad[0, 1] < 0 and abs(float(verts.grad[0, 0])) < 1e-3  # out through the top
    assert float(verts.grad[1].abs().sum()) == 0.0
    assert centre.grad[0, 1] > 0  # or the object moves down, away from the vertex


def test_object_in_body_against_a_ball_and_its_gradient():
    """Points of a plate inside a 30 cm ball (vertices and outward normals of an icosphere):
    depth^2 summed against the exact 0.3 - |p| of each point inside; the gradient pushes the
    points out and the ball away, and points outside or far away add nothing."""
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    verts = torch.tensor(ball.vertices, dtype=torch.float64, requires_grad=True)
    normals = torch.tensor(ball.vertex_normals, dtype=torch.float64)
    pts = torch.tensor([[0.0, 0.1, 0.0], [0.2, 0.0, 0.05], [0.0, 0.31, 0.0], [2.0, 0.0, 0.0]],
                       dtype=torch.float64, requires_grad=True)
    loss = LJ.object_in_body(pts, verts, normals)
    exact = sum((0.3 - float(np.linalg.norm(p))) ** 2 for p in pts.detach().numpy()[:2])
    assert float(loss) == pytest.approx(exact, rel=0.03)
    loss.backward()
    outward = pts.detach()[0] / pts.detach()[0].norm()
    assert float(pts.grad[0] @ outward) < 0  # descending the loss moves the point outward
    assert float(pts.grad[2:].abs().sum()) == 0.0
    assert float(verts.grad.abs().sum()) > 0.0
    none = LJ.object_in_body(torch.zeros(0, 3, dtype=torch.float64), verts, normals)
    assert float(none) == 0.0


def _object_in_body_reference(pts, verts, normals, max_depth=0.25):
    """Brute force: the full (M, V) distance matrix, no pruning."""
    d = ((pts[:, None, :] - verts[None]) ** 2).sum(-1).sqrt()
    dist, nearest = d.min(dim=1)
    near = dist < max_depth
    depth = torch.relu(-((pts[near] - verts[nearest[near]]) * normals[nearest[near]]).sum(-1))
    return (depth**2).sum()


def test_object_in_body_pruning_matches_the_full_distance_matrix():
    """Scattered points around and far from a ball: the box pruning of object_in_body must
    give the brute-force value and gradients (the points that count straddle the ball)."""
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    verts = torch.tensor(ball.vertices + [0.4, -0.2, 1.0], dtype=torch.float64, requires_grad=True)
    normals = torch.tensor(ball.vertex_normals, dtype=torch.float64)
    g = torch.Generator().manual_seed(7)
    pts = (torch.rand(3, 400, 3, generator=g, dtype=torch.float64) * 3.0 - 1.5 + torch.tensor([0.4, -0.2, 1.0],
           dtype=torch.float64)).requires_grad_(True)
    loss = LJ.object_in_body(pts, verts, normals)
    loss.backward()
    pts_ref, verts_ref = pts.detach().clone().requires_grad_(True), verts.detach().clone().requires_grad_(True)
    ref = _object_in_body_reference(pts_ref.reshape(-1, 3), verts_ref, normals)
    ref.backward()
    assert float(ref) > 1e-3  # some points are inside
    assert float(loss) == pytest.approx(float(ref), rel=1e-9)
    assert torch.allclose(pts.grad, pts_ref.grad, atol=1e-12) and torch.allclose(verts.grad, verts_ref.grad, atol=1e-12)
    far = LJ.object_in_body(pts.detach() + 10.0, verts, normals)
    assert float(far) == 0.0
    # two vertex clusters 4 m apart: a point midway is inside their box but near neither
    pair = torch.tensor([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0]], dtype=torch.float64)
    midway = torch.tensor([[2.0, 0.0, 0.0]], dtype=torch.float64)
    assert float(LJ.object_in_body(midway, pair, torch.tensor([[1.0, 0, 0], [-1.0, 0, 0]],
                                                              dtype=torch.float64))) == 0.0


def _object_penetration_dense(cells_unit, cell_weight, grids, h, centre, size, yaw):
    """Every object's every cell against every other object (no pruning): the reference."""
    from holoscene.scene.sdf import sdf_and_normal_to_boxes, yaw_matrix

    o = centre.shape[0]
    cells_world = centre[:, None, :] + torch.einsum("oij,ocj->oci", yaw_matrix(yaw), cells_unit[None] * size[:, None, :])
    dist, _ = sdf_and_normal_to_boxes(cells_world.reshape(-1, 3), grids, h, centre, size, yaw)
    dist = dist.view(o, o, -1).masked_fill(torch.eye(o, dtype=torch.bool)[:, :, None], float("inf")).min(dim=0).values
    return (torch.relu(-dist) ** 2 * cell_weight).sum(dim=1).mean()


def test_object_penetration_pruning_matches_the_dense_sum():
    """Four yawed, sized boxes (two overlapping pairs, one of them only through a corner after
    yaw, one box alone) and random own-mesh masks: value and gradients equal the dense sum."""
    cells = LS.cell_lattice(8)
    grids, h = _box_grids(4)
    g = torch.Generator().manual_seed(2)
    weight = (torch.rand(4, cells.shape[0], generator=g) > 0.3).to(torch.float32)
    centre = torch.tensor([[0.0, 0.0, 0.0], [0.9, 0.1, 0.3], [3.0, 0.0, 0.0], [3.95, 0.0, 0.9]], requires_grad=True)
    size = torch.tensor([[1.2, 0.8, 1.0], [0.8, 1.0, 0.6], [1.0, 1.0, 1.0], [1.0, 0.5, 1.0]], requires_grad=True)
    yaw = torch.tensor([0.3, -0.5, 0.0, 0.785], requires_grad=True)
    ours = LS.object_penetration(cells, weight, grids, h, centre, size, yaw)
    grads = torch.autograd.grad(ours, (centre, size, yaw))
    ref = _object_penetration_dense(cells, weight, grids, h, centre, size, yaw)
    grads_ref = torch.autograd.grad(ref, (centre, size, yaw))
    assert float(ref) > 1e-3
    assert float(ours) == pytest.approx(float(ref), rel=1e-5)
    for a, b in zip(grads, grads_ref):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-7)
    far = centre.detach() * 10.0  # pulled apart: nothing overlaps
    assert float(LS.object_penetration(cells, weight, grids, h, far, size, yaw)) == 0.0
