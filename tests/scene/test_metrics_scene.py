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
    but the plate's middle is 30 cm inside the ball. The face-normal inside test agrees with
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
