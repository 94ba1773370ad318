"""A synthetic body made to stand as a real one does: both soles flat on the floor and the centre
of mass over them.

A pose drawn at random (``holoscene.synth.body.sample_pose``: a mode plus joint noise) and dropped
onto the floor by its lowest vertex usually touches it with one heel or one toe, its centre of
mass 3-30 cm beside its feet (the rendered scenes' standing and crouching people of the tuning
seeds, checked by ``physics_check``: 15 of 16 unbalanced). Ground truth that fails the physics
check cannot judge a reconstruction by it, so the rendered scenes' generator passes such bodies
through :func:`balance_on_floor`: a short optimisation of the pose, the global orientation and the translation that keeps the drawn
pose as far as it can while it

- puts every sole point of both feet at its height in a flat-standing foot (the sole's own
  shape, read off the model's standing mode), on the floor;
- moves the centre of mass over the centre of the soles, in the floor plane;
- keeps the soles' centre where it was on the floor (the placement the scene chose).

The result is accepted only when the centre of mass lies ``min_margin_m`` inside the convex hull
of the sole points within ``band_m`` of the floor (the test ``physics_check`` applies, on the
exact mesh); else None, and the caller draws again.

Frames: world +y up (:mod:`holoscene.camera`); the body model's output is camera-frame and goes
to the world by ``rot_world_from_cam`` (3, 3).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch

from holoscene.body.model import BodyModel, BodyParams
from holoscene.fit_joint import hull_depth
from holoscene.losses.physics import centre_of_mass, lumped_vertex_volumes

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class BalanceConfig:
    """The optimisation of :func:`balance_on_floor` (metres, radians)."""

    #: 150 left 3 of the rendered tuning scenes' 9 crouching people 6-75 mm off balance; 300 none
    iterations: int = 300
    lr: float = 0.01            #: Adam, on the pose (radians) and translation (metres)
    sole_weight: float = 1e4    #: on the mean squared sole height error (m^2): 1 at 1 cm
    com_weight: float = 1e4     #: on the squared floor distance of the centre of mass (m^2)
    place_weight: float = 1e3   #: on the squared move of the soles' centre along the floor
    pose_weight: float = 1.0    #: on the summed squared change of every joint's rotation vector
    below_weight: float = 1e5   #: on the mean squared depth of vertices below the floor
    band_m: float = 0.01        #: sole points this near the floor support (physics_check's band)
    min_margin_m: float = 0.03  #: accepted when the centre of mass is this far inside the soles


def _feet(model: BodyModel) -> tuple[torch.Tensor, torch.Tensor]:
    """(S,) sole vertex ids and (S,) their heights over their own foot's lowest sole point in the
    model's standing mode (a flat-standing sole's shape, metres)."""
    ids = model.region_vertex_ids("soles")
    params = model.zero_params(1)
    params.body_pose = model.modes["standing"][None].clone()
    with torch.no_grad():
        soles = model(params).vertices[0, ids].double()  # camera frame, rest: up is -y
    height = -soles[:, 1]
    left = soles[:, 0] > soles[:, 0].mean()
    rest = torch.empty_like(height)
    for side in (left, ~left):
        rest[side] = height[side] - height[side].min()
    return ids, rest


def com_margin(vertices_world: np.ndarray, faces: np.ndarray, sole_ids: np.ndarray, floor_y: float,
               band_m: float) -> float:
    """Distance (m) of the centre of mass's floor projection inside (+) or outside (-) the convex
    hull of the sole points within ``band_m`` of the floor; -inf with fewer than 3 such points.

    Args:
        vertices_world: (V, 3) world frame (+y up), metres. faces: (F, 3).
        sole_ids: (S,) sole vertex ids. floor_y: the floor's height (m).
    """
    v = torch.as_tensor(vertices_world, dtype=torch.float64)
    com = centre_of_mass(v, lumped_vertex_volumes(v, torch.as_tensor(faces, dtype=torch.long)))
    soles = v[torch.as_tensor(sole_ids, dtype=torch.long)]
    points = soles[soles[:, 1] <= floor_y + band_m][:, [0, 2]]
    depth = hull_depth(points, com[None, [0, 2]]) if len(points) >= 3 else None
    return float("-inf") if depth is None else float(depth[0])


def balance_on_floor(model: BodyModel, params: BodyParams, rot_world_from_cam: np.ndarray, floor_y: float,
                     config: BalanceConfig = BalanceConfig()) -> BodyParams | None:
    """The body ``params`` (batch of one) stood on the floor at ``floor_y``, both soles flat, its
    centre of mass over them; None when it stays less than ``config.min_margin_m`` inside.

    The pose moves as little as that takes (see the module docstring); the shape is kept.
    """
    rot = torch.as_tensor(rot_world_from_cam, dtype=torch.float32)
    sole_ids, rest = _feet(model)
    rest = rest.float()
    faces = model.faces
    pose0 = params.body_pose.detach().clone()
    pose = pose0.clone().requires_grad_(True)
    orient = params.global_orient.detach().clone().requires_grad_(True)
    transl = params.transl.detach().clone().requires_grad_(True)
    shape = params.shape.detach()
    with torch.no_grad():
        start = model(params).vertices[0] @ rot.T
        place = start[sole_ids][:, [0, 2]].mean(0)
    opt = torch.optim.Adam([pose, orient, transl], lr=config.lr)
    for _ in range(config.iterations):
        opt.zero_grad()
        v = model(BodyParams(orient, transl, pose, shape)).vertices[0] @ rot.T
        soles = v[sole_ids]
        com = centre_of_mass(v, lumped_vertex_volumes(v, faces))
        centre = soles[:, [0, 2]].mean(0)
        loss = (config.sole_weight * ((soles[:, 1] - floor_y - rest) ** 2).mean()
                + config.com_weight * ((com[[0, 2]] - centre) ** 2).sum()
                + config.place_weight * ((centre - place) ** 2).sum()
                + config.pose_weight * ((pose - pose0) ** 2).sum()
                + config.below_weight * (torch.relu(floor_y - v[:, 1]) ** 2).mean())
        loss.backward()
        opt.step()
    with torch.no_grad():
        out = BodyParams(orient.detach(), transl.detach(), pose.detach(), shape.clone())
        v = (model(out).vertices[0] @ rot.T).double().numpy()
        lift = floor_y - v[:, 1].min()  # the lowest vertex exactly on the floor
        out = out.with_(transl=out.transl + (rot.T @ torch.tensor([0.0, float(lift), 0.0]))[None])
        v[:, 1] += lift
    margin = com_margin(v, faces.numpy(), sole_ids.numpy(), floor_y, config.band_m)
    logger.debug("balance_on_floor: margin %.1f mm, pose moved %.3f rad (rms)", 1e3 * margin,
                 float((pose.detach() - pose0).pow(2).mean().sqrt()))
    return out if margin >= config.min_margin_m else None
