"""Exact distances inside the built-in templates, from their convex parts.

A built-in template is the union of convex parts (boxes and prisms, :mod:`holoscene.scene.templates`);
each part is a set of half-spaces ``n . u <= b`` in the unit-cube frame. Placed by a box (centre,
size, yaw), a point's metric local coordinates ``l = R_y(yaw)^T (p - centre)`` satisfy
``(n / size) . l <= b``, so its signed distance to a part's plane is ``((n / size) . l - b) /
|n / size|`` (metres), and

    d_part(p) = max over the part's planes,    d(p) = min over the parts.

Inside the union (d < 0) ``-d`` is the depth below the surface of the part that holds the point
deepest, exact for a point inside one part and a lower bound where parts overlap; outside, ``d``
is a lower bound of the distance (exact next to a face). That is what a penetration term needs,
with none of the distance grids' error next to parts thinner than a cell (a desk's 4 cm side
panel, a bookshelf's 2.5 cm shelves: :mod:`holoscene.scene.sdf`). Differentiable in the points,
the centre, the size and the yaw.
"""

from __future__ import annotations

import numpy as np
import torch

from holoscene.scene.sdf import world_to_box
from holoscene.scene.templates import Template

#: the offset of the padding planes and parts (metres-ish: far beyond any scene)
_FAR = 1e3


def stack_parts(templates: list[Template]) -> torch.Tensor | None:
    """(O, Q, K, 4) every template's parts' half-spaces, padded (a padding plane never holds the
    maximum, a padding part never the minimum), or None when a template has no parts."""
    if not templates or any(t.parts is None for t in templates):
        return None
    q = max(len(t.parts) for t in templates)
    k = max(len(p) for t in templates for p in t.parts)
    out = np.zeros((len(templates), q, k, 4))
    out[..., 0] = 1.0
    out[..., 3] = -_FAR  # padding parts: every point far outside
    for i, t in enumerate(templates):
        for j, planes in enumerate(t.parts):
            out[i, j, :, 3] = _FAR  # padding planes of a real part: never the maximum
            out[i, j, :len(planes)] = planes
    return torch.tensor(out, dtype=torch.float32)


def distance_to_parts(points: torch.Tensor, parts: torch.Tensor, centre: torch.Tensor, size: torch.Tensor,
                      yaw: torch.Tensor) -> torch.Tensor:
    """Signed distance (metres, negative inside) of points to each placed template's parts.

    Args:
        points: (P, 3) world points shared by all objects, or (O, P, 3) one set per object.
        parts: (O, Q, K, 4) from :func:`stack_parts`.
        centre: (O, 3) box centres (world, metres); size: (O, 3) full extents, > 0; yaw: (O,).

    Returns:
        (O, P) distances (see the module docstring for where they are exact).
    """
    if parts.dim() != 4 or parts.shape[-1] != 4 or parts.shape[0] != centre.shape[0]:
        raise ValueError(f"parts must be (O, Q, K, 4) with O = {centre.shape[0]}, got {tuple(parts.shape)}")
    local = world_to_box(points, centre, yaw)  # (O, P, 3)
    normal = parts[..., :3] / size[:, None, None, :]  # (O, Q, K, 3)
    length = normal.norm(dim=-1)  # (O, Q, K)
    plane = torch.einsum("oqkj,opj->opqk", normal, local) - parts[..., 3][:, None]
    return (plane / length[:, None]).amax(dim=-1).amin(dim=-1)
