"""Camera pitch and roll (and the focal length) from an image's line segments.

Vertical edges of walls, doors and furniture meet in the image at the vertical vanishing point
V; the direction ``K^-1 V`` is world up in the camera frame, which gives pitch and roll
(:func:`holoscene.camera.pitch_roll_from_up`). Horizontal edges of a room (floor boards,
skirting, window frames, table tops) run along two orthogonal directions; with V fixed, only
the right focal length makes them perpendicular to up, which is how the focal length is found
when the caller does not give it.

Steps of :func:`camera_from_segments`:

1. Vertical vanishing point, found in the image (it does not depend on the focal length):
   hypotheses from pairs of the longest near-vertical segments and from single segments (a
   level camera), each scored by the length of the segments that point at it within
   ``inlier_deg`` (a truncated quadratic vote); the best is refined by weighted least squares
   on its inliers (the point nearest, algebraically, to all their lines).
2. Focal length (only when not given): horizontal vanishing points among the other segments,
   found the same way; the direction of one is perpendicular to up, which fixes the focal
   length (a level camera's vertical point is at infinity: its pitch does not depend on it).
3. Pitch and roll from ``K^-1 V``, their spread from the least-squares fit's covariance, a floor
   for what the fit does not see, and the focal length's own spread.

Returns None when the lines are weak (too few inliers, too little inlier length, or a spread
above ``max_sigma_deg``): the caller then keeps the camera the scene gives.

Frames and units: pixels (u right, v down) for the image; the OpenCV camera frame and the
pitch/roll conventions of :mod:`holoscene.camera`; angles in radians unless a name ends in
``_deg``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from holoscene.camera import Intrinsics, pitch_roll_from_up
from holoscene.detect.lines import SegmentConfig, Segments, detect_segments, drop_inside

logger = logging.getLogger(__name__)

DEFAULT_SEGMENTS = SegmentConfig()


@dataclass(frozen=True)
class VanishingConfig:
    """Thresholds of :func:`camera_from_segments` (degrees where the name says so)."""

    #: a segment within this angle of the image's vertical may be vertical in the world: covers
    #: |roll| up to about 25 degrees plus the convergence of verticals at 30 degrees of pitch
    vertical_window_deg: float = 40.0
    #: the vertical vanishing point lies within this angle of the image's vertical axis through
    #: the principal point (|roll| at most this): photos are held roughly upright
    max_roll_deg: float = 30.0
    #: a segment points at a vanishing point when its direction is within this angle of the line
    #: from its midpoint to the point: the direction noise of a 20-60 px segment on a JPEG
    inlier_deg: float = 2.0
    #: the longest near-vertical segments paired into hypotheses (K (K-1) / 2 pairs)
    pair_candidates: int = 40
    #: fewest inlier segments of the vertical point: two lines always meet, three may be chance
    min_inliers: int = 4
    #: least total inlier length, as a fraction of the image height
    min_inlier_length: float = 0.6
    #: least share of the near-vertical segments' length that points at the vertical point: a
    #: room's verticals agree (0.5-0.98 on the rendered scenes), clutter and curves spread over
    #: the window (0.17-0.21 for a drawing of circles)
    min_inlier_share: float = 0.35
    #: refinement rounds (inliers re-selected around the refined point)
    refine_rounds: int = 3
    #: largest accepted spread of pitch or roll (degrees): beyond it the scene's camera is better
    max_sigma_deg: float = 6.0
    #: spread added to the fit's own (degrees): lens distortion, lines that are not quite
    #: vertical in the world and the inlier choice, none of which the least-squares fit sees
    sigma_floor_deg: float = 0.5
    #: the fit's covariance scaled by this: neighbouring segments of one edge are not independent
    sigma_scale: float = 2.0
    #: spread of log(focal) when the focal length is the default guess (not given, not found)
    default_log_focal_sigma: float = 0.35
    #: searched focal lengths as a multiple of the image width: horizontal fields of view of
    #: about 37 to 103 degrees (phones, webcams and compacts; a long telephoto is rare indoors)
    focal_range: tuple[float, float] = (0.4, 1.5)
    #: horizontal vanishing points tried, best first, for one whose focal length is in range
    horizontal_points: int = 3
    #: fewest inlier segments of a horizontal vanishing point
    min_horizontal_inliers: int = 3
    #: spread of log(focal) when it was found: its scatter on the rendered tuning scenes
    found_log_focal_sigma: float = 0.12


@dataclass(frozen=True)
class LinesCamera:
    """The camera seen from the lines.

    Attributes:
        pitch, roll: radians (conventions of :mod:`holoscene.camera`).
        pitch_sigma, roll_sigma: their spreads (radians, one standard deviation).
        focal_px: the focal length used (pixels): found from the lines when ``focal_found``,
            else the intrinsics'.
        focal_found: whether the focal length came from the lines.
        vanishing_point: (3,) homogeneous pixel coordinates of the vertical vanishing point
            (u, v, w): the point (u / w, v / w), at infinity when w = 0.
        inliers: number of segments pointing at it; inlier_length: their total length (px).
    """

    pitch: float
    roll: float
    pitch_sigma: float
    roll_sigma: float
    focal_px: float
    focal_found: bool
    vanishing_point: np.ndarray
    inliers: int
    inlier_length: float


@dataclass(frozen=True)
class _Lines:
    """Segments in centred pixels (principal point at 0): midpoints (N, 2), unit directions
    (N, 2), lengths (N,), homogeneous lines (N, 3) with unit normal part (a x + b y + c w = 0,
    w = 1 for a finite point)."""

    mid: np.ndarray
    direction: np.ndarray
    length: np.ndarray
    line: np.ndarray


def _as_lines(segments: Segments, intr: Intrinsics) -> _Lines:
    e = segments.endpoints - np.array([intr.cx, intr.cy, intr.cx, intr.cy])
    p, q = e[:, :2], e[:, 2:]
    d = q - p
    length = np.hypot(d[:, 0], d[:, 1])
    direction = d / np.maximum(length, 1e-12)[:, None]
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=1)
    mid = 0.5 * (p + q)
    line = np.concatenate([normal, -(normal * mid).sum(1, keepdims=True)], axis=1)
    return _Lines(mid, direction, length, line)


def _angles_to(points: np.ndarray, lines: _Lines) -> np.ndarray:
    """(H, N) angle (radians, 0..pi/2) between each segment and the line from its midpoint to each
    of H homogeneous points (H, 3) (x, y, w): w = 0 is a direction."""
    # direction from the midpoint toward the point: (x - m w, y - m w), valid for w = 0 too
    tx = points[:, None, 0] - lines.mid[None, :, 0] * points[:, None, 2]
    ty = points[:, None, 1] - lines.mid[None, :, 1] * points[:, None, 2]
    cross = np.abs(tx * lines.direction[None, :, 1] - ty * lines.direction[None, :, 0])
    dot = np.abs(tx * lines.direction[None, :, 0] + ty * lines.direction[None, :, 1])
    return np.arctan2(cross, dot)


def _votes(points: np.ndarray, lines: _Lines, usable: np.ndarray, inlier: float) -> np.ndarray:
    """(H,) truncated-quadratic vote of the usable segments' lengths for each point."""
    a = _angles_to(points, lines)
    return (np.clip(1.0 - (a / inlier) ** 2, 0.0, None) * (lines.length * usable)[None, :]).sum(1)


def _hypotheses(lines: _Lines, candidates: np.ndarray, count: int, scale: float) -> np.ndarray:
    """(H, 3) unit homogeneous points (w scaled by ``scale`` px): intersections of pairs of the
    ``count`` longest candidates, and each candidate's own direction (a point at infinity)."""
    idx = candidates[np.argsort(-lines.length[candidates], kind="stable")[:count]]
    ln = lines.line[idx] * np.array([1.0, 1.0, 1.0 / scale])  # lines in (x, y, w / scale) coordinates
    i, j = np.triu_indices(len(idx), k=1)
    pairs = np.cross(ln[i], ln[j])
    singles = np.concatenate([lines.direction[idx], np.zeros((len(idx), 1))], axis=1)
    pts = np.concatenate([pairs, singles])
    norm = np.linalg.norm(pts, axis=1, keepdims=True)
    pts = pts[norm[:, 0] > 1e-9] / norm[norm[:, 0] > 1e-9]  # the same line twice meets nowhere
    return pts * np.array([1.0, 1.0, 1.0 / scale])  # back to (x, y, w) with w in px units


def _upright(points: np.ndarray, max_roll_deg: float) -> np.ndarray:
    """(H,) whether each homogeneous point (H, 3) (centred px) lies within ``max_roll_deg`` of the
    image's vertical axis (above or below the principal point; a direction: nearly vertical)."""
    return np.abs(points[:, 0]) <= math.tan(math.radians(max_roll_deg)) * np.abs(points[:, 1])


def _refine(point: np.ndarray, lines: _Lines, usable: np.ndarray, config: VanishingConfig,
            scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least-squares point of the inlier lines; (point (3,), inlier mask (N,))."""
    inlier = math.radians(config.inlier_deg)
    mask = usable & (_angles_to(point[None], lines)[0] < inlier)
    for _ in range(config.refine_rounds):
        if mask.sum() < 2:
            break
        ln = lines.line[mask] * np.array([1.0, 1.0, 1.0 / scale])  # conditioned: w in units of ``scale``
        m = (ln * lines.length[mask, None]).T @ ln
        _, vecs = np.linalg.eigh(m)
        cand = vecs[:, 0] * np.array([1.0, 1.0, 1.0 / scale])
        new_mask = usable & (_angles_to(cand[None], lines)[0] < inlier)
        if new_mask.sum() < 2:
            break
        point, mask = cand, new_mask
    return point, mask


def _up_from_point(point: np.ndarray, focal: float) -> np.ndarray:
    """World up in the camera frame from the vertical vanishing point (x, y, w) (centred px): the
    direction (x, y, f w) / f, signed so that up points to the image's top (camera -y)."""
    d = np.array([point[0], point[1], focal * point[2]], dtype=np.float64)
    d /= np.linalg.norm(d)
    return -d if d[1] > 0 else d


def _plane_normals(lines: _Lines, focal: float) -> np.ndarray:
    """(N, 3) unit normals of the planes through the camera centre and each segment (camera frame)."""
    n = lines.line * np.array([1.0, 1.0, 1.0 / focal])  # K^T l with K = diag(f, f, 1) (centred)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _find_focal(point: np.ndarray, lines: _Lines, others: np.ndarray, width: int, scale: float,
                config: VanishingConfig) -> float | None:
    """The focal length (px) from horizontal vanishing points H among the other segments: the
    direction of H is perpendicular to up, so f^2 = -(H_x V_x + H_y V_y) / (H_w V_w) (centred
    pixels). The points are taken greedily, best vote first; the strongest one whose focal
    length lies in ``focal_range`` wins. None when there is none or the camera is level (V_w = 0:
    the focal length does not move the pitch then, and cannot be read from V)."""
    lo, hi = config.focal_range[0] * width, config.focal_range[1] * width
    vx, vy, vw = point
    if abs(vw) * hi < 1e-3 * math.hypot(vx, vy):  # vertical point at infinity
        return None
    usable = others.copy()
    inlier = math.radians(config.inlier_deg)
    for _ in range(config.horizontal_points):
        if usable.sum() < config.min_horizontal_inliers:
            return None
        hyps = _hypotheses(lines, np.nonzero(usable)[0], config.pair_candidates, scale)
        if not len(hyps):
            return None
        votes = _votes(hyps, lines, usable, inlier)
        h, mask = _refine(hyps[int(np.argmax(votes))], lines, usable, config, scale)
        if mask.sum() < config.min_horizontal_inliers:
            return None
        usable &= ~mask
        denom = h[2] * vw
        f_sq = -(h[0] * vx + h[1] * vy) / denom if abs(denom) > 1e-300 else -1.0
        if f_sq > 0 and lo <= math.sqrt(f_sq) <= hi:
            return math.sqrt(f_sq)
    return None


def _subset(lines: _Lines, mask: np.ndarray) -> _Lines:
    return _Lines(lines.mid[mask], lines.direction[mask], lines.length[mask], lines.line[mask])


def _pitch_roll_cov(point: np.ndarray, lines: _Lines, mask: np.ndarray, focal: float) -> np.ndarray:
    """(2, 2) covariance of (pitch, roll) from the least-squares fit of up to the inlier planes."""
    up = _up_from_point(point, focal)
    n = _plane_normals(_subset(lines, mask), focal)
    w = lines.length[mask]
    r = n @ up
    dof = max(len(w) - 2, 1)
    sigma0_sq = float((w * r * r).sum() / dof)
    basis = np.linalg.svd(up[None])[2][1:]  # (2, 3) tangent directions at up
    info = basis @ ((n * w[:, None]).T @ n) @ basis.T
    cov_t = sigma0_sq * np.linalg.pinv(info)
    eps = 1e-6
    base = np.array(pitch_roll_from_up(up))
    jac = np.stack([(np.array(pitch_roll_from_up(up + eps * b)) - base) / eps for b in basis], axis=1)
    return jac @ cov_t @ jac.T


def _vertical_point(lines: _Lines, height: int, scale: float,
                    config: VanishingConfig) -> tuple[np.ndarray, np.ndarray] | None:
    """The vertical vanishing point (3,) (centred px, homogeneous) and its inliers (N,) bool, or
    None when the verticals are weak (:class:`VanishingConfig`'s min_* thresholds)."""
    window = math.radians(config.vertical_window_deg)
    vertical = np.abs(lines.direction[:, 0]) <= math.sin(window)  # angle to the image's v axis
    if vertical.sum() < config.min_inliers:
        return None
    hyps = _hypotheses(lines, np.nonzero(vertical)[0], config.pair_candidates, scale)
    hyps = hyps[_upright(hyps, config.max_roll_deg)]
    if not len(hyps):
        return None
    votes = _votes(hyps, lines, vertical, math.radians(config.inlier_deg))
    point, mask = _refine(hyps[int(np.argmax(votes))], lines, vertical, config, scale)
    inlier_length = float(lines.length[mask].sum())
    share = inlier_length / max(float(lines.length[vertical].sum()), 1e-9)
    if (mask.sum() < config.min_inliers or inlier_length < config.min_inlier_length * height
            or share < config.min_inlier_share or not _upright(point[None], config.max_roll_deg)[0]):
        logger.debug("lines: weak vertical point (%d inliers, %.0f px, %.2f of the near-vertical length)",
                     mask.sum(), inlier_length, share)
        return None
    return point, mask


def camera_from_segments(segments: Segments, intr: Intrinsics, focal_given: bool,
                         config: VanishingConfig = VanishingConfig()) -> LinesCamera | None:
    """Pitch and roll (radians) with their spreads from line segments, or None when the lines are weak.

    Args:
        segments: the image's segments (pixels of the image ``intr`` describes).
        intr: intrinsics (square pixels: ``fx`` is the focal length); the principal point is
            used as given, the focal length too when ``focal_given`` (else it is searched and
            ``intr.fx`` is only the fallback).
        focal_given: whether ``intr``'s focal length is known (the caller's camera).
        config: thresholds.
    """
    if len(segments) < config.min_inliers:
        return None
    lines = _as_lines(segments, intr)
    scale = float(math.hypot(intr.width, intr.height))
    found_point = _vertical_point(lines, intr.height, scale, config)
    if found_point is None:
        return None
    point, mask = found_point
    focal, log_focal_sigma, found = float(intr.fx), 0.0 if focal_given else config.default_log_focal_sigma, False
    if not focal_given:
        f = _find_focal(point, lines, ~mask, intr.width, scale, config)
        if f is not None:
            focal, log_focal_sigma, found = f, config.found_log_focal_sigma, True
    pitch, roll = pitch_roll_from_up(_up_from_point(point, focal))
    cov = config.sigma_scale ** 2 * _pitch_roll_cov(point, lines, mask, focal)
    if log_focal_sigma > 0:  # the focal length's spread moves the pitch (tan(pitch) ~ f)
        k = math.exp(log_focal_sigma)
        lo, hi = (pitch_roll_from_up(_up_from_point(point, focal * s))[0] for s in (1 / k, k))
        cov[0, 0] += (0.5 * (hi - lo)) ** 2
    floor = math.radians(config.sigma_floor_deg) ** 2
    p_sigma, r_sigma = math.sqrt(cov[0, 0] + floor), math.sqrt(cov[1, 1] + floor)
    if max(p_sigma, r_sigma) > math.radians(config.max_sigma_deg):
        logger.debug("lines: spread %.1f / %.1f deg too wide", math.degrees(p_sigma), math.degrees(r_sigma))
        return None
    vp = np.array([point[0] + intr.cx * point[2], point[1] + intr.cy * point[2], point[2]])
    return LinesCamera(pitch, roll, p_sigma, r_sigma, focal, found, vp, int(mask.sum()), float(lines.length[mask].sum()))


def camera_from_image(rgb: np.ndarray, intr: Intrinsics | None = None, exclude: np.ndarray | None = None,
                      segments: SegmentConfig = DEFAULT_SEGMENTS,
                      config: VanishingConfig = VanishingConfig()) -> LinesCamera | None:
    """Pitch and roll from a photo's lines (:func:`detect_segments` then :func:`camera_from_segments`).

    Args:
        rgb: (H, W, 3) uint8 RGB image.
        intr: the caller's intrinsics (their focal length is then used as known); None: the
            default intrinsics of the image's size, and the focal length is searched.
        exclude: (M, 4) pixel boxes ``x1, y1, x2, y2`` whose segments are ignored (people).
        segments, config: thresholds.

    Returns:
        :class:`LinesCamera`, or None when the lines are weak.

    Raises:
        InputError: field "image" for an array that is not (H, W, 3) uint8.
    """
    found = detect_segments(rgb, segments)
    if exclude is not None:
        found = drop_inside(found, exclude)
    h, w = rgb.shape[:2]
    given = intr is not None
    return camera_from_segments(found, intr if given else Intrinsics.default_for_image(w, h), given, config)


def detections_entries(cam: LinesCamera, width: int, height: int) -> dict:
    """The detections-format fields of a camera seen from the lines: ``camera_tilt`` (pitch, roll,
    sigma = the pitch's spread, roll_sigma, source "lines") and, when the focal length was found,
    ``camera`` (fx = fy, principal point at the image centre, source "lines")."""
    out: dict = {"camera_tilt": {"pitch": round(cam.pitch, 6), "roll": round(cam.roll, 6),
                                 "sigma": round(max(cam.pitch_sigma, 1e-4), 6),
                                 "roll_sigma": round(max(cam.roll_sigma, 1e-4), 6), "source": "lines"}}
    if cam.focal_found:
        f = round(cam.focal_px, 3)
        out["camera"] = {"fx": f, "fy": f, "cx": width / 2.0, "cy": height / 2.0, "source": "lines"}
    return out
