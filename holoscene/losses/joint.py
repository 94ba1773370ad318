"""Human-scene losses of Stage II (paper section 3.3): body-ground, contact and body-scene
penetration.

All points are in the world frame (+y up, metres): the caller maps body vertices from the
camera frame with the (fixed) camera pitch and roll. Objects are the placed templates of
:mod:`holoscene.scene.sdf`. Shape letters: V body vertices, P contact points, O objects.
"""

from __future__ import annotations

import math

import torch

from holoscene.scene.sdf import sdf_and_normal_to_boxes


def body_ground(vertices_world: torch.Tensor, floor_y: torch.Tensor) -> torch.Tensor:
    """L^body-ground: |lowest body vertex height - floor height| (metres).

    Args:
        vertices_world: (V, 3) body vertices. floor_y: scalar floor height (world y).
    """
    if vertices_world.dim() != 2 or vertices_world.shape[-1] != 3:
        raise ValueError(f"vertices_world must be (V, 3), got {tuple(vertices_world.shape)}")
    return (vertices_world[:, 1].min() - floor_y).abs()


def geman_mcclure(residual: torch.Tensor, rho: float) -> torch.Tensor:
    """rho^2 r^2 / (r^2 + rho^2): about r^2 near 0, saturating at rho^2 (same units as r^2)."""
    sq = residual**2
    return rho**2 * sq / (sq + rho**2)


def contact_from_sdf(distance: torch.Tensor, scene_normal: torch.Tensor, normals_world: torch.Tensor,
                     rho: float = 0.05, max_angle_deg: float = 45.0) -> torch.Tensor:
    """:func:`contact` on signed distances already sampled: (O, P) ``distance`` (metres) and
    (O, P, 3) ``scene_normal`` of P points to O objects, (P, 3) the points' own unit normals."""
    if distance.shape[0] == 0 or distance.shape[1] == 0:
        return distance.sum() * 0.0
    nearest = distance.abs().argmin(dim=0)  # (P,) the nearest object per vertex
    idx = torch.arange(distance.shape[1])
    d = distance[nearest, idx]
    n_scene = scene_normal[nearest, idx]
    facing = (n_scene * normals_world).sum(dim=-1) < -math.cos(math.radians(max_angle_deg))
    # attraction from outside only: a vertex inside an object is the penetration term's business,
    # so contact pulls surfaces together without pressing them into each other
    return (geman_mcclure(torch.relu(d), rho) * facing.detach().to(d.dtype)).sum()


def contact(points_world: torch.Tensor, normals_world: torch.Tensor, grids: torch.Tensor,
            half_extent: float, centre: torch.Tensor, size: torch.Tensor, yaw: torch.Tensor,
            rho: float = 0.05, max_angle_deg: float = 45.0) -> torch.Tensor:
    """L^C (PROX's E_C as used by the paper): Geman-McClure of the distance from each candidate
    contact vertex to the nearest object surface, summed over vertices; a vertex counts only
    where its normal and that surface's normal are within ``max_angle_deg`` of opposite, and
    only from outside (the distance is clamped at 0 inside an object).

    Args:
        points_world: (P, 3) candidate contact vertices (soles, seat, thighs, back, hands).
        normals_world: (P, 3) their outward unit normals (treated as constants).
        grids, half_extent, centre, size, yaw: the objects (see :func:`sdf_and_normal_to_boxes`).
        rho: Geman-McClure scale (metres). max_angle_deg: facing tolerance.

    Returns:
        scalar (m^2); 0 with no object or no facing pair.
    """
    if points_world.shape != normals_world.shape or points_world.dim() != 2:
        raise ValueError(f"points and normals must both be (P, 3), got {tuple(points_world.shape)}, "
                         f"{tuple(normals_world.shape)}")
    if centre.shape[0] == 0 or points_world.shape[0] == 0:
        return points_world.sum() * 0.0
    dist, normal = sdf_and_normal_to_boxes(points_world, grids, half_extent, centre, size, yaw)
    return contact_from_sdf(dist, normal, normals_world, rho, max_angle_deg)


def penetration_from_sdf(distance: torch.Tensor) -> torch.Tensor:
    """:func:`body_scene_penetration` on (O, V) signed distances already sampled (metres)."""
    return (torch.relu(-distance) ** 2).sum()


def body_scene_penetration(vertices_world: torch.Tensor, grids: torch.Tensor, half_extent: float,
                           centre: torch.Tensor, size: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """L^P_joint: squared depth of body vertices inside objects, summed over vertices and objects.

    Args:
        vertices_world: (V, 3) body vertices. grids, ...: the objects.

    Returns:
        scalar (m^2); 0 with no object.
    """
    if vertices_world.dim() != 2 or vertices_world.shape[-1] != 3:
        raise ValueError(f"vertices_world must be (V, 3), got {tuple(vertices_world.shape)}")
    if centre.shape[0] == 0:
        return vertices_world.sum() * 0.0
    dist, _ = sdf_and_normal_to_boxes(vertices_world, grids, half_extent, centre, size, yaw)
    return penetration_from_sdf(dist)


def _within_box(points: torch.Tensor, others: torch.Tensor, margin: float) -> torch.Tensor:
    """(N,) bool: which of (N, 3) ``points`` lie in the axis-aligned box of (M, 3) ``others``
    grown by ``margin`` on every side."""
    lo, hi = others.min(dim=0).values - margin, others.max(dim=0).values + margin
    return ((points >= lo) & (points <= hi)).all(dim=1)


def object_in_body(points_world: torch.Tensor, body_vertices: torch.Tensor, body_normals: torch.Tensor,
                   max_depth_m: float = 0.25) -> torch.Tensor:
    """The other side of L^P_joint: squared depth of object surface points inside the body.

    Body vertices inside objects (:func:`body_scene_penetration`) see an overlap only up to half
    the object's thickness: a chair back through the torso leaves no body vertex deep inside it.
    Here each object surface point is inside the body when it lies behind its nearest body
    vertex (negative side of that vertex's outward normal); its depth is that signed distance.
    Points farther than ``max_depth_m`` from every vertex count as outside (deeper than any
    body's half-thickness; it also keeps concave places from reading far points as inside).

    Args:
        points_world: (M, 3) or (O, N, 3) placed object surface points (world, metres).
        body_vertices: (V, 3) body vertices (world). body_normals: (V, 3) their unit outward
            normals (treated as constants).

    Returns:
        scalar (m^2): the sum over points of depth^2; 0 with no point or no vertex.
    """
    pts = points_world.reshape(-1, 3)
    zero = body_vertices.sum() * 0.0 + pts.sum() * 0.0  # keeps both in the autograd graph
    if pts.shape[0] == 0 or body_vertices.shape[0] == 0:
        return zero
    with torch.no_grad():
        # exact pruning before the (M, V) distance matrix: a point can be within max_depth of a
        # vertex only inside the body's box grown by max_depth, and the nearest vertex of such
        # a point lies inside those points' box grown by max_depth
        p, v = pts.detach(), body_vertices.detach()
        cand = _within_box(p, v, max_depth_m).nonzero().squeeze(1)
        if cand.numel() == 0:
            return zero
        verts_idx = _within_box(v, p[cand], max_depth_m).nonzero().squeeze(1)
        if verts_idx.numel() == 0:  # inside the body's box yet far from every vertex
            return zero
        dist, nearest = torch.cdist(p[cand], v[verts_idx]).min(dim=1)
        near = dist < max_depth_m
        if not bool(near.any()):
            return zero
        points_idx, idx = cand[near], verts_idx[nearest[near]]
    offset = pts[points_idx] - body_vertices[idx]
    depth = torch.relu(-(offset * body_normals[idx].detach()).sum(dim=-1))
    return (depth**2).sum()
