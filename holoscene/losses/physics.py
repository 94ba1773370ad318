"""Physical plausibility terms beyond the paper: support, floor non-penetration and static balance.

What the independent check (:mod:`physics_check`) verifies is what these terms aim at: a body's
support region within a small band of its supporting surface, no vertex below the floor, and the
floor projection of the body's centre of mass inside its support (IPMAN, Tripathi et al.,
CVPR 2023: centre of mass against the centre of pressure of a soft contact). They are holoscene's
own differentiable functions; nothing here calls a physics engine.

Frames: world, +y up, metres (heights are world y minus the supporting surface's height, or a
signed distance to an object surface). Shape letters: V vertices, F faces, P points.
"""

from __future__ import annotations

import torch


def _check_points(name: str, points: torch.Tensor, dim: int) -> None:
    if points.dim() != 2 or points.shape[-1] != dim:
        raise ValueError(f"{name} must be (P, {dim}), got {tuple(points.shape)}")


def below_surface(heights: torch.Tensor, tolerance_m: float = 0.003) -> torch.Tensor:
    """Squared depth below a supporting surface beyond ``tolerance_m``, summed (m^2).

    Args:
        heights: (P,) signed heights of points above the surface (metres; negative: below).
        tolerance_m: depth allowed without cost (a contact is a few millimetres deep).
    """
    if heights.dim() != 1:
        raise ValueError(f"heights must be (P,), got {tuple(heights.shape)}")
    return (torch.relu(-heights - tolerance_m) ** 2).sum()


def soft_min(values: torch.Tensor, temperature: float) -> torch.Tensor:
    """-t log(mean(exp(-values / t))) over (P,) values: the minimum, smoothed on the scale ``t``
    (at most ``t log P`` above the true minimum; equal to it for one value)."""
    if values.dim() != 1 or values.numel() == 0:
        raise ValueError(f"values must be a non-empty (P,) tensor, got {tuple(values.shape)}")
    n = torch.tensor(float(values.numel()), dtype=values.dtype)
    return -temperature * (torch.logsumexp(-values / temperature, dim=0) - torch.log(n))


def support_gap(heights: torch.Tensor, target_m: float = 0.002, temperature_m: float = 0.002) -> torch.Tensor:
    """(lowest height - target)^2 of a support region (m^2): the region rests on its surface.

    The lowest height is a soft minimum (:func:`soft_min`) so that the gradient spreads over the
    few lowest points rather than jumping between them.

    Args:
        heights: (P,) heights of the region's points above their supporting surface (metres).
        target_m: where the lowest point should be (a contact within the check's tolerance).
        temperature_m: the soft minimum's scale.
    """
    return (soft_min(heights, temperature_m) - target_m) ** 2


def lumped_vertex_volumes(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(V,) volume lumped at each vertex of a closed mesh (m^3), for :func:`centre_of_mass`.

    Every face spans a tetrahedron with the vertex mean c; a third of its signed volume goes to
    each of the face's vertices. The volumes sum to the mesh's volume (exactly for a closed mesh).

    Args:
        vertices: (V, 3) metres. faces: (F, 3) long, counter-clockwise seen from outside.
    """
    _check_points("vertices", vertices, 3)
    c = vertices.mean(dim=0)
    a, b, d = (vertices[faces[:, k]] - c for k in range(3))
    vol = (a * torch.cross(b, d, dim=-1)).sum(dim=-1) / 6.0  # (F,) signed tetra volumes
    return torch.zeros(vertices.shape[0], dtype=vertices.dtype).index_add_(
        0, faces.reshape(-1), (vol / 3.0).repeat_interleave(3))


def centre_of_mass(vertices: torch.Tensor, volumes: torch.Tensor, counts: torch.Tensor | None = None) -> torch.Tensor:
    """(3,) centre of mass of a uniform-density solid from (P, 3) surface vertices and the volume
    (P,) lumped at each (:func:`lumped_vertex_volumes`, or :func:`sample_weights` on a subsample).

    The solid's centroid is sum_f V_f (a + b + c + m) / 4 / V over the tetrahedra on the vertex
    mean m, which is m / 4 + 3/4 of the volume-weighted vertex mean. ``counts`` (P,): how many of
    the mesh's vertices each point stands for (None: one each), for the vertex mean.
    """
    _check_points("vertices", vertices, 3)
    if volumes.shape != vertices.shape[:1] or (counts is not None and counts.shape != vertices.shape[:1]):
        raise ValueError(f"volumes and counts must be ({vertices.shape[0]},), got {tuple(volumes.shape)}")
    weighted = (volumes[:, None] * vertices).sum(dim=0) / volumes.sum()
    mean = vertices.mean(dim=0) if counts is None else (counts[:, None] * vertices).sum(dim=0) / counts.sum()
    return 0.25 * mean + 0.75 * weighted


def sample_weights(vertices: torch.Tensor, faces: torch.Tensor,
                   sample_ids: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The lumped volumes and vertex counts of a closed mesh gathered at a subsample of its
    vertices: every vertex gives both to its nearest sample (in this pose), so that
    :func:`centre_of_mass` on the samples alone estimates the whole solid's.

    Args:
        vertices: (V, 3) the full mesh (metres). faces: (F, 3). sample_ids: (S,) long.

    Returns:
        (S,) volumes (m^3, summing to the mesh's volume) and (S,) counts (summing to V).
    """
    volumes = lumped_vertex_volumes(vertices, faces)
    nearest = torch.cdist(vertices, vertices[sample_ids]).argmin(dim=1)  # (V,)
    s = sample_ids.shape[0]
    gathered = torch.zeros(s, dtype=vertices.dtype).index_add_(0, nearest, volumes)
    counts = torch.zeros(s, dtype=vertices.dtype).index_add_(0, nearest, torch.ones_like(volumes))
    return gathered, counts


def centre_of_pressure(points_xz: torch.Tensor, heights: torch.Tensor, band_m: float = 0.01,
                       temperature_m: float = 0.004) -> torch.Tensor:
    """(2,) the soft-contact-weighted mean of support points on the floor plane (IPMAN's
    pressure): weight sigmoid((band - height) / t), so points within ``band_m`` of their surface
    carry the load. It is a convex combination of the points, so it lies inside their hull.

    Args:
        points_xz: (P, 2) floor-plane coordinates (world x, z) of the candidate support points.
        heights: (P,) their heights above their supporting surface (metres).
    """
    _check_points("points_xz", points_xz, 2)
    w = torch.sigmoid((band_m - heights) / temperature_m)
    return (w[:, None] * points_xz).sum(dim=0) / w.sum().clamp(min=1e-9)


def balance(com_xz: torch.Tensor, points_xz: torch.Tensor, heights: torch.Tensor, band_m: float = 0.01,
            temperature_m: float = 0.004) -> torch.Tensor:
    """Static balance (m^2): squared floor-plane distance from the centre of mass's projection
    (2,) to the centre of pressure of the support points (:func:`centre_of_pressure`).

    Zero when the centre of mass is over the middle of the support; the centre of pressure is
    inside the support polygon, so a small value means the centre of mass is inside it too.
    """
    if com_xz.shape != (2,):
        raise ValueError(f"com_xz must be (2,), got {tuple(com_xz.shape)}")
    cop = centre_of_pressure(points_xz, heights, band_m, temperature_m)
    return ((com_xz - cop) ** 2).sum()
