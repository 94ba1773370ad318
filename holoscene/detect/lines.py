"""Straight line segments in a photo: gradient-orientation regions fitted by lines (numpy + scipy).

The idea is the line-support region of LSD (Grompone von Gioi et al., 2010): pixels of strong
gradient whose gradient directions agree form a region, and a straight edge is a long thin
region. Here the directions (modulo 180 degrees) are quantised into ``num_bins`` bins, each
bin's pixels are grouped into 8-connected regions, and each region's pixels are fitted by a
line (principal axis of the gradient-weighted pixel cloud). A second quantisation shifted by
half a bin catches the edges that straddle a bin border; of the two regions that share pixels
the larger one is kept. Regions that are short, thick, or whose direction disagrees with their
gradient are dropped.

Coordinates are the continuous pixel coordinates of :mod:`holoscene.detect.crop`: pixel (i, j)
covers [j, j+1) x [i, i+1), so its centre is (j + 0.5, i + 0.5); u to the right, v down.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np
from PIL import Image
from scipy import ndimage

from holoscene.errors import InputError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SegmentConfig:
    """Thresholds of :func:`detect_segments` (pixels of the working image unless stated)."""

    #: the longer side the image is shrunk to first: 640 px keeps a 640 x 480 photo whole and
    #: bounds the time of larger ones (the camera needs directions, not fine detail)
    max_working_side: int = 640
    #: Gaussian blur (px) before the gradient: takes JPEG blocks and sensor noise off the edges
    blur_sigma: float = 1.5
    #: gradient magnitude (grey levels per px, Sobel / 8) below which a pixel is no edge: LSD's
    #: 5.2 for a 2-level quantisation noise at 22.5 degrees, a little higher against JPEG noise
    min_gradient: float = 2.5
    #: orientation bins over 180 degrees: 8 gives LSD's 22.5-degree tolerance
    num_bins: int = 8
    #: shortest segment kept (px): shorter ones give directions too noisy for a vanishing point
    min_length: float = 20.0
    #: largest (thickness / length) of a region: above it the region is a blob, not a line
    max_thickness_ratio: float = 0.12
    #: largest angle (degrees) between the fitted direction and the normal of the mean gradient
    max_direction_error_deg: float = 12.0
    #: at most this many segments (the longest) are returned: bounds the vanishing-point search
    max_segments: int = 600
    #: pieces of one edge are joined when their directions differ by at most this (degrees),
    #: each lies within ``merge_offset`` px of the other's line and the gap is at most
    #: ``merge_gap`` px: an aliased, nearly vertical edge is a staircase of exactly vertical runs
    #: whose own directions are off by the staircase's angle
    merge_angle_deg: float = 3.0
    merge_offset: float = 1.5
    merge_gap: float = 6.0
    #: fitted pieces are shorter than the final segments: the shortest piece kept for merging
    min_piece_length: float = 8.0


@dataclass(frozen=True)
class Segments:
    """Line segments of one image.

    Attributes:
        endpoints: (N, 4) float64 ``u1, v1, u2, v2`` in pixels of the input image.
        strength: (N,) mean gradient magnitude along each segment (grey levels per px).
    """

    endpoints: np.ndarray
    strength: np.ndarray

    @property
    def lengths(self) -> np.ndarray:
        """(N,) lengths in pixels."""
        d = self.endpoints[:, 2:] - self.endpoints[:, :2]
        return np.hypot(d[:, 0], d[:, 1])

    def __len__(self) -> int:
        return len(self.endpoints)


def _colour_gradient(rgb: np.ndarray, blur_sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Di Zenzo's colour gradient: (H, W) magnitude (grey levels per px) and direction (radians
    modulo pi) of the largest change of the RGB vector. Unlike a grey image's gradient it sees an
    edge between two colours of equal brightness (an orange chest of drawers on a blue wall)."""
    gxx = gyy = gxy = 0.0
    for c in range(3):
        chan = rgb[..., c]
        if blur_sigma > 0:
            chan = ndimage.gaussian_filter(chan, blur_sigma)
        gx = ndimage.sobel(chan, axis=1) / 8.0
        gy = ndimage.sobel(chan, axis=0) / 8.0
        gxx, gyy, gxy = gxx + gx * gx, gyy + gy * gy, gxy + gx * gy
    half = 0.5 * (gxx + gyy)
    spread = np.sqrt(0.25 * (gxx - gyy) ** 2 + gxy * gxy)
    magnitude = np.sqrt(np.maximum(half + spread, 0.0))
    direction = np.mod(0.5 * np.arctan2(2.0 * gxy, gxx - gyy), math.pi)
    return magnitude.astype(np.float32), direction.astype(np.float32)


def _shrink(image: np.ndarray, max_side: int) -> tuple[np.ndarray, float]:
    """Shrink an (H, W, 3) float image so that its longer side is at most ``max_side``;
    (image, scale) with ``scale`` = working px per input px (1.0 when nothing was shrunk)."""
    side = max(image.shape[:2])
    if side <= max_side:
        return image, 1.0
    h, w = image.shape[:2]
    size = (max(1, round(w * max_side / side)), max(1, round(h * max_side / side)))
    channels = [np.asarray(Image.fromarray(image[..., c]).resize(size, Image.BILINEAR, reducing_gap=2.0))
                for c in range(3)]
    return np.stack(channels, axis=-1), size[0] / w


def _region_stats(labels: np.ndarray, count: int, xs: np.ndarray, ys: np.ndarray, w: np.ndarray) -> dict:
    """Weighted moments of every labelled region (labels 1..count) of the edge pixels."""
    def acc(values: np.ndarray) -> np.ndarray:
        return np.bincount(labels, weights=values, minlength=count + 1)

    sw = acc(w)
    mx, my = acc(w * xs) / np.maximum(sw, 1e-12), acc(w * ys) / np.maximum(sw, 1e-12)
    dx, dy = xs - mx[labels], ys - my[labels]
    return {"n": np.bincount(labels, minlength=count + 1), "sw": sw, "mx": mx, "my": my,
            "cxx": acc(w * dx * dx) / np.maximum(sw, 1e-12), "cxy": acc(w * dx * dy) / np.maximum(sw, 1e-12),
            "cyy": acc(w * dy * dy) / np.maximum(sw, 1e-12)}


def _label_bins(bins: np.ndarray, edge: np.ndarray, num_bins: int) -> tuple[np.ndarray, int]:
    """8-connected regions of edge pixels sharing a bin: an (H, W) int label image (0 = none)."""
    out = np.zeros(bins.shape, dtype=np.int64)
    total = 0
    eight = np.ones((3, 3), dtype=bool)
    for b in range(num_bins):
        lab, n = ndimage.label(edge & (bins == b), structure=eight)
        if n:
            mask = lab > 0
            out[mask] = lab[mask] + total
            total += n
    return out, total


def _lines_of_regions(labels: np.ndarray, count: int, mag: np.ndarray, direction: np.ndarray,
                      keep: np.ndarray, config: SegmentConfig) -> tuple[np.ndarray, np.ndarray]:
    """Fit a line to every kept region; (M, 4) endpoints (working px) and (M,) strengths."""
    rows, cols = np.nonzero(labels)
    lab = labels[rows, cols]
    xs, ys, w = cols + 0.5, rows + 0.5, mag[rows, cols]
    st = _region_stats(lab, count, xs, ys, w)
    # principal axis of each region's 2x2 covariance
    half_trace = 0.5 * (st["cxx"] + st["cyy"])
    det_term = np.sqrt(np.maximum(0.25 * (st["cxx"] - st["cyy"]) ** 2 + st["cxy"] ** 2, 0.0))
    lam2 = np.maximum(half_trace - det_term, 0.0)  # the smaller eigenvalue: the region's thickness
    theta = 0.5 * np.arctan2(2.0 * st["cxy"], st["cxx"] - st["cyy"])
    ux, uy = np.cos(theta), np.sin(theta)
    t = (xs - st["mx"][lab]) * ux[lab] + (ys - st["my"][lab]) * uy[lab]
    tmin = np.full(count + 1, np.inf)
    tmax = np.full(count + 1, -np.inf)
    np.minimum.at(tmin, lab, t)
    np.maximum.at(tmax, lab, t)
    length = tmax - tmin + 1.0
    # the mean gradient direction (modulo pi: doubled angles, weighted by the magnitude)
    doubled = 2.0 * direction[rows, cols]
    g2x = np.bincount(lab, weights=w * np.cos(doubled), minlength=count + 1)
    g2y = np.bincount(lab, weights=w * np.sin(doubled), minlength=count + 1)
    grad_angle = 0.5 * np.arctan2(g2y, g2x)
    normal_error = np.abs(np.sin(grad_angle - theta))  # gradient should be perpendicular to the line
    direction_ok = normal_error >= math.cos(math.radians(config.max_direction_error_deg))
    thin = 2.0 * np.sqrt(3.0 * lam2) <= config.max_thickness_ratio * length
    good = keep & direction_ok & thin & (length >= config.min_piece_length) & (st["n"] >= 2) & np.isfinite(length)
    good[0] = False
    idx = np.nonzero(good)[0]
    mx, my = st["mx"][idx], st["my"][idx]
    ends = np.stack([mx + tmin[idx] * ux[idx], my + tmin[idx] * uy[idx],
                     mx + tmax[idx] * ux[idx], my + tmax[idx] * uy[idx]], axis=1)
    return ends, st["sw"][idx] / np.maximum(st["n"][idx], 1)


def _mergeable(ends: np.ndarray, config: SegmentConfig) -> np.ndarray:
    """(N, N) bool: pairs of pieces that continue one another (see :class:`SegmentConfig`)."""
    p, q = ends[:, :2], ends[:, 2:]
    d = q - p
    length = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
    u = d / length[:, None]
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    cos_angle = np.abs(u @ u.T)
    # offsets of j's two ends from i's line, and j's extent along i's direction
    off_p = np.abs(((p[None, :, :] - p[:, None, :]) * normal[:, None, :]).sum(-1))
    off_q = np.abs(((q[None, :, :] - p[:, None, :]) * normal[:, None, :]).sum(-1))
    t_p = ((p[None, :, :] - p[:, None, :]) * u[:, None, :]).sum(-1)
    t_q = ((q[None, :, :] - p[:, None, :]) * u[:, None, :]).sum(-1)
    lo, hi = np.minimum(t_p, t_q), np.maximum(t_p, t_q)
    gap = np.maximum(lo - length[:, None], -hi)  # < 0: the two overlap along i's line
    near = (cos_angle >= math.cos(math.radians(config.merge_angle_deg))) & (off_p <= config.merge_offset) \
        & (off_q <= config.merge_offset) & (gap <= config.merge_gap)
    return near & near.T


def _merge(ends: np.ndarray, strength: np.ndarray, config: SegmentConfig) -> tuple[np.ndarray, np.ndarray]:
    """Join the pieces of each edge (connected groups of :func:`_mergeable` pairs) into one
    segment: the line through all their ends (length-weighted), from the first end to the last."""
    if len(ends) < 2:
        return ends, strength
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    count, group = connected_components(csr_matrix(_mergeable(ends, config)), directed=False)
    if count == len(ends):
        return ends, strength
    length = np.hypot(ends[:, 2] - ends[:, 0], ends[:, 3] - ends[:, 1])
    out_e, out_s = np.zeros((count, 4)), np.zeros(count)
    for g in range(count):
        idx = np.nonzero(group == g)[0]
        if len(idx) == 1:
            out_e[g], out_s[g] = ends[idx[0]], strength[idx[0]]
            continue
        pts = ends[idx].reshape(-1, 2)
        w = np.repeat(length[idx], 2)
        centre = (pts * w[:, None]).sum(0) / w.sum()
        cov = ((pts - centre) * w[:, None]).T @ (pts - centre)
        axis = np.linalg.eigh(cov)[1][:, 1]
        t = (pts - centre) @ axis
        out_e[g] = np.concatenate([centre + t.min() * axis, centre + t.max() * axis])
        out_s[g] = float((strength[idx] * length[idx]).sum() / length[idx].sum())
    return out_e, out_s


def _ridge(mag: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose gradient magnitude is a maximum across the edge (Canny's
    non-maximum suppression, the gradient direction rounded to 45 degrees): one-pixel-wide edges,
    so that a textured patch makes chains and not a blob that swallows a line beside it."""
    pad = np.pad(mag, 1, mode="edge")
    h, w = mag.shape
    sector = np.mod(np.round(direction / (math.pi / 4)), 4).astype(np.int64)  # 0: x, 1: diag, 2: y, 3: anti
    keep = np.zeros(mag.shape, dtype=bool)
    for k, (di, dj) in enumerate(((0, 1), (1, 1), (1, 0), (1, -1))):
        ahead = pad[1 + di:1 + di + h, 1 + dj:1 + dj + w]
        behind = pad[1 - di:1 - di + h, 1 - dj:1 - dj + w]
        keep |= (sector == k) & (mag >= ahead) & (mag > behind)
    return keep


def detect_segments(rgb: np.ndarray, config: SegmentConfig = SegmentConfig()) -> Segments:
    """Straight line segments of an image.

    Args:
        rgb: (H, W, 3) uint8 RGB image.
        config: thresholds.

    Returns:
        :class:`Segments`, longest first, endpoints in pixels of ``rgb``.

    Raises:
        InputError: field "image" when ``rgb`` is not an (H, W, 3) uint8 array.
    """
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        shape = getattr(rgb, "shape", None)
        raise InputError("image", f"expected an (H, W, 3) uint8 RGB array, got {type(rgb).__name__} {shape}")
    work, scale = _shrink(rgb.astype(np.float32), config.max_working_side)
    if min(work.shape[:2]) < 3:
        return Segments(np.zeros((0, 4)), np.zeros(0))
    mag, direction = _colour_gradient(work, config.blur_sigma)
    edge = (mag >= config.min_gradient) & _ridge(mag, direction)
    edge[[0, -1], :] = False  # the border's one-sided gradients
    edge[:, [0, -1]] = False
    angle = direction * (config.num_bins / math.pi)  # in [0, num_bins)
    bins_a = np.floor(angle).astype(np.int64) % config.num_bins
    bins_b = np.floor(angle + 0.5).astype(np.int64) % config.num_bins
    lab_a, n_a = _label_bins(bins_a, edge, config.num_bins)
    lab_b, n_b = _label_bins(bins_b, edge, config.num_bins)
    size_a = np.bincount(lab_a.ravel(), minlength=n_a + 1)
    size_b = np.bincount(lab_b.ravel(), minlength=n_b + 1)
    # each pixel votes for the larger of its two regions; a region is kept when most of it won
    prefers_a = (size_a[lab_a] >= size_b[lab_b]) & edge
    win_a = np.bincount(lab_a[prefers_a], minlength=n_a + 1)
    win_b = np.bincount(lab_b[~prefers_a & edge], minlength=n_b + 1)
    ends_a, s_a = _lines_of_regions(lab_a, n_a, mag, direction, 2 * win_a > size_a, config)
    ends_b, s_b = _lines_of_regions(lab_b, n_b, mag, direction, 2 * win_b > size_b, config)
    ends, strength = _merge(np.concatenate([ends_a, ends_b]), np.concatenate([s_a, s_b]), config)
    ends = ends / scale
    lengths = np.hypot(ends[:, 2] - ends[:, 0], ends[:, 3] - ends[:, 1])
    keep_long = lengths >= config.min_length / scale
    ends, strength, lengths = ends[keep_long], strength[keep_long], lengths[keep_long]
    order = np.argsort(-lengths, kind="stable")[: config.max_segments]
    logger.debug("segments: %d (of %d regions)", len(order), n_a + n_b)
    return Segments(ends[order].astype(np.float64), strength[order].astype(np.float64))


def detect_segments_multiscale(rgb: np.ndarray, config: SegmentConfig = SegmentConfig(),
                               coarse_sides: tuple[int, ...] = (320,)) -> Segments:
    """:func:`detect_segments` at ``config.max_working_side`` and again at each coarser working
    side (``min_length`` and ``min_piece_length`` scaled with it), all segments together, longest
    first. A soft edge (a wall's shaded junction with the ceiling, a blurred floor line) spreads
    its gradient over more pixels than the fine pass's threshold allows; halved, it is sharp
    enough. The same edge found at both scales counts twice, as a longer edge counts more.

    Args:
        rgb: (H, W, 3) uint8 RGB image. config: the fine pass's thresholds.
        coarse_sides: longer sides (px) of the coarser passes; those not under three quarters of
            the fine pass's working size (a small image) are skipped.

    Raises:
        InputError: field "image" when ``rgb`` is not an (H, W, 3) uint8 array.
    """
    found = [detect_segments(rgb, config)]
    fine = min(config.max_working_side, max(rgb.shape[:2]))
    for side in coarse_sides:
        if side < 0.75 * fine:
            k = side / fine
            found.append(detect_segments(rgb, replace(config, max_working_side=side, min_length=config.min_length * k,
                                                       min_piece_length=config.min_piece_length * k)))
    both = Segments(np.concatenate([f.endpoints for f in found]), np.concatenate([f.strength for f in found]))
    order = np.argsort(-both.lengths, kind="stable")
    return Segments(both.endpoints[order], both.strength[order])


def drop_inside(segments: Segments, boxes: np.ndarray) -> Segments:
    """The segments whose midpoint lies outside every box: people's limbs are straight but not
    vertical, and they stand in front of the room's edges.

    Args:
        segments: pixels of the image. boxes: (M, 4) ``x1, y1, x2, y2`` pixels (M may be 0).
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if not len(boxes) or not len(segments):
        return segments
    mid = 0.5 * (segments.endpoints[:, :2] + segments.endpoints[:, 2:])
    inside = ((mid[:, None, 0] >= boxes[None, :, 0]) & (mid[:, None, 0] <= boxes[None, :, 2])
              & (mid[:, None, 1] >= boxes[None, :, 1]) & (mid[:, None, 1] <= boxes[None, :, 3])).any(1)
    return Segments(segments.endpoints[~inside], segments.strength[~inside])
