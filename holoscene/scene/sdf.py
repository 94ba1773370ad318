"""Canonical signed-distance grids of the templates and a differentiable sampler in box frames.

Sign convention (as in the paper): negative inside the mesh, positive outside. Metres.

Each template gets one grid, computed once with ``trimesh.proximity.signed_distance`` on a
regular lattice over ``[-h, h]^3`` of the unit-cube frame (``h = 0.5 + padding``) and cached on
disk under ``$HOLOSCENE_CACHE_DIR/sdf`` (default ``~/.cache/holoscene/sdf``), keyed by a hash
of the mesh and the lattice. The grid stores 4 channels: the distance and its normalised
gradient (by central differences), indexed ``[channel, z, y, x]`` as ``grid_sample`` expects.

Sampling (:func:`signed_distance_to_boxes`) maps world points into each object's box frame,
``u = R_y(yaw)^T (p - centre) / size``, samples the grid trilinearly
(``align_corners=True``: the first and last lattice points sit at -h and +h), and converts the
unit-cube distance to metres with the first-order correction for non-uniform scaling,
``d_m = d_u / |n / size|`` (``n`` the unit gradient in the unit frame): exact next to a flat
face, whatever the scaling. Points outside the lattice are clamped to it and the metric
distance from the clamp point is added (an upper bound, positive: the sign stays right).
Gradients flow to the points, the centre, the size and the yaw.

Measured against ``trimesh.proximity.signed_distance`` on the exactly scaled mesh
(``benchmarks/sdf_accuracy.py``, R = 48, aspect ratios up to 6:1, yaw 0.7): within 5 cm of the
surface the error has a median under 0.5 mm and a 90th percentile of 2-11 mm; 5-50 cm away the
90th percentile is 2-8 cm and the maximum up to 0.5 m (far distances are rough: fine for contact
and penetration, not a metric distance far away). The sign is wrong for at most 1 % of the
points more than 1 cm from the surface, all next to parts thinner than a grid cell (a
bookshelf's 2.5 cm shelves in a 1.8 m box); R = 32 cannot resolve a chair's 4 cm seat.
"""

from __future__ import annotations

import hashlib
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
import trimesh

from holoscene.scene.templates import Template

logger = logging.getLogger(__name__)

GRID_VERSION = 1
DEFAULT_RESOLUTION = 48
DEFAULT_PADDING = 0.25


@dataclass(frozen=True)
class SdfGrid:
    """One template's canonical grid.

    Attributes:
        name: the template's name.
        values: (4, R, R, R) float32: signed distance (unit-cube units) and unit gradient
            (x, y, z), indexed [channel, z, y, x].
        half_extent: the lattice spans [-half_extent, half_extent]^3 (unit-cube units).
    """

    name: str
    values: np.ndarray
    half_extent: float

    @property
    def resolution(self) -> int:
        return int(self.values.shape[-1])


def cache_dir() -> Path:
    """``$HOLOSCENE_CACHE_DIR`` or ``~/.cache/holoscene``."""
    return Path(os.environ.get("HOLOSCENE_CACHE_DIR", Path.home() / ".cache" / "holoscene"))


def lattice(resolution: int, half_extent: float) -> np.ndarray:
    """(R^3, 3) lattice points (x, y, z) in [z, y, x] raster order (x fastest)."""
    g = np.linspace(-half_extent, half_extent, resolution)
    zz, yy, xx = np.meshgrid(g, g, g, indexing="ij")
    return np.stack([xx, yy, zz], axis=-1).reshape(-1, 3)


def build_grid(template: Template, resolution: int = DEFAULT_RESOLUTION,
               padding: float = DEFAULT_PADDING) -> SdfGrid:
    """Compute a template's grid (slow: seconds at R = 48; use :func:`load_or_build`)."""
    if resolution < 4:
        raise ValueError(f"resolution must be >= 4, got {resolution}")
    h = 0.5 + padding
    pts = lattice(resolution, h)
    # trimesh: positive inside; ours: negative inside.
    dist = -trimesh.proximity.signed_distance(template.to_trimesh(), pts)
    d = dist.reshape(resolution, resolution, resolution)
    step = 2 * h / (resolution - 1)
    gz, gy, gx = np.gradient(d, step)
    grad = np.stack([gx, gy, gz])
    grad /= np.maximum(np.linalg.norm(grad, axis=0, keepdims=True), 1e-6)
    values = np.concatenate([d[None], grad]).astype(np.float32)
    return SdfGrid(template.name, values, h)


def _key(template: Template, resolution: int, padding: float) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(template.vertices, np.float64).tobytes())
    h.update(np.ascontiguousarray(template.faces, np.int64).tobytes())
    h.update(f"{resolution}:{padding:.6f}:{GRID_VERSION}".encode())
    return h.hexdigest()[:20]


def grid_path(template: Template, resolution: int = DEFAULT_RESOLUTION,
              padding: float = DEFAULT_PADDING, directory: Path | None = None) -> Path:
    """Where the template's grid is cached: ``<directory or cache_dir()>/sdf/<name>-<key>.npy``."""
    name = f"{template.name.replace('/', '__')}-{_key(template, resolution, padding)}.npy"
    return (directory or cache_dir()) / "sdf" / name


def load_or_build(template: Template, resolution: int = DEFAULT_RESOLUTION,
                  padding: float = DEFAULT_PADDING, directory: Path | None = None) -> SdfGrid:
    """The template's grid from the disk cache, building and saving it on a miss."""
    path = grid_path(template, resolution, padding, directory)
    directory = path.parent
    if path.exists():
        try:
            return SdfGrid(template.name, np.load(path), 0.5 + padding)
        except (OSError, ValueError):
            logger.warning("corrupt SDF cache file %s: rebuilding", path)
    start = time.perf_counter()
    grid = build_grid(template, resolution, padding)
    directory.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
    np.save(tmp, grid.values)
    os.replace(tmp, path)
    logger.info("SDF grid %s (%d^3) built in %.1f s", template.name, resolution, time.perf_counter() - start)
    return grid


def stack_grids(grids: list[SdfGrid]) -> tuple[torch.Tensor, float]:
    """(O, 4, R, R, R) float32 tensor of the grids (one per object) and their common half-extent."""
    if not grids:
        raise ValueError("stack_grids needs at least one grid")
    shapes = {g.values.shape for g in grids}
    extents = {round(g.half_extent, 9) for g in grids}
    if len(shapes) != 1 or len(extents) != 1:
        raise ValueError(f"grids differ in shape or extent: {shapes}, {extents}")
    return torch.from_numpy(np.stack([g.values for g in grids])), grids[0].half_extent


def yaw_matrix(yaw: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations about +y by ``yaw`` (radians): local -> world."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    o, z = torch.ones_like(yaw), torch.zeros_like(yaw)
    return torch.stack([c, z, s, z, o, z, -s, z, c], dim=-1).reshape(*yaw.shape, 3, 3)


def world_to_box(points: torch.Tensor, centre: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Points in each box's (unscaled, metric) local frame.

    Args:
        points: (P, 3) or (O, P, 3) world points (metres).
        centre: (O, 3) box centres (world, metres). yaw: (O,) radians.

    Returns:
        (O, P, 3) local coordinates (metres).
    """
    rel = points.unsqueeze(0) - centre[:, None, :] if points.dim() == 2 else points - centre[:, None, :]
    rot = yaw_matrix(yaw)  # local -> world; world -> local is its transpose
    return torch.einsum("opi,oij->opj", rel, rot)


def sdf_and_normal_to_boxes(points: torch.Tensor, grids: torch.Tensor, half_extent: float,
                            centre: torch.Tensor, size: torch.Tensor,
                            yaw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Signed distance (metres, negative inside) and outward unit normal of each placed template.

    Args:
        points: (P, 3) world points shared by all objects, or (O, P, 3) one set per object.
        grids: (O, 4, R, R, R) the objects' canonical grids (:func:`stack_grids`).
        half_extent: the grids' lattice half-extent (unit-cube units).
        centre: (O, 3) box centres (world, metres); size: (O, 3) full extents (x, y = up, z),
            > 0; yaw: (O,) radians about world +y.

    Returns:
        distance (O, P) and normal (O, P, 3) (world frame, unit: the direction in which the
        distance grows). Both differentiable in points, centre, size and yaw.
    """
    if grids.dim() != 5 or grids.shape[1] != 4 or grids.shape[0] != centre.shape[0]:
        raise ValueError(f"grids must be (O, 4, R, R, R) with O = {centre.shape[0]}, got {tuple(grids.shape)}")
    if points.shape[-1] != 3 or points.dim() not in (2, 3):
        raise ValueError(f"points must be (P, 3) or (O, P, 3), got {tuple(points.shape)}")
    local = world_to_box(points, centre, yaw)
    unit = local / size[:, None, :]
    clamped = unit.clamp(-half_extent, half_extent)
    coords = (clamped / half_extent).to(grids.dtype)
    o, p = coords.shape[:2]
    sample = F.grid_sample(grids, coords.view(o, 1, 1, p, 3), mode="bilinear",
                           padding_mode="border", align_corners=True).view(o, 4, p)
    normal_unit = sample[:, 1:].transpose(1, 2).contiguous()  # (O, P, 3); norms of the strided
    # view were 8x slower (1.2 ms against 0.15 for 3 x 2.6k points, forward and backward)
    normal_unit = normal_unit / normal_unit.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    grad_local = normal_unit / size[:, None, :]  # gradient of d_unit w.r.t. metric local coords
    grad_norm = grad_local.norm(dim=-1).clamp(min=1e-6)
    outside = ((unit - clamped) * size[:, None, :]).norm(dim=-1)
    distance = sample[:, 0] / grad_norm + outside
    normal_world = torch.einsum("oij,opj->opi", yaw_matrix(yaw), grad_local / grad_norm[..., None])
    return distance, normal_world


def signed_distance_to_boxes(points: torch.Tensor, grids: torch.Tensor, half_extent: float,
                             centre: torch.Tensor, size: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """(O, P) signed distances only; see :func:`sdf_and_normal_to_boxes` for the arguments."""
    return sdf_and_normal_to_boxes(points, grids, half_extent, centre, size, yaw)[0]


def warm_grids(resolution: int = DEFAULT_RESOLUTION) -> tuple[int, float]:
    """Build (or load) the grid of every built-in template, one after the other, in this process;
    returns (count, seconds). ``holoscene warmup`` builds them in parallel processes instead
    (:func:`holoscene.warmup.warm_caches`)."""
    from holoscene.scene.templates import all_builtin_templates

    start = time.perf_counter()
    templates = all_builtin_templates()
    for template in templates:
        load_or_build(template, resolution)
    return len(templates), time.perf_counter() - start
