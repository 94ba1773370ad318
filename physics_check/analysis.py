"""Measurements on MuJoCo contacts: per-pair penetration, body-part contacts, support polygons,
intersection volumes (manifold3d) and motion summaries. Pure functions of their inputs.

Frames: contacts come in MuJoCo's z-up frame; results are given in the scene's y-up frame.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from physics_check.frames import zup_to_yup
from physics_check.mjscene import BodyMotion, Contact
from physics_check.report import PairReport, PartContact


def pair_key(a: str, b: str) -> tuple[str, str]:
    """Order a pair of names: ``floor`` last, otherwise alphabetical."""
    if a == "floor" or (b != "floor" and b < a):
        return b, a
    return a, b


def pair_reports(contacts: list[Contact], tolerance_m: float, eps_m: float) -> list[PairReport]:
    """Group contacts by mesh pair: deepest penetration, number within ``tolerance_m``."""
    groups: dict[tuple[str, str], list[float]] = defaultdict(list)
    for c in contacts:
        groups[pair_key(c.a, c.b)].append(c.dist)
    out = []
    for (a, b), dists in sorted(groups.items()):
        d = np.asarray(dists)
        if d.min() > tolerance_m:  # MuJoCo reports up to the sum of both geoms' margins
            continue
        depth = max(0.0, -float(d.min()))
        out.append(PairReport(a=a, b=b, max_depth_mm=1e3 * depth,
                              contacts=int(np.sum(d <= tolerance_m)),
                              min_distance_mm=1e3 * float(d.min()), penetrating=depth > eps_m))
    return out


def contact_part(c: Contact, body: str, part_names: tuple[str, ...] | None,
                 tree: cKDTree | None, vertex_part: np.ndarray | None) -> str:
    """The body part of contact ``c`` on ``body``: the convex part's own name (part hulls), else
    the label of the body vertex nearest the contact point, else ``body``."""
    part = c.part_a if c.a == body else c.part_b
    if part_names is not None and 0 <= part < len(part_names):
        return part_names[part]
    if tree is not None and vertex_part is not None:
        _, i = tree.query(zup_to_yup(c.pos_zup))
        return str(vertex_part[int(i)])
    return "body"


def part_contacts(contacts: list[Contact], body: str, part_names: tuple[str, ...] | None,
                  vertices_yup: np.ndarray, vertex_part: np.ndarray | None,
                  tolerance_m: float) -> list[PartContact]:
    """Which parts of ``body`` touch which other mesh (or ``floor``) within ``tolerance_m``."""
    tree = cKDTree(vertices_yup) if vertex_part is not None else None
    groups: dict[tuple[str, str], list[float]] = defaultdict(list)
    for c in contacts:
        if body not in (c.a, c.b) or c.dist > tolerance_m or c.a == c.b:
            continue
        other = c.b if c.a == body else c.a
        groups[(contact_part(c, body, part_names, tree, vertex_part), other)].append(c.dist)
    return [PartContact(body=body, part=p, other=o, contacts=len(d),
                        max_depth_mm=1e3 * max(0.0, -min(d)))
            for (p, o), d in sorted(groups.items())]


def support_points(contacts: list[Contact], body: str, tolerance_m: float,
                   normal_min: float) -> tuple[np.ndarray, list[str]]:
    """(P, 3) y-up positions of contacts that hold ``body`` up, and the names of the supporters.

    A contact supports when it is within ``tolerance_m`` and its normal, oriented toward the
    body, has an upward (z-up) component of at least ``normal_min``.
    """
    pts, who = [], set()
    for c in contacts:
        if body not in (c.a, c.b) or c.a == c.b or c.dist > tolerance_m:
            continue
        toward_body = c.normal_zup if c.b == body else -c.normal_zup  # MuJoCo: from geom1 to 2
        if toward_body[2] >= normal_min:
            pts.append(zup_to_yup(c.pos_zup))
            who.add(c.b if c.a == body else c.a)
    return np.reshape(np.asarray(pts, dtype=np.float64), (-1, 3)), sorted(who)


def floor_support_points(parts: tuple[np.ndarray, ...], floor_y: float, tolerance_m: float) -> np.ndarray:
    """(P, 3) y-up vertices of a body's convex parts within ``tolerance_m`` above the floor (or
    below it): where the body rests on the floor.

    MuJoCo reports a few contacts per convex part and plane (3 or 4), chosen around the deepest
    point, so a flat sole gives a patch of the foot rather than its outline; a rigid body resting
    on a plane is supported by the hull of all its points on the plane, which these are.
    """
    if not parts:
        return np.zeros((0, 3))
    verts = np.concatenate([np.asarray(p, np.float64).reshape(-1, 3) for p in parts])
    return verts[verts[:, 1] - floor_y <= tolerance_m]


def resting_points(body_parts: tuple[np.ndarray, ...], support_parts: tuple[np.ndarray, ...],
                   tolerance_m: float, normal_min: float) -> np.ndarray:
    """(P, 3) y-up vertices of a body's convex parts that rest on top of another mesh's convex
    parts: within ``tolerance_m`` outside a part (or inside it), nearest to a face whose outward
    normal points up by at least ``normal_min``.

    The same reason as :func:`floor_support_points`: MuJoCo reports a few contacts per pair of
    convex parts, a patch of a seat, while a body sitting on it is held by all of it. The
    distance is the largest signed plane distance of the part's faces (exact above a face, a
    lower bound near an edge).
    """
    if not body_parts or not support_parts:
        return np.zeros((0, 3))
    pts = np.concatenate([np.asarray(p, np.float64).reshape(-1, 3) for p in body_parts])
    keep = np.zeros(len(pts), dtype=bool)
    for part in support_parts:
        part = np.asarray(part, np.float64).reshape(-1, 3)
        lo, hi = part.min(axis=0) - tolerance_m, part.max(axis=0) + tolerance_m
        near = np.all((pts >= lo) & (pts <= hi), axis=1)
        if not near.any():
            continue
        try:
            eq = ConvexHull(part).equations  # (Q, 4): n . p + c <= 0 inside, |n| = 1
        except (QhullError, ValueError):
            continue
        d = pts[near] @ eq[:, :3].T + eq[:, 3]  # (N, Q)
        face = d.argmax(axis=1)
        ok = (d.max(axis=1) <= tolerance_m) & (eq[face, 1] >= normal_min)
        keep[np.flatnonzero(near)[ok]] = True
    return pts[keep]


def polygon_margin(points_2d: np.ndarray, query_2d: np.ndarray) -> tuple[float, float]:
    """Signed distance (m) of ``query_2d`` (2,) inside (+) / outside (-) the convex hull of
    (P, 2) ``points_2d``, and the hull's area (m^2). Fewer than 3 points or collinear points
    give a zero-area polygon, and the margin is minus the distance to the nearest point."""
    pts = np.asarray(points_2d, np.float64)
    q = np.asarray(query_2d, np.float64)
    if len(pts) == 0:
        return -np.inf, 0.0
    try:
        hull = ConvexHull(pts)
    except (QhullError, ValueError):
        return -float(np.min(np.linalg.norm(pts - q, axis=1))), 0.0
    # hull.equations rows: (n_x, n_y, c) with n . p + c <= 0 inside, |n| = 1.
    signed = hull.equations[:, :2] @ q + hull.equations[:, 2]
    if np.all(signed <= 0.0):
        return float(-signed.max()), float(hull.volume)
    return -_distance_to_polygon(pts[hull.vertices], q), float(hull.volume)


def _distance_to_polygon(ring: np.ndarray, q: np.ndarray) -> float:
    """Distance from (2,) ``q`` to the closed polygon boundary ``ring`` (R, 2)."""
    a, b = ring, np.roll(ring, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab),
                                                              1e-30), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - q, axis=1)))


def tilt_deg(motion: BodyMotion) -> float:
    """Angle (degrees) between world up and where the body's initially-up axis points now."""
    up_local = motion.rot_start.T @ np.array([0.0, 0.0, 1.0])
    up_now = motion.rot_end @ up_local
    return float(np.degrees(np.arccos(np.clip(up_now[2], -1.0, 1.0))))


def intersection_volume(va: np.ndarray, fa: np.ndarray, vb: np.ndarray | None,
                        fb: np.ndarray | None, floor_y: float) -> float | None:
    """Volume (m^3) of the intersection of two closed meshes (manifold3d); with ``vb`` None, of
    mesh a with the half-space below the floor y <= ``floor_y``. None if a mesh is not a
    manifold (an open mesh that the repair could not close: manifold3d 3 raises on it)."""
    import manifold3d

    def solid(v: np.ndarray, f: np.ndarray):
        try:
            m = manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.asarray(v, np.float32),
                                                    tri_verts=np.asarray(f, np.uint32)))
        except manifold3d.ManifoldError:
            return None
        return m if m.status() == manifold3d.Error.NoError and not m.is_empty() else None

    a = solid(va, fa)
    if a is None:
        return None
    if vb is None:
        return float(a.trim_by_plane((0.0, -1.0, 0.0), -float(floor_y)).volume())
    b = solid(vb, fb)
    return None if b is None else float((a ^ b).volume())
