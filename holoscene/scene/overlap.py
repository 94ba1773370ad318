"""How deep candidate boxes' templates overlap one another, and a yaw choice that keeps them apart.

The initialiser (:mod:`holoscene.scene.init`) solves every object's box for several yaw
candidates, each on the floor and fitting its 2D box; picking each object's best candidate on
its own can put two pieces of furniture inside each other (a bed 2 m deep through the cabinet
before it: the physics check's object-object penetrations of 15-50 cm on the scene benchmark
come from there, and Stage II, whose yaws are fixed, cannot undo them). Here the overlap is
measured on the templates' meshes, not their boxes, so a chair tucked under a table (its box
inside the table's box, its mesh clear of the table's) costs nothing.

Frames: world, +y up (:mod:`holoscene.camera`); boxes as in :mod:`holoscene.scene.boxes`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from holoscene.scene.boxes import place_points
from holoscene.scene.sdf import sdf_and_normal_to_boxes


@dataclass(frozen=True)
class TemplateSolids:
    """What the overlap needs of each object's template: (O, N, 3) surface samples in the unit
    cube, the (O, 4, R, R, R) canonical distance grids and their half-extent
    (:func:`holoscene.scene.sdf.stack_grids`)."""

    surface: torch.Tensor
    grids: torch.Tensor
    half_extent: float


@dataclass(frozen=True)
class OverlapConfig:
    """Settings of :func:`pick_yaws`. Costs are in the floor solve's units (a box's squared
    normalised edge residual; :class:`holoscene.scene.floor_solve.FloorSolveConfig`)."""

    #: overlaps up to this depth are free (metres): template meshes are approximations, and
    #: the physics check allows 20 mm
    tolerance_m: float = 0.02
    #: the depth (metres) that costs as much as one box edge off by its noise
    sigma_m: float = 0.05
    samples: int = 400      #: surface samples per object (of the template's 2400)
    #: every combination of candidates is tried up to this many (12 yaws: up to 4 objects),
    #: else coordinate descent from each object's own best for at most ``max_sweeps`` sweeps
    max_combinations: int = 50_000
    max_sweeps: int = 6


def candidate_overlaps(solids: TemplateSolids, centre: torch.Tensor, size: torch.Tensor, yaw: torch.Tensor,
                       samples: int = 400) -> torch.Tensor:
    """(O, K, O, K) how deep object i at candidate a and object j at candidate b overlap (metres):
    the deepest of i's surface samples inside j's template or of j's inside i's; 0 for i == j.

    Args:
        solids: the O objects' templates.
        centre, size: (O, K, 3) each object's candidate boxes (world, metres); yaw: (O, K) radians.
        samples: surface samples per object (evenly strided over the template's).
    """
    o, k = centre.shape[:2]
    if o == 0:
        return torch.zeros(0, k, 0, k)
    stride = max(1, solids.surface.shape[1] // samples)
    surface = solids.surface[:, ::stride].to(torch.float32)  # (O, N, 3)
    n = surface.shape[1]
    c, s, y = (t.reshape(o * k, *t.shape[2:]).to(torch.float32) for t in (centre, size, yaw))
    with torch.no_grad():
        pts = place_points(surface.repeat_interleave(k, dim=0), c, s, y).reshape(-1, 3)  # (O K N, 3)
        grids = solids.grids.repeat_interleave(k, dim=0)
        dist, _ = sdf_and_normal_to_boxes(pts, grids, solids.half_extent, c, s, y)  # (O K, O K N)
    inside = torch.relu(-dist).reshape(o, k, o, k, n).amax(dim=-1)  # [j, b, i, a]: i's points in j
    depth = torch.maximum(inside, inside.permute(2, 3, 0, 1))
    depth[torch.arange(o), :, torch.arange(o), :] = 0.0
    return depth


def _pair_costs(overlap: np.ndarray, config: OverlapConfig) -> np.ndarray:
    """(O, K, O, K) soft-L1 cost of each overlap beyond ``tolerance_m``, in units of ``sigma_m``."""
    r = np.maximum(np.asarray(overlap, dtype=np.float64) - config.tolerance_m, 0.0) / config.sigma_m
    return 2.0 * (np.sqrt(1.0 + r * r) - 1.0)


def pick_yaws(cost: np.ndarray, overlap: np.ndarray, config: OverlapConfig = OverlapConfig()) -> np.ndarray:
    """(O,) one candidate per object: the least total of its own cost and the overlaps' costs.

    The total is sum_i cost[i, a_i] + sum_{i<j} soft_l1(max(0, overlap - tolerance) / sigma),
    minimised over every combination when there are at most ``max_combinations``, else by
    coordinate descent (each object in turn takes its best candidate with the others fixed)
    from each object's own best, every sweep lowering the total or ending the search.

    Args:
        cost: (O, K) each object's own cost per candidate (reprojection, size and yaw prior).
        overlap: (O, K, O, K) :func:`candidate_overlaps` (metres).
    """
    cost = np.asarray(cost, dtype=np.float64)
    o, k = cost.shape
    if overlap.shape != (o, k, o, k):
        raise ValueError(f"overlap must be {(o, k, o, k)}, got {tuple(overlap.shape)}")
    pair = _pair_costs(overlap, config)
    pick = cost.argmin(axis=1)
    rows = np.arange(o)
    if not np.any(pair[rows[:, None], pick[:, None], rows[None], pick[None]] > 0):
        return pick  # each object's own best already keeps them apart
    if k ** o <= config.max_combinations:
        combos = np.stack(np.meshgrid(*[np.arange(k)] * o, indexing="ij"), axis=-1).reshape(-1, o)  # (C, O)
        total = cost[rows, combos].sum(axis=1)
        for i in range(o):
            for j in range(i + 1, o):
                total = total + pair[i, combos[:, i], j, combos[:, j]]
        return combos[int(total.argmin())]
    for _ in range(config.max_sweeps):
        changed = False
        for i in range(o):
            others = rows != i
            total = cost[i] + pair[i][:, rows[others], pick[others]].sum(axis=1)  # (K,)
            best = int(total.argmin())
            if total[best] < total[pick[i]] - 1e-12:
                pick[i], changed = best, True
        if not changed:
            break
    return pick


def total_cost(cost: np.ndarray, overlap: np.ndarray, pick: np.ndarray, config: OverlapConfig = OverlapConfig()) -> float:
    """The objective :func:`pick_yaws` lowers, for one choice ``pick`` (O,)."""
    o = len(pick)
    pair = _pair_costs(overlap, config)
    own = float(np.asarray(cost)[np.arange(o), pick].sum())
    return own + sum(float(pair[i, pick[i], j, pick[j]]) for i in range(o) for j in range(i + 1, o))
