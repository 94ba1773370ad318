"""Object boxes (centre, size, yaw) in the world frame and their corners in either frame.

A box: ``centre`` (3,) world metres, ``size`` (3,) full extents along its local x, y (= world
up) and z, ``yaw`` radians about world +y (yaw 0: the object's front, local +z, faces world +z,
i.e. toward a camera with zero pitch). Corner ``k`` has local coordinates
``(sx, sy, sz) * (b0 - 0.5, b1 - 0.5, b2 - 0.5)`` with ``b`` the bits of ``k`` (x lowest), so
corners 0, 1, 4, 5 are the bottom face.
"""

from __future__ import annotations

import torch

from holoscene.camera import world_from_cam
from holoscene.scene.sdf import yaw_matrix

_SIGNS = torch.tensor([[(k >> 0) & 1, (k >> 1) & 1, (k >> 2) & 1] for k in range(8)], dtype=torch.float32) - 0.5
BOTTOM = (0, 1, 4, 5)


def unit_corners() -> torch.Tensor:
    """(8, 3) the unit cube's corners in the order above."""
    return _SIGNS.clone()


def place_points(points_unit: torch.Tensor, centre: torch.Tensor, size: torch.Tensor,
                 yaw: torch.Tensor) -> torch.Tensor:
    """(O, P, 3) world points of per-object unit-cube points placed by the boxes.

    Args:
        points_unit: (O, P, 3) or (P, 3) (shared) points in the box's local unit cube.
        centre, size: (O, 3); yaw: (O,).
    """
    pts = points_unit.to(size.dtype)
    if pts.dim() == 2:
        pts = pts[None].expand(size.shape[0], -1, -1)
    return centre[:, None, :] + torch.einsum("oij,okj->oki", yaw_matrix(yaw), pts * size[:, None, :])


def box_corners_world(centre: torch.Tensor, size: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """(O, 8, 3) world corners of boxes given (O, 3) centres, (O, 3) sizes and (O,) yaws."""
    return place_points(_SIGNS, centre, size, yaw)


def world_to_cam(points_world: torch.Tensor, pitch: torch.Tensor | float,
                 roll: torch.Tensor | float) -> torch.Tensor:
    """(..., 3) world points -> camera frame (both frames share the camera centre as origin)."""
    rot = world_from_cam(pitch, roll).to(points_world.dtype)
    return points_world @ rot  # x_cam = R^T x_world, row-vector form


def cam_to_world(points_cam: torch.Tensor, pitch: torch.Tensor | float,
                 roll: torch.Tensor | float) -> torch.Tensor:
    """(..., 3) camera points -> world frame."""
    rot = world_from_cam(pitch, roll).to(points_cam.dtype)
    return points_cam @ rot.transpose(-1, -2)


def place_template(vertices_unit: torch.Tensor, centre: torch.Tensor, size: torch.Tensor,
                   yaw: torch.Tensor) -> torch.Tensor:
    """(V, 3) unit-cube template vertices placed by one box -> (V, 3) world vertices."""
    return centre + (vertices_unit * size) @ yaw_matrix(yaw).T
