"""The scene's parameters and the Stage I within-scene refinement (paper section 3.3).

The scene (world frame, +y up, metres, radians) is held by :class:`SceneState`: per object a
box (centre, log-size, yaw), its template and canonical SDF grid; the camera pitch and roll; the
floor height (the layout box's bottom) and the layout box. Stage I refines the boxes (and,
optionally, the camera) with Adam on

    lambda1 * L_J^scene + lambda2 * L_P^scene + w_size * size prior,

where the size prior (mean squared log-ratio to the category's prior size) is ours: it stands in
for the prior that the paper's ODN network learnt, and without it a box's size and depth trade
freely along the viewing ray.

The paper's learning rates (1e-4) apply to network weights; ours act on the box parameters
directly, so they are in metres and radians per step (see :class:`SceneFitConfig`).
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch

from holoscene.camera import Intrinsics
from holoscene.losses import scene as LS
from holoscene.scene.boxes import box_corners_world, place_points, world_to_cam
from holoscene.scene.init import SceneInit
from holoscene.scene.parts import stack_parts
from holoscene.scene.sdf import DEFAULT_RESOLUTION, load_or_build, stack_grids
from holoscene.scene.templates import Template, stack_outlines, stack_surface_samples

logger = logging.getLogger(__name__)


#: overlaps of object surface samples this deep are free (metres): the distance grids are good to
#: about a centimetre, and the physics check allows 20 mm
OVERLAP_TOLERANCE_M = 0.01


@dataclass(frozen=True)
class SceneFitConfig:
    """Stage I scene refinement. Weights of 0 switch a term off."""

    iterations: int = 150
    lr_centre: float = 0.01        #: metres per step
    lr_log_size: float = 0.005
    lr_yaw: float = 0.005          #: radians per step
    lr_camera: float = 0.001
    reprojection: float = 1.0      #: lambda1
    reprojection_beta_px: float = 4.0  #: SmoothL1 threshold (px): quadratic below, L1 above
    object_penetration: float = 0.1  #: lambda2
    #: ours: object surface samples inside other objects (:func:`holoscene.losses.scene.object_overlap`,
    #: m^2 summed over ``overlap_samples`` samples per object), which lambda2's coarse cells miss
    object_overlap: float = 100.0
    overlap_samples: int = 400
    size_prior: float = 100.0      #: ours, see the module docstring
    optimise_camera: bool = False  #: off: the floor solve of the initialisation set the camera
    #: keep every box standing on the floor (its centre height is the floor + half its height, in the
    #: graph: SceneState.box_centre).
    #: Ours: the paper's Stage I has no floor, but its boxes come from a network; ours come from
    #: the joint floor solve (holoscene.scene.floor_solve), and without the floor the size prior
    #: slides each box back along its ray to the depth of its prior size.
    objects_on_floor: bool = True
    penetration_cells: int = 8     #: cells per axis of each object's penetration grid
    sdf_resolution: int = DEFAULT_RESOLUTION

    def to_dict(self) -> dict:
        return asdict(self)


#: the least initial extent of a box, as a fraction of its category's prior: the initialiser gave
#: a cabinet cut by the image's border a height of 7e-9 m (rendered scene 00001 without its
#: camera); in log space it never grew back, and the physics check refused the flat mesh
MIN_SIZE_FRACTION = 0.25


class SceneState:
    """The scene's tensors (leaves the optimisers own) and its fixed per-object data.

    Attributes:
        centre (O, 3), log_size (O, 3), yaw (O,): boxes, world frame.
        pitch, roll, floor_y: scalars. layout_centre, layout_size: (3,).
        prior_size: (O, 3) size priors. grids: (O, 4, R, R, R); half_extent: float.
        outline: (O, P, 3) each template's hull vertices (unit cube), for the box reprojection.
        surface: (O, N, 3) each template's surface samples (unit cube), for object-in-body.
        parts: (O, Q, K, 4) the templates' convex parts (:func:`holoscene.scene.parts.stack_parts`)
            or None (a template without); room_points: (O, M, 3) surface samples and corners.
        cells: (C, 3) unit-cube cell centres; cell_weight: (O, C) inside-own-mesh mask.
        boxes_2d: (O, 4) detected boxes (px).
        on_floor: the boxes stand on the floor (:meth:`box_centre`); set by each stage from its
            ``objects_on_floor``.
    """

    def __init__(self, init: SceneInit, prior_size: np.ndarray, templates: list[Template],
                 boxes_2d: np.ndarray, resolution: int, cells_per_axis: int, overlap_samples: int = 400) -> None:
        f32 = torch.float32
        self.centre = torch.tensor(init.centre, dtype=f32)
        floor = MIN_SIZE_FRACTION * np.asarray(prior_size, dtype=np.float64).reshape(-1, 3)
        self.log_size = torch.tensor(np.log(np.maximum(init.size, floor)), dtype=f32)
        self.yaw = torch.tensor(init.yaw, dtype=f32)
        self.pitch = torch.tensor(init.pitch, dtype=f32)
        self.roll = torch.tensor(init.roll, dtype=f32)
        self.floor_y = torch.tensor(init.floor_y, dtype=f32)
        self.camera_cov = init.camera_cov  # the initialiser's, kept for the result (not updated)
        self.on_floor = False
        self.layout_centre = torch.tensor(init.layout_centre, dtype=f32)
        self.layout_size = torch.tensor(init.layout_size, dtype=f32)
        self.prior_size = torch.tensor(prior_size, dtype=f32).reshape(-1, 3)
        self.boxes_2d = torch.tensor(boxes_2d, dtype=f32).reshape(-1, 4)
        self.templates = list(templates)
        self.outline = torch.tensor(stack_outlines(self.templates), dtype=f32)
        self.surface = torch.tensor(stack_surface_samples(self.templates), dtype=f32)
        stride = max(1, self.surface.shape[1] // overlap_samples)
        self.overlap_surface = self.surface[:, ::stride].contiguous()
        self.cells = LS.cell_lattice(cells_per_axis)
        if templates:
            grids = [load_or_build(t, resolution) for t in templates]
            self.grids, self.half_extent = stack_grids(grids)
            self.parts = stack_parts(self.templates)
            # where Stage II's last step looks for one object inside another (with the parts):
            # the surface samples and the mesh's corners, padded by repeating the first
            corners = [t.vertices for t in self.templates]
            longest = max(len(c) for c in corners)
            self.room_points = torch.cat([self.surface, torch.tensor(np.stack(
                [np.concatenate([c, np.repeat(c[:1], longest - len(c), 0)]) for c in corners]), dtype=f32)], dim=1)
            self.cell_weight = torch.stack([_inside_mask(g.values, g.half_extent, self.cells) for g in grids])
        else:
            self.grids = torch.zeros(0, 4, resolution, resolution, resolution)
            self.half_extent = 0.75
            self.cell_weight = torch.zeros(0, self.cells.shape[0])
            self.parts, self.room_points = None, self.surface

    @property
    def num_objects(self) -> int:
        return int(self.centre.shape[0])

    def size(self) -> torch.Tensor:
        return self.log_size.exp()

    def box_centre(self, floor_gradient: bool = True) -> torch.Tensor:
        """(O, 3) the boxes' centres as every loss reads them (world, metres).

        With ``on_floor`` the height is not free: y = floor_y + half the box's height, inside the
        autograd graph, so a loss that moves the floor moves every box with it and the boxes'
        reprojection pulls back on the floor (as in the initialiser's joint floor solve). The
        ``centre`` leaf then only carries x and z (its y gets no gradient; :meth:`stand_on_floor`
        keeps it equal to this for readers of the state).
        """
        if not self.on_floor:
            return self.centre
        floor = self.floor_y if floor_gradient else self.floor_y.detach()
        y = floor + self.size()[:, 1] / 2
        return torch.stack([self.centre[:, 0], y, self.centre[:, 2]], dim=1)

    def corners_cam(self) -> torch.Tensor:
        """(O, 8, 3) box corners in the camera frame."""
        return world_to_cam(box_corners_world(self.box_centre(), self.size(), self.yaw), self.pitch, self.roll)

    def stand_on_floor(self) -> None:
        """Put every box's bottom on the floor (in place, outside autograd): centre y =
        floor_y + half the height."""
        with torch.no_grad():
            self.centre[:, 1] = self.floor_y + self.size()[:, 1] / 2

    def outline_cam(self) -> torch.Tensor:
        """(O, P, 3) the placed templates' outline points in the camera frame (their projections
        bound each object's image box)."""
        return world_to_cam(place_points(self.outline, self.box_centre(), self.size(), self.yaw), self.pitch,
                            self.roll)

    def detached_copy(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k).detach().numpy().copy() for k in
                ("centre", "log_size", "yaw", "pitch", "roll", "floor_y", "layout_centre", "layout_size")}


def _inside_mask(values: np.ndarray, half_extent: float, cells: torch.Tensor) -> torch.Tensor:
    """(C,) 1.0 where a unit-cube cell centre lies inside the template (grid distance < 0)."""
    grid = torch.from_numpy(values[None, :1])
    coords = (cells / half_extent).view(1, 1, 1, -1, 3)
    d = torch.nn.functional.grid_sample(grid, coords, align_corners=True).view(-1)
    return (d < 0).to(torch.float32)


def scene_losses(state: SceneState, intr: Intrinsics, beta_px: float) -> dict[str, torch.Tensor]:
    """The Stage I terms (unweighted), each a scalar tensor; ``beta_px``: the SmoothL1 threshold."""
    size = state.size()
    out = {"reprojection": LS.box_reprojection(state.outline_cam(), state.boxes_2d, intr, beta_px)}
    out["object_penetration"] = LS.object_penetration(state.cells, state.cell_weight, state.grids,
                                                      state.half_extent, state.box_centre(), size, state.yaw)
    ratio = state.log_size - state.prior_size.log()
    out["object_overlap"] = LS.object_overlap(state.overlap_surface, state.grids, state.half_extent,
                                              state.box_centre(), size, state.yaw, OVERLAP_TOLERANCE_M)
    out["size_prior"] = (ratio**2).sum(dim=1).mean() if state.num_objects else size.sum() * 0.0
    return out


def weighted_sum(terms: dict[str, torch.Tensor], weights: dict[str, float]) -> torch.Tensor:
    """Sum of ``weights[name] * terms[name]`` over the terms with a non-zero weight."""
    total = torch.zeros(())
    for name, value in terms.items():
        w = weights.get(name, 0.0)
        if w:
            total = total + w * value
    return total


def fit_scene_stage1(state: SceneState, intr: Intrinsics, config: SceneFitConfig) -> dict:
    """Refine the scene in place with Adam on the Stage I objective. Returns a log dict."""
    t0 = time.perf_counter()
    if state.num_objects == 0 or config.iterations == 0:
        return {"seconds": 0.0, "iterations": 0, "losses": {}}
    groups = [{"params": [state.centre], "lr": config.lr_centre},
              {"params": [state.log_size], "lr": config.lr_log_size},
              {"params": [state.yaw], "lr": config.lr_yaw}]
    if config.optimise_camera:
        groups.append({"params": [state.pitch, state.roll], "lr": config.lr_camera})
    leaves = [p for g in groups for p in g["params"]]
    state.on_floor = config.objects_on_floor
    for p in leaves:
        p.requires_grad_(True)
    opt = torch.optim.Adam(groups)
    weights = {"reprojection": config.reprojection, "object_penetration": config.object_penetration,
               "object_overlap": config.object_overlap, "size_prior": config.size_prior}
    for _ in range(config.iterations):
        opt.zero_grad()
        loss = weighted_sum(scene_losses(state, intr, config.reprojection_beta_px), weights)
        loss.backward()
        opt.step()
        if config.objects_on_floor:
            state.stand_on_floor()
    for p in leaves:
        p.requires_grad_(False)
    with torch.no_grad():
        final = {k: float(v) for k, v in scene_losses(state, intr, config.reprojection_beta_px).items()}
    return {"seconds": time.perf_counter() - t0, "iterations": config.iterations, "losses": final}
