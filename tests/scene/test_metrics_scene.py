import math

import numpy as np
import pytest
import trimesh

from holoscene.metrics import body_object_penetration, contact_score, iou_2d, iou_3d


def _naive_iou_3d(a, b, n=200_000, seed=0):
    """Monte Carlo reference: sample the union's bounding box, test membership of each box."""
    rng = np.random.default_rng(seed)
    ext = max(np.max(a[1]), np.max(b[1])) * 2
    lo = np.minimum(a[0], b[0]) - ext
    hi = np.maximum(a[0], b[0]) + ext
    p = rng.uniform(lo, hi, (n, 3))

    def inside(box):
        c, s, yaw = box
        d = p - c
        cs, sn = math.cos(yaw), math.sin(yaw)
        x = d[:, 0] * cs - d[:, 2] * sn  # world -> local: R_y(yaw)^T
        z = d[:, 0] * sn + d[:, 2] * cs
        return (np.abs(x) <= s[0] / 2) & (np.abs(d[:, 1]) <= s[1] / 2) & (np.abs(z) <= s[2] / 2)

    ia, ib = inside(a), inside(b)
    return (ia & ib).sum() / max((ia | ib).sum(), 1)


def test_iou_3d_analytic():
    unit = (np.zeros(3), np.ones(3), 0.0)
    assert iou_3d(unit, unit) == pytest.approx(1.0)
    assert iou_3d(unit, (np.array([0.5, 0, 0]), np.ones(3), 0.0)) == pytest.approx(1 / 3)
    assert iou_3d(unit, (np.array([0, 0.5, 0]), np.ones(3), math.pi / 2)) == pytest.approx(1 / 3)
    assert iou_3d(unit, (np.array([2.0, 0, 0]), np.ones(3), 0.3)) == 0.0
    octagon = 2 * (math.sqrt(2) - 1)
    assert iou_3d(unit, (np.zeros(3), np.ones(3), math.pi / 4)) == pytest.approx(octagon / (2 - octagon))


def test_iou_3d_matches_monte_carlo():
    rng = np.random.default_rng(3)
    for _ in range(5):
        a = (rng.normal(0, 0.2, 3), rng.uniform(0.4, 1.5, 3), rng.uniform(-3, 3))
        b = (a[0] + rng.normal(0, 0.3, 3), rng.uniform(0.4, 1.5, 3), rng.uniform(-3, 3))
        assert iou_3d(a, b) == pytest.approx(_naive_iou_3d(a, b), abs=0.01)


def test_iou_2d():
    assert iou_2d([0, 0, 10, 10], [5, 0, 15, 10]) == pytest.approx(1 / 3)
    assert iou_2d([0, 0, 10, 10], [20, 20, 30, 30]) == 0.0


def test_penetration_and_contact_with_exact_meshes():
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    verts = np.array([[0.0, 0.45, 0.0], [0.0, 0.2, 0.0], [3.0, 0.0, 0.0], [0.0, 0.51, 0.0]])
    depth, noncol = body_object_penetration(verts, [box])
    assert depth == pytest.approx(0.3, abs=1e-6)  # the vertex at y = 0.2 is 0.3 below the top face
    assert noncol == pytest.approx(0.5)
    assert contact_score(verts[2:3], [box]) == 0.0
    assert contact_score(verts[3:4], [box], threshold_m=0.02) == 1.0


def test_penetration_counts_a_thin_object_through_the_body():
    """A 4 cm plate through a 30 cm ball: no ball vertex is deeper than 2 cm inside the plate,
    but the plate's middle is 30 cm inside the ball. The winding-number inside test agrees with
    trimesh's ray test (the slow reference) on the same samples."""
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    plate = trimesh.creation.box((1.0, 0.04, 1.0))
    vertex_only, _ = body_object_penetration(ball.vertices, [plate])
    assert vertex_only <= 0.02 + 1e-9
    both, _ = body_object_penetration(ball.vertices, [plate], ball.faces)
    assert 0.27 < both <= 0.3 + 1e-9
    pts, _ = trimesh.sample.sample_surface(plate, max(1000, int(plate.area * 10_000)), seed=0)
    lo, hi = ball.bounds
    pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
    inside = ball.contains(pts)
    _, dist, _ = trimesh.proximity.closest_point(ball, pts[inside])
    assert both == pytest.approx(float(dist.max()), abs=1e-9)
    apart = plate.copy()
    apart.apply_translation([0.0, 1.0, 0.0])
    assert body_object_penetration(ball.vertices, [apart], ball.faces)[0] == 0.0


def _solid_angle_winding(points, vertices, faces):
    """Slow reference: the sum of the solid angles the triangles subtend, over 4 pi (Van Oosterom
    and Strackee), one point at a time."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    out = []
    for p in np.asarray(points, dtype=np.float64):
        a, b, c = tri[:, 0] - p, tri[:, 1] - p, tri[:, 2] - p
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = la * lb * lc + (a * b).sum(1) * lc + (a * c).sum(1) * lb + (b * c).sum(1) * la
        out.append(np.arctan2(det, den).sum() / (2 * np.pi))
    return np.array(out)


def test_winding_number_matches_the_solid_angle_sum_and_the_ray_test():
    """On a ball and on two overlapping boxes joined into one self-intersecting mesh (winding 2
    where they overlap), the ray-crossing count equals the solid-angle sum and trimesh's test."""
    from holoscene.metrics import winding_number

    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    pts = np.random.default_rng(1).uniform(-0.4, 0.4, (300, 3))
    w = winding_number(pts, ball.vertices, ball.faces, cell_m=0.05)
    np.testing.assert_array_equal(w, np.round(_solid_angle_winding(pts, ball.vertices, ball.faces)))
    np.testing.assert_array_equal(w > 0, ball.contains(pts))
    assert 0 < (w == 1).sum() < len(pts) and set(np.unique(w)) == {0, 1}
    a, b = trimesh.creation.box((0.4, 0.4, 0.4)), trimesh.creation.box((0.4, 0.4, 0.4))
    b.apply_translation([0.2, 0.1, 0.05])
    verts, faces = np.vstack([a.vertices, b.vertices]), np.vstack([a.faces, b.faces + len(a.vertices)])
    pts = np.random.default_rng(2).uniform(-0.35, 0.55, (400, 3))
    w = winding_number(pts, verts, faces, cell_m=0.03)
    np.testing.assert_array_equal(w, np.round(_solid_angle_winding(pts, verts, faces)))
    assert {0, 1, 2} <= set(np.unique(w))


def test_object_in_body_ignores_points_under_a_fold_of_the_skinned_body(anny_body):
    """The Stage II body of benchmark scene 10 (a seated fit, tests/scene/data/seated_fold.json)
    folds over itself at the hips: chair-seat points 7.6-8.0 cm under it lie behind their
    closest body face, so the face-normal test read the chair as 8 cm inside the body. They are
    outside by the winding number (the ray count, the solid-angle sum and trimesh's test agree);
    a 1 cm plate there reads 0, and a plate between the hip joints reads its depth (the
    face-normal test missed that one: under the fold its closest face faces it)."""
    import json
    from pathlib import Path

    import torch

    from holoscene.body.model import BodyParams
    from holoscene.metrics import object_in_body_depth, winding_number

    doc = json.loads((Path(__file__).parent / "data" / "seated_fold.json").read_text())
    params = BodyParams(*(torch.tensor([doc[k]], dtype=torch.float32)
                          for k in ("global_orient", "transl", "body_pose", "shape")))
    with torch.no_grad():
        out = anny_body(params)
    verts, joints = out.vertices[0].double().numpy(), out.keypoints[0].double().numpy()
    faces = anny_body.faces.numpy()
    body = trimesh.Trimesh(verts, faces, process=False)
    pts = np.array(doc["points"])
    closest, dist, tri = trimesh.proximity.closest_point(body, pts)
    behind = np.einsum("ij,ij->i", pts - closest, body.face_normals[tri]) < 0.0
    assert behind.all() and dist.min() > 0.07  # the face-normal test: all 7-8 cm "inside"
    assert not body.contains(pts).any()
    np.testing.assert_array_equal(winding_number(pts, verts, faces), 0)
    assert np.all(np.abs(_solid_angle_winding(pts, verts, faces)) < 0.05)
    plate = trimesh.creation.box((0.01, 0.002, 0.01))
    plate.apply_translation(pts[0])
    assert object_in_body_depth(verts, faces, [plate]) == 0.0
    probe = joints[11:13].mean(axis=0)
    assert winding_number(probe[None], verts, faces)[0] == 1 and body.contains(probe[None])[0]
    depth = float(trimesh.proximity.closest_point(body, probe[None])[1][0])
    inner = trimesh.creation.box((0.01, 0.002, 0.01))
    inner.apply_translation(probe)
    assert depth > 0.04
    assert object_in_body_depth(verts, faces, [inner]) == pytest.approx(depth, abs=0.01)
