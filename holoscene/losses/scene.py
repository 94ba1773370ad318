"""Within-scene losses of Stage I (paper section 3.3): box reprojection and object-object
penetration; and the Stage II object-ground term, which involves only scene parameters.

Frames: boxes live in the world frame (+y up, metres; :mod:`holoscene.scene.boxes`); the
reprojection term takes corners already in the camera frame so that it stays differentiable in
pitch and roll. Shape letters: O objects, C grid cells per object.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from holoscene.camera import Intrinsics, project
from holoscene.scene.boxes import place_points
from holoscene.scene.parts import distance_to_parts
from holoscene.scene.sdf import sdf_and_normal_to_boxes, yaw_matrix


def projected_boxes(corners_cam: torch.Tensor, intr: Intrinsics) -> torch.Tensor:
    """(O, 4) image boxes (x1, y1, x2, y2) enclosing the projected (O, P, 3) points, clipped
    to the image (a detector's box is clipped too)."""
    uv = project(corners_cam, intr)
    lo, hi = uv.min(dim=1).values, uv.max(dim=1).values
    box = torch.cat([lo, hi], dim=-1)
    limits_hi = torch.tensor([intr.width, intr.height] * 2, dtype=box.dtype)
    return torch.minimum(torch.maximum(box, torch.zeros_like(box)), limits_hi)


def box_reprojection(corners_cam: torch.Tensor, boxes_2d: torch.Tensor, intr: Intrinsics,
                     beta_px: float = 1.0) -> torch.Tensor:
    """L_J^scene: mean over objects of SmoothL1(projected 3D box, detected 2D box).

    Args:
        corners_cam: (O, P, 3) points bounding each object in the camera frame (metres): the 8
            box corners, or the placed template's outline (its hull's vertices).
        boxes_2d: (O, 4) detected boxes (x1, y1, x2, y2), pixels.
        intr: intrinsics.
        beta_px: SmoothL1 threshold (pixels): squared below, L1 above.

    Returns:
        scalar: sum over the 4 coordinates, mean over objects (pixels); 0 when O = 0.
    """
    if corners_cam.dim() != 3 or corners_cam.shape[-1] != 3:
        raise ValueError(f"corners_cam must be (O, P, 3), got {tuple(corners_cam.shape)}")
    if boxes_2d.shape != (corners_cam.shape[0], 4):
        raise ValueError(f"boxes_2d must be ({corners_cam.shape[0]}, 4), got {tuple(boxes_2d.shape)}")
    if corners_cam.shape[0] == 0:
        return corners_cam.sum() * 0.0
    pred = projected_boxes(corners_cam, intr)
    per = F.smooth_l1_loss(pred, boxes_2d.to(pred.dtype), reduction="none", beta=beta_px)
    return per.sum(dim=1).mean()


def cell_lattice(resolution: int) -> torch.Tensor:
    """(resolution^3, 3) cell centres of a regular grid over the unit cube [-0.5, 0.5]^3."""
    g = (torch.arange(resolution, dtype=torch.float32) + 0.5) / resolution - 0.5
    zz, yy, xx = torch.meshgrid(g, g, g, indexing="ij")
    return torch.stack([xx, yy, zz], dim=-1).reshape(-1, 3)


def object_penetration(cells_unit: torch.Tensor, cell_weight: torch.Tensor, grids: torch.Tensor,
                       half_extent: float, centre: torch.Tensor, size: torch.Tensor,
                       yaw: torch.Tensor) -> torch.Tensor:
    """L_P^scene (paper eq. 2): for each object i, the squared signed distance of its grid cells
    that lie inside the union of the *other* objects, summed over cells, averaged over objects.

    The paper voxelises object i's box; we keep only cells inside object i's own mesh
    (``cell_weight``), so a chair tucked under a table is not penalised for the table's empty
    space under its top.

    Args:
        cells_unit: (C, 3) cell centres in the unit cube (:func:`cell_lattice`).
        cell_weight: (O, C) 1 for cells inside object i's template, else 0 (fixed per template).
        grids, half_extent: the objects' canonical SDF grids, (O, 4, R, R, R).
        centre, size, yaw: (O, 3), (O, 3), (O,) the boxes (world frame).

    Returns:
        scalar (m^2); 0 when O < 2.
    """
    o = centre.shape[0]
    if o < 2:
        return centre.sum() * 0.0
    if cell_weight.shape != (o, cells_unit.shape[0]):
        raise ValueError(f"cell_weight must be ({o}, {cells_unit.shape[0]}), got {tuple(cell_weight.shape)}")
    # Only pairs whose world bounding boxes overlap can share a cell (a template lies inside its
    # box), and only cells inside the object's own mesh count: the other (i, j, cell) triples
    # add exactly 0, so they are skipped (most scenes have no overlapping pair at all).
    overlap = _overlapping_pairs(centre.detach(), size.detach(), yaw.detach())
    total = centre.sum() * 0.0 + size.sum() * 0.0
    rot = yaw_matrix(yaw)
    for i in torch.nonzero(overlap.any(dim=1)).squeeze(1).tolist():
        keep = torch.nonzero(cell_weight[i] > 0).squeeze(1)
        if keep.numel() == 0:
            continue
        cells_world = centre[i] + (cells_unit[keep] * size[i]) @ rot[i].T  # (C', 3)
        others = torch.nonzero(overlap[i]).squeeze(1)
        dist, _ = sdf_and_normal_to_boxes(cells_world, grids[others], half_extent, centre[others], size[others],
                                          yaw[others])
        nearest = dist.min(dim=0).values  # (C',): to the union of the overlapping others
        total = total + (torch.relu(-nearest) ** 2 * cell_weight[i, keep]).sum()
    return total / o


def object_overlap(surface_unit: torch.Tensor, grids: torch.Tensor, half_extent: float, centre: torch.Tensor,
                   size: torch.Tensor, yaw: torch.Tensor, tolerance_m: float = 0.01) -> torch.Tensor:
    """Ours, beside L_P^scene: the squared depth, beyond ``tolerance_m``, of each object's
    surface samples inside every other object's template, summed over samples and pairs.

    The paper's term (:func:`object_penetration`) reads a lattice of 8 cells per axis, 25 cm
    apart across a bed: an overlap shallower than a cell, or of thin parts (a table top, chair
    legs), has no cell in it, and the physics check found 2-20 cm overlaps that it never saw.
    Surface samples see every part; their depth is that of the other's distance grid.

    Args:
        surface_unit: (O, N, 3) each object's template surface samples (unit cube).
        grids, half_extent: the objects' canonical SDF grids, (O, 4, R, R, R).
        centre, size, yaw: (O, 3), (O, 3), (O,) the boxes (world frame, metres, radians).

    Returns:
        scalar (m^2); 0 when O < 2 or no two boxes' bounds overlap.
    """
    o = centre.shape[0]
    total = centre.sum() * 0.0 + size.sum() * 0.0
    if o < 2:
        return total
    if surface_unit.dim() != 3 or surface_unit.shape[0] != o or surface_unit.shape[2] != 3:
        raise ValueError(f"surface_unit must be ({o}, N, 3), got {tuple(surface_unit.shape)}")
    overlap = _overlapping_pairs(centre.detach(), size.detach(), yaw.detach())
    if not bool(overlap.any()):
        return total
    pts = place_points(surface_unit, centre, size, yaw)  # (O, N, 3)
    for i in torch.nonzero(overlap.any(dim=1)).squeeze(1).tolist():
        others = torch.nonzero(overlap[i]).squeeze(1)
        dist, _ = sdf_and_normal_to_boxes(pts[i], grids[others], half_extent, centre[others], size[others],
                                          yaw[others])  # (J, N)
        total = total + (torch.relu(-dist - tolerance_m) ** 2).sum()
    return total


def parts_overlap(points_unit: torch.Tensor, parts: torch.Tensor, centre: torch.Tensor, size: torch.Tensor,
                  yaw: torch.Tensor, tolerance_m: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`object_overlap` with the exact distances of the templates' convex parts
    (:func:`holoscene.scene.parts.distance_to_parts`) in place of the grids: the squared depth,
    beyond ``tolerance_m``, of each object's points inside every other object.

    Args:
        points_unit: (O, N, 3) each object's points (unit cube): surface samples and corners.
        parts: (O, Q, K, 4) the objects' half-spaces (:func:`holoscene.scene.parts.stack_parts`).
        centre, size, yaw: (O, 3), (O, 3), (O,) the boxes (world frame, metres, radians).

    Returns:
        (scalar m^2, the deepest point's depth in metres, detached; 0 when nothing overlaps).
    """
    o = centre.shape[0]
    total = centre.sum() * 0.0 + size.sum() * 0.0
    deepest = torch.zeros(())
    if o < 2:
        return total, deepest
    overlap = _overlapping_pairs(centre.detach(), size.detach(), yaw.detach())
    pts = place_points(points_unit, centre, size, yaw)
    for i in torch.nonzero(overlap.any(dim=1)).squeeze(1).tolist():
        others = torch.nonzero(overlap[i]).squeeze(1)
        dist = distance_to_parts(pts[i], parts[others], centre[others], size[others], yaw[others])  # (J, N)
        total = total + (torch.relu(-dist - tolerance_m) ** 2).sum()
        deepest = torch.maximum(deepest, -dist.detach().min())
    return total, deepest


def _overlapping_pairs(centre: torch.Tensor, size: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """(O, O) bool, True where the world axis-aligned bounds of two yawed boxes overlap (i != j)."""
    c, s = torch.cos(yaw).abs(), torch.sin(yaw).abs()
    half = torch.stack([c * size[:, 0] + s * size[:, 2], size[:, 1], s * size[:, 0] + c * size[:, 2]], dim=1) / 2
    lo, hi = centre - half, centre + half
    pairs = ((lo[:, None] < hi[None]) & (lo[None] < hi[:, None])).all(dim=-1)
    return pairs & ~torch.eye(centre.shape[0], dtype=torch.bool)


def object_ground(centre: torch.Tensor, size: torch.Tensor, floor_y: torch.Tensor) -> torch.Tensor:
    """L^obj-ground: mean over objects of |y_min(layout) - y_min(box_i)| (metres).

    Args:
        centre, size: (O, 3) boxes (world frame, y up). floor_y: scalar, the layout's y_min.
    """
    if centre.shape[0] == 0:
        return floor_y * 0.0
    bottom = centre[:, 1] - size[:, 1] / 2
    return (bottom - floor_y).abs().mean()
