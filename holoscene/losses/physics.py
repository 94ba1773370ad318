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


def lowest_mean(values: torch.Tensor, count: int) -> torch.Tensor:
    """The mean of the ``count`` lowest of (P,) values (all of them when P <= count): the lowest
    value, smoothed over its neighbours so that the gradient does not jump between vertices; on a
    flat region resting on its surface it equals the minimum."""
    if values.dim() != 1 or values.numel() == 0:
        raise ValueError(f"values must be a non-empty (P,) tensor, got {tuple(values.shape)}")
    return torch.topk(values, min(count, values.numel()), largest=False).values.mean()


def support_gap(heights: torch.Tensor, target_m: float = 0.002, count: int = 5) -> torch.Tensor:
    """(lowest height - target)^2 of a support region (m^2): the region rests on its surface.

    The lowest height is the mean of the ``count`` lowest (:func:`lowest_mean`). (A soft minimum
    over the whole region sat up to t log P above the minimum: with P = 100 sole vertices and
    t = 2 mm, 9 mm, so that its target put the soles 3-8 mm into the floor.)

    Args:
        heights: (P,) heights of the region's points above their supporting surface (metres).
        target_m: where the lowest points should be (a contact within the check's tolerance).
        count: how many of the lowest points stand for the region's bottom.
    """
    return (lowest_mean(heights, count) - target_m) ** 2


def flat_on_surface(heights: torch.Tensor, rest_heights: torch.Tensor, slack_m: float) -> torch.Tensor:
    """How far a region that rests flat is from lying on its surface (m^2): the mean of
    relu(height - rest height - slack)^2 over its points, where a point's rest height is its
    height over the region's lowest point when the region lies flat (a sole's bottom in the
    standing pose). Zero when every point is within ``slack_m`` of where a flat region puts it;
    points below stay free (:func:`below_surface` holds them).

    Args:
        heights: (P,) heights of the points above their supporting surface (metres).
        rest_heights: (P,) their heights over the region's lowest point when it lies flat.
    """
    if heights.dim() != 1 or heights.shape != rest_heights.shape:
        raise ValueError(f"heights and rest_heights must both be (P,), got {tuple(heights.shape)} "
                         f"and {tuple(rest_heights.shape)}")
    return (torch.relu(heights - rest_heights - slack_m) ** 2).mean()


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


def nearest_sample(vertices: torch.Tensor, sample_ids: torch.Tensor, chunk: int = 4096) -> torch.Tensor:
    """(V,) long: for every vertex of a (V, 3) mesh the position in ``sample_ids`` (S,) of its
    nearest sample (Euclidean, in this pose; float32, in chunks of ``chunk`` vertices)."""
    _check_points("vertices", vertices, 3)
    pts = vertices.detach().float()
    samples = pts[sample_ids]
    return torch.cat([torch.cdist(pts[i:i + chunk], samples).argmin(dim=1) for i in range(0, pts.shape[0], chunk)])


def sample_weights(vertices: torch.Tensor, faces: torch.Tensor, sample_ids: torch.Tensor,
                   nearest: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The lumped volumes and vertex counts of a closed mesh gathered at a subsample of its
    vertices: every vertex gives both to its nearest sample, so that :func:`centre_of_mass` on
    the samples alone estimates the whole solid's.

    Args:
        vertices: (V, 3) the full mesh (metres). faces: (F, 3). sample_ids: (S,) long.
        nearest: (V,) each vertex's sample (:func:`nearest_sample`), e.g. computed once in
            another pose of the same mesh (any assignment keeps the sums exact); None: in this
            pose.

    Returns:
        (S,) volumes (m^3, summing to the mesh's volume) and (S,) counts (summing to V).
    """
    volumes = lumped_vertex_volumes(vertices, faces)
    if nearest is None:
        nearest = nearest_sample(vertices, sample_ids)
    elif nearest.shape != vertices.shape[:1]:
        raise ValueError(f"nearest must be ({vertices.shape[0]},), got {tuple(nearest.shape)}")
    s = sample_ids.shape[0]
    gathered = torch.zeros(s, dtype=vertices.dtype).index_add_(0, nearest, volumes)
    counts = torch.zeros(s, dtype=vertices.dtype).index_add_(0, nearest, torch.ones_like(volumes))
    return gathered, counts


def centre_of_pressure(points_xz: torch.Tensor, heights: torch.Tensor, band_m: float = 0.01,
                       temperature_m: float = 0.004) -> torch.Tensor:
    """(2,) the soft-contact-weighted mean of support points on the floor plane (IPMAN's
    pressure): weight sigmoid((band - height) / t), so points within ``band_m`` of their surface
    carry the load. It is a convex combination of the points, so it lies inside their hull. The
    gradient flows through the points, not the weights.

    Args:
        points_xz: (P, 2) floor-plane coordinates (world x, z) of the candidate support points.
        heights: (P,) their heights above their supporting surface (metres).
    """
    _check_points("points_xz", points_xz, 2)
    # the weights are constants: a term through them would rather lift a foot off the floor (to
    # move the pressure under the centre of mass) than move the centre of mass over the feet
    w = torch.sigmoid((band_m - heights.detach()) / temperature_m)
    return (w[:, None] * points_xz).sum(dim=0) / w.sum().clamp(min=1e-9)


def balance(com_xz: torch.Tensor, points_xz: torch.Tensor, heights: torch.Tensor, band_m: float = 0.01,
            margin_m: float = 0.02, temperature_m: float = 0.004) -> torch.Tensor:
    """Static balance (m^2): how far the floor projection of the centre of mass (2,) is from
    lying ``margin_m`` inside the support polygon, the convex hull of the points within
    ``band_m`` of their surface: sum over the hull's edges of relu(margin - inside distance)^2.

    Which points are in the band, and which of them are hull corners, is decided on the values
    (no gradient); the corners' positions and the centre of mass carry the gradient, so moving
    the whole body moves the polygon with it. Fewer than three corners (one contact, a line):
    the squared distance to the centre of pressure (:func:`centre_of_pressure`, IPMAN's term).
    (The centre of pressure alone was the first choice: with one sole 2 mm and the other 7 mm
    above the floor it sat 16 cm toward the lower foot, and the term lifted the other.)
    """
    if com_xz.shape != (2,):
        raise ValueError(f"com_xz must be (2,), got {tuple(com_xz.shape)}")
    _check_points("points_xz", points_xz, 2)
    inside = torch.nonzero(heights.detach() <= band_m).squeeze(1)
    corners = _hull_corners(points_xz[inside].detach()) if inside.numel() >= 3 else None
    if corners is None:
        cop = centre_of_pressure(points_xz, heights, band_m, temperature_m)
        return ((com_xz - cop) ** 2).sum()
    p = points_xz[inside[corners]]  # (C, 2) counter-clockwise
    edge = torch.roll(p, -1, dims=0) - p
    rel = com_xz[None] - p
    dist = (edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0]) / edge.norm(dim=1).clamp(min=1e-9)
    return (torch.relu(margin_m - dist) ** 2).sum()


def _hull_corners(points_xz: torch.Tensor):
    """Indices of the 2D convex hull's corners, counter-clockwise, or None when degenerate."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points_xz.double().numpy())
    except (QhullError, ValueError):
        return None
    return torch.as_tensor(hull.vertices, dtype=torch.long)
