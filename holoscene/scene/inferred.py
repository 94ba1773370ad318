"""A seat under a sitting person that no detection gives.

A person who sits rests on something, and the furniture under a sitter is the piece a detector
misses most: the body hides it, and the built-in detectors find few sofas and beds. Without
it the physics check can only find a body sitting on air (training scenes 1 and 19 of
``benchmarks/scene_fit.py``: the chair's box dropped, the body 190-340 mm off balance).

:func:`infer_seat` places a plain box under the seat of a sitting body when no object's
footprint is under it: as wide and deep as ``SeatConfig.footprint_m``, its top where the seat
region's lowest point is once the body stands on the floor. Reconstruction adds it to the scene
as an object of the generic category with the source ``"inferred_seat"`` (result.json says so), so
that Stage II puts the body on it and the check sees what carries it. All positions are in the
world frame (y up, metres; the camera at the origin).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

#: an inferred object's ``source`` in a reconstruction (detected ones: "detection")
INFERRED_SEAT = "inferred_seat"


@dataclass(frozen=True)
class SeatConfig:
    """When and how a seat is inferred."""

    enabled: bool = True
    #: the box's width and depth (m): a chair's seat (the synthetic chairs: 0.42-0.56 m)
    footprint_m: float = 0.45
    #: an object counts as under the seat when the seat's centre is within its footprint grown
    #: by this (m; Stage II's own seat search, :attr:`holoscene.fit_joint.JointFitConfig.seat_search_m`)
    search_m: float = 0.1
    #: a seat this high above the floor at least and at most (m): lower, the person sits on the
    #: floor (no box); higher, the body's feet are not on the floor and its height is a guess
    min_height_m: float = 0.2
    max_height_m: float = 0.8
    #: bound on |log| of the rescale that puts the Stage I body's soles on the floor
    max_rescale: float = 0.25


def object_under(point_xz: np.ndarray, centres: np.ndarray, sizes: np.ndarray, yaws: np.ndarray,
                 grow_m: float) -> int | None:
    """The index of the first box whose footprint, grown by ``grow_m`` on every side, contains
    the (2,) floor point ``point_xz`` (world x, z), or None.

    Args:
        centres, sizes: (O, 3) boxes (world; size = full extents x, y, z); yaws: (O,) radians
            about world up, the box's x axis turned toward -z by yaw (as :mod:`holoscene.scene.boxes`).
    """
    for k in range(len(centres)):
        c, s = np.cos(yaws[k]), np.sin(yaws[k])
        d = np.asarray(point_xz, float) - np.asarray(centres[k], float)[[0, 2]]
        # the box's local x, z of the point (the inverse of the yaw turn)
        local = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
        if np.all(np.abs(local) <= np.asarray(sizes[k], float)[[0, 2]] / 2 + grow_m):
            return k
    return None


def infer_seat(seat_points_world: np.ndarray, sole_points_world: np.ndarray, floor_y: float,
               centres: np.ndarray, sizes: np.ndarray, yaws: np.ndarray,
               config: SeatConfig = SeatConfig()) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The box a sitting body sits on when no object is under its seat, or None.

    The body (its Stage I depth, from an assumed height) is first scaled about the camera so
    that the mean of its 20 lowest sole points meets the floor (the image unchanged); the box's
    footprint is centred under the seat points' mean and its top is at their lowest.

    Args:
        seat_points_world: (P, 3) the seat region's vertices (world). sole_points_world: (S, 3).
        floor_y: the floor's height. centres, sizes, yaws: the scene's boxes (see :func:`object_under`).

    Returns:
        (centre (3,), size (3,), yaw) of the box, or None when an object is under the seat, the
        feet are not below the camera, or the seat height is outside the config's range.
    """
    seat = np.asarray(seat_points_world, float).reshape(-1, 3)
    soles = np.asarray(sole_points_world, float).reshape(-1, 3)
    if not len(seat) or not len(soles):
        return None
    from holoscene.fit_joint import floor_depth_factor  # the rescale Stage II starts with

    if soles[np.argsort(soles[:, 1])[:20], 1].mean() > -1e-3:
        return None
    factor = floor_depth_factor(torch.as_tensor(soles), floor_y, lowest=20, target_m=0.0)
    factor = float(np.exp(np.clip(np.log(factor), -config.max_rescale, config.max_rescale)))
    seat = seat * factor
    centre_xz = seat[:, [0, 2]].mean(axis=0)
    if object_under(centre_xz, np.asarray(centres).reshape(-1, 3), np.asarray(sizes).reshape(-1, 3),
                    np.asarray(yaws).reshape(-1), config.search_m) is not None:
        return None
    height = float(seat[:, 1].min() - floor_y)
    if not config.min_height_m <= height <= config.max_height_m:
        return None
    size = np.array([config.footprint_m, height, config.footprint_m])
    centre = np.array([centre_xz[0], floor_y + height / 2, centre_xz[1]])
    return centre, size, 0.0
