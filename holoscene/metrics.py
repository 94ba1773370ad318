"""Evaluation metrics. Pure NumPy functions; inputs in metres (3D) or pixels (2D).

Sections (each self-contained, so that several topics can live in this one file):

- scene metrics: 3D IoU of yaw-rotated cuboids and 2D IoU (Total3DUnderstanding's definitions:
  the area of intersection of the floor rectangles times the vertical overlap, over the union
  volume; boxes are (centre (3,), size (3,), yaw) in the world frame, +y up), angle errors, and
  body-object penetration (max depth, non-collision score) and contact with exact meshes.
- body metrics: PJE, V2V, their Procrustes-aligned variants p-PJE and p-V2V, 2D keypoint error,
  signed depth error, and the similarity Procrustes alignment they use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

# ---------------------------------------------------------------------------------------------
# Body metrics
#
# Conventions: 3D points are (N, 3) arrays in metres in one frame (the camera frame, for the
# unaligned metrics); errors are reported in millimetres (3D) or pixels (2D). ``mask`` is an
# optional (N,) boolean array selecting the points that count (missing keypoints excluded).
# PJE (per-joint error) and V2V (vertex-to-vertex) are both the mean Euclidean distance between
# corresponding points; they differ only in which points are passed (keypoints or mesh
# vertices with identical topology). "p-" variants first align the prediction to the ground
# truth with the best similarity transform (scale, rotation, translation), as in PROX and the
# paper; the unaligned ones include every error of depth and global orientation.
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SimilarityTransform:
    """``y = scale * rotation @ x + translation``.

    Attributes:
        scale: > 0, unitless.
        rotation: (3, 3) proper rotation (det = +1).
        translation: (3,) same unit as the points.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) -> (N, 3)."""
        return self.scale * np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation


def _body_points(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None,
                 name: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate a pair of (N, D) point sets and apply ``mask``; returns float64 copies."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.ndim != 2 or pred.shape != gt.shape:
        raise ValueError(f"{name}: prediction and ground truth must both be (N, D), got "
                         f"{pred.shape} and {gt.shape}")
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (pred.shape[0],):
            raise ValueError(f"{name}: mask must be ({pred.shape[0]},), got {mask.shape}")
        pred, gt = pred[mask], gt[mask]
    if pred.shape[0] == 0:
        raise ValueError(f"{name}: no points to compare (empty input or mask)")
    if not (np.all(np.isfinite(pred)) and np.all(np.isfinite(gt))):
        raise ValueError(f"{name}: points must be finite")
    return pred, gt


def similarity_procrustes(source: np.ndarray, target: np.ndarray) -> SimilarityTransform:
    """The similarity transform minimising ``sum_i |s R x_i + t - y_i|^2`` (Umeyama 1991).

    Args:
        source: (N, 3) points x_i, N >= 2, not all equal.
        target: (N, 3) points y_i.

    Returns:
        :class:`SimilarityTransform` with a proper rotation (a reflection is never returned,
        even when it would fit better).
    """
    x, y = _body_points(source, target, None, "similarity_procrustes")
    if x.shape[1] != 3:
        raise ValueError(f"similarity_procrustes: points must be (N, 3), got {x.shape}")
    mu_x, mu_y = x.mean(0), y.mean(0)
    xc, yc = x - mu_x, y - mu_y
    var_x = float((xc * xc).sum() / x.shape[0])
    if var_x < 1e-18:
        raise ValueError("similarity_procrustes: the source points are all identical")
    cov = yc.T @ xc / x.shape[0]  # (3, 3), cov[a, b] = mean y_a x_b
    u, d, vt = np.linalg.svd(cov)
    signs = np.array([1.0, 1.0, np.sign(np.linalg.det(u) * np.linalg.det(vt)) or 1.0])
    rotation = (u * signs) @ vt
    scale = float((d * signs).sum() / var_x)
    translation = mu_y - scale * rotation @ mu_x
    return SimilarityTransform(scale=scale, rotation=rotation, translation=translation)


def mean_point_error_mm(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean Euclidean distance (mm) between corresponding (N, 3) points given in metres."""
    p, g = _body_points(pred, gt, mask, "mean_point_error_mm")
    return float(np.linalg.norm(p - g, axis=1).mean() * 1000.0)


def aligned_point_error_mm(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean Euclidean distance (mm) after aligning ``pred`` to ``gt`` by
    :func:`similarity_procrustes` (fitted on the masked points only). (N, 3) metres."""
    p, g = _body_points(pred, gt, mask, "aligned_point_error_mm")
    aligned = similarity_procrustes(p, g).apply(p)
    return float(np.linalg.norm(aligned - g, axis=1).mean() * 1000.0)


def pje_mm(pred_joints: np.ndarray, gt_joints: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Per-joint error: mean 3D keypoint distance (mm), camera frame, no alignment.
    (K, 3) metres each."""
    return mean_point_error_mm(pred_joints, gt_joints, mask)


def p_pje_mm(pred_joints: np.ndarray, gt_joints: np.ndarray, mask: np.ndarray | None = None) -> float:
    """PJE after similarity Procrustes alignment (mm). (K, 3) metres each."""
    return aligned_point_error_mm(pred_joints, gt_joints, mask)


def v2v_mm(pred_vertices: np.ndarray, gt_vertices: np.ndarray) -> float:
    """Vertex-to-vertex error (mm), same topology, camera frame, no alignment. (V, 3) metres."""
    return mean_point_error_mm(pred_vertices, gt_vertices)


def p_v2v_mm(pred_vertices: np.ndarray, gt_vertices: np.ndarray) -> float:
    """V2V after similarity Procrustes alignment on all vertices (mm). (V, 3) metres."""
    return aligned_point_error_mm(pred_vertices, gt_vertices)


def keypoint_error_px(pred_px: np.ndarray, gt_px: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean 2D distance (px) between (K, 2) predicted and ground-truth pixel positions."""
    p, g = _body_points(pred_px, gt_px, mask, "keypoint_error_px")
    if p.shape[1] != 2:
        raise ValueError(f"keypoint_error_px: points must be (K, 2), got {p.shape}")
    return float(np.linalg.norm(p - g, axis=1).mean())


def depth_error_mm(pred_points: np.ndarray, gt_points: np.ndarray) -> float:
    """Signed depth error (mm): mean camera-frame z of ``pred_points`` minus that of
    ``gt_points`` ((N, 3) metres each). Negative: the prediction is too close to the camera.

    Pass the two hips to get the pelvis depth, or all keypoints for the mean-keypoint depth.
    """
    p, g = _body_points(pred_points, gt_points, None, "depth_error_mm")
    return float((p[:, 2].mean() - g[:, 2].mean()) * 1000.0)


def depth_corrected_pje_mm(pred_joints: np.ndarray, gt_joints: np.ndarray,
                           anchor: np.ndarray | None = None) -> float:
    """PJE (mm) after scaling the prediction about the camera centre so that the mean depth of
    its ``anchor`` points matches the ground truth's. (K, 3) metres, camera frame.

    Scaling about the camera centre keeps every projection, so this is the error that remains
    once the depth (the scale ambiguity of one view) is right: the part of PJE that a depth
    anchor (floor, scene contact) cannot remove. ``anchor``: (K,) bool, default all points.
    """
    p, g = _body_points(pred_joints, gt_joints, None, "depth_corrected_pje_mm")
    sel = np.ones(p.shape[0], dtype=bool) if anchor is None else np.asarray(anchor, dtype=bool)
    z_pred = p[sel, 2].mean()
    if z_pred <= 0:
        raise ValueError("depth_corrected_pje_mm: the predicted anchor lies behind the camera")
    return mean_point_error_mm(p * (g[sel, 2].mean() / z_pred), g)

# ---------------------------------------------------------------------------------------------
# Scene metrics (self-contained: numpy, math and trimesh only)
# ---------------------------------------------------------------------------------------------


def _rectangle_xz(centre: np.ndarray, size: np.ndarray, yaw: float) -> np.ndarray:
    """(4, 2) counter-clockwise floor-plan corners (x, z) of a yaw-rotated box.

    A rotation by yaw about +y maps local (x, z) to (x cos + z sin, -x sin + z cos).
    """
    hx, hz = size[0] / 2, size[2] / 2
    local = np.array([[-hx, -hz], [hx, -hz], [hx, hz], [-hx, hz]])
    c, s = math.cos(yaw), math.sin(yaw)
    pts = np.stack([local[:, 0] * c + local[:, 1] * s, -local[:, 0] * s + local[:, 1] * c], axis=1)
    pts = pts + np.array([centre[0], centre[2]])
    return pts if _signed_area(pts) > 0 else pts[::-1]


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _left_of(p: tuple[float, float], a: np.ndarray, edge: np.ndarray) -> bool:
    return edge[0] * (p[1] - a[1]) - edge[1] * (p[0] - a[0]) >= -1e-12


def _edge_crossing(p: tuple[float, float], q: tuple[float, float], a: np.ndarray,
                   edge: np.ndarray) -> tuple[float, float]:
    d = np.subtract(q, p)
    t = (edge[1] * (p[0] - a[0]) - edge[0] * (p[1] - a[1])) / (edge[0] * d[1] - edge[1] * d[0])
    return (p[0] + t * d[0], p[1] + t * d[1])


def convex_polygon_intersection(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the intersection of two counter-clockwise convex polygons (N, 2), (M, 2)."""
    out = [tuple(p) for p in subject]
    for i in range(len(clip)):
        if not out:
            break
        a = clip[i]
        edge = clip[(i + 1) % len(clip)] - a
        prev, out = out, []
        for j, p in enumerate(prev):
            q = prev[(j + 1) % len(prev)]
            if _left_of(q, a, edge):
                if not _left_of(p, a, edge):
                    out.append(_edge_crossing(p, q, a, edge))
                out.append(q)
            elif _left_of(p, a, edge):
                out.append(_edge_crossing(p, q, a, edge))
    return np.array(out, dtype=np.float64).reshape(-1, 2)


def iou_3d(box_a: tuple[np.ndarray, np.ndarray, float], box_b: tuple[np.ndarray, np.ndarray, float]) -> float:
    """3D IoU in [0, 1] of two (centre (3,), size (3,), yaw) world boxes."""
    ca, sa, ya = (np.asarray(box_a[0], float), np.asarray(box_a[1], float), float(box_a[2]))
    cb, sb, yb = (np.asarray(box_b[0], float), np.asarray(box_b[1], float), float(box_b[2]))
    inter_poly = convex_polygon_intersection(_rectangle_xz(ca, sa, ya), _rectangle_xz(cb, sb, yb))
    area = abs(_signed_area(inter_poly)) if len(inter_poly) >= 3 else 0.0
    lo = max(ca[1] - sa[1] / 2, cb[1] - sb[1] / 2)
    hi = min(ca[1] + sa[1] / 2, cb[1] + sb[1] / 2)
    inter = area * max(0.0, hi - lo)
    union = float(np.prod(sa) + np.prod(sb)) - inter
    return inter / union if union > 0 else 0.0


def iou_2d(box_a: np.ndarray, box_b: np.ndarray) -> float:
    """IoU in [0, 1] of two (x1, y1, x2, y2) image boxes."""
    ax1, ay1, ax2, ay2 = (float(v) for v in box_a)
    bx1, by1, bx2, by2 = (float(v) for v in box_b)
    iw = max(0.0, min(ax2, bx2) - max(ax1, bx1))
    ih = max(0.0, min(ay2, by2) - max(ay1, by1))
    inter = iw * ih
    union = (ax2 - ax1) * (ay2 - ay1) + (bx2 - bx1) * (by2 - by1) - inter
    return inter / union if union > 0 else 0.0


def angle_error_deg(estimate: float, truth: float) -> float:
    """|estimate - truth| in degrees, both in radians, wrapped to [0, 180]."""
    d = (estimate - truth + math.pi) % (2 * math.pi) - math.pi
    return abs(math.degrees(d))


def body_object_penetration(vertices: np.ndarray, meshes: list[trimesh.Trimesh],
                            body_faces: np.ndarray | None = None,
                            samples_per_m2: float = 10_000.0) -> tuple[float, float]:
    """Penetration of a body and objects, with exact mesh geometry (trimesh, not the grids).

    Body vertices inside an object measure the overlap only up to half the object's thickness:
    a 4 cm chair back through a torso leaves no body vertex deeper than 2 cm. With
    ``body_faces`` the depth also counts the other way round: points sampled on each object's
    surface (``samples_per_m2``, about one per cm^2, seeded) that lie inside the body, at their
    distance to the body surface. Inside the body is decided by its winding number (a vertical
    ray's signed crossings, :func:`winding_number`): the body is a closed, outward-facing mesh
    that folds over itself where skinning bends it (seated hips).

    Args:
        vertices: (V, 3) body vertices (metres, any frame shared with the meshes).
        meshes: the placed watertight object meshes.
        body_faces: (F, 3) the body's triangles, or None for the vertex side only.

    Returns:
        (max penetration depth in metres (0 if none), non-collision score: fraction of body
         vertices outside every object).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    inside_any = np.zeros(len(vertices), dtype=bool)
    max_depth = 0.0
    for mesh in meshes:
        lo, hi = mesh.bounds
        cand = np.flatnonzero(np.all((vertices >= lo) & (vertices <= hi), axis=1))
        if cand.size == 0:
            continue
        inside = cand[mesh.contains(vertices[cand])]
        if inside.size == 0:
            continue
        inside_any[inside] = True
        _, dist, _ = trimesh.proximity.closest_point(mesh, vertices[inside])
        max_depth = max(max_depth, float(dist.max()))
    if body_faces is not None and len(vertices):
        max_depth = max(max_depth, object_in_body_depth(vertices, body_faces, meshes, samples_per_m2))
    return max_depth, float(1.0 - inside_any.mean()) if len(vertices) else 1.0


def winding_number(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, cell_m: float = 0.02) -> np.ndarray:
    """Winding number of points with respect to a closed triangle mesh, by a ray cast along +y.

    Counts the mesh's crossings of each point's vertical ray, +1 where the surface faces up
    (the ray leaves the volume) and -1 where it faces down: 1 inside a closed outward-facing
    mesh, 0 outside, and still right where the surface folds over itself (a skinned body's
    seated hips), unlike the sign of the closest face's normal. Triangles are bucketed on an xz
    grid of ``cell_m``, so each point meets only the few triangles above and below it.

    Args:
        points: (P, 3); vertices: (V, 3); faces: (F, 3) int. Any shared frame and unit (with
            ``cell_m`` in that unit); y is the ray's axis.

    Returns:
        (P,) int winding numbers (a ray through an edge or vertex exactly may miscount).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]  # (F, 3, 3)
    out = np.zeros(len(pts), dtype=np.int64)
    if len(pts) == 0 or len(tri) == 0:
        return out
    xz = tri[:, :, [0, 2]]
    origin = np.minimum(xz.min(axis=(0, 1)), pts[:, [0, 2]].min(axis=0))
    lo = np.floor((xz.min(axis=1) - origin) / cell_m).astype(np.int64)
    hi = np.floor((xz.max(axis=1) - origin) / cell_m).astype(np.int64)
    width = int(max(hi[:, 1].max(), np.floor((pts[:, 2].max() - origin[1]) / cell_m))) + 1
    # (triangle, cell) pairs: each triangle in every cell its xz box covers
    span = hi - lo + 1
    count = span[:, 0] * span[:, 1]
    tri_of = np.repeat(np.arange(len(tri)), count)
    k = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    cell_of = (lo[tri_of, 0] + k // span[tri_of, 1]) * width + lo[tri_of, 1] + k % span[tri_of, 1]
    order = np.argsort(cell_of, kind="stable")
    cell_sorted, tri_sorted = cell_of[order], tri_of[order]
    pc = np.floor((pts[:, [0, 2]] - origin) / cell_m).astype(np.int64)
    pcell = pc[:, 0] * width + pc[:, 1]
    start = np.searchsorted(cell_sorted, pcell, side="left")
    stop = np.searchsorted(cell_sorted, pcell, side="right")
    n = stop - start
    if n.sum() == 0:
        return out
    point_of = np.repeat(np.arange(len(pts)), n)
    j = tri_sorted[np.repeat(start, n) + np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)]
    a, b, c = tri[j, 0], tri[j, 1], tri[j, 2]
    p = pts[point_of]
    # barycentric coordinates of the point in the triangle's xz projection
    e1, e2, q = (b - a)[:, [0, 2]], (c - a)[:, [0, 2]], (p - a)[:, [0, 2]]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = np.abs(det) > 1e-18
    safe = np.where(ok, det, 1.0)
    u = (q[:, 0] * e2[:, 1] - q[:, 1] * e2[:, 0]) / safe
    v = (e1[:, 0] * q[:, 1] - e1[:, 1] * q[:, 0]) / safe
    hit = ok & (u >= 0) & (v >= 0) & (u + v < 1)
    y = a[:, 1] + u * (b - a)[:, 1] + v * (c - a)[:, 1]
    hit &= y > p[:, 1]
    # the y component of the face normal (b - a) x (c - a) is -det: up-facing when det < 0
    np.add.at(out, point_of[hit], np.where(det[hit] < 0, 1, -1))
    return out


def object_in_body_depth(vertices: np.ndarray, faces: np.ndarray, meshes: list[trimesh.Trimesh],
                         samples_per_m2: float = 10_000.0, seed: int = 0) -> float:
    """Max depth (metres) of object surface inside a closed body mesh ((V, 3) / (F, 3)).

    Samples each object's surface (``samples_per_m2``, seeded), keeps the samples in the body's
    bounding box, decides which lie inside the body by its winding number
    (:func:`winding_number`), and returns the largest distance from an inside sample to the body
    surface. (Until 2026-12-16 inside was the negative side of the closest body face's normal,
    which is wrong both ways under a fold of the skinned mesh: a seated fit's chair-seat points
    8 cm below its hips read as 8 cm inside.)
    """
    verts = np.asarray(vertices, dtype=np.float64)
    body = trimesh.Trimesh(verts, np.asarray(faces), process=False)
    lo, hi = body.bounds
    depth = 0.0
    for k, mesh in enumerate(meshes):
        mlo, mhi = mesh.bounds
        if np.any(mlo > hi) or np.any(mhi < lo):
            continue
        count = max(1000, int(mesh.area * samples_per_m2))
        pts, _ = trimesh.sample.sample_surface(mesh, count, seed=seed + k)
        pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
        pts = pts[winding_number(pts, verts, body.faces) > 0]
        if len(pts) == 0:
            continue
        _, dist, _ = trimesh.proximity.closest_point(body, pts)
        depth = max(depth, float(dist.max()))
    return depth


def contact_score(vertices: np.ndarray, meshes: list[trimesh.Trimesh], threshold_m: float = 0.02) -> float:
    """1.0 when any body vertex lies within ``threshold_m`` of (or inside) an object, else 0.0."""
    vertices = np.asarray(vertices, dtype=np.float64)
    for mesh in meshes:
        lo, hi = mesh.bounds - threshold_m, mesh.bounds + threshold_m
        near = vertices[np.all((vertices >= lo[0]) & (vertices <= hi[1]), axis=1)]
        if len(near) and float(trimesh.proximity.closest_point(mesh, near)[1].min()) <= threshold_m:
            return 1.0
    return 0.0
