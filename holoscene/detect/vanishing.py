"""Camera pitch and roll (and the focal length) from an image's line segments.

Vertical edges of walls, doors and furniture meet in the image at the vertical vanishing point
V; the direction ``K^-1 V`` is world up in the camera frame, which gives pitch and roll
(:func:`holoscene.camera.pitch_roll_from_up`). Horizontal edges of a room (floor boards,
skirting, window frames, table tops) run along two orthogonal directions; with V fixed, only
the right focal length makes them perpendicular to up, which is how the focal length is found
when the caller does not give it.

Steps of :func:`camera_from_segments`:

1. Vanishing points, found in the image (they do not depend on the focal length): hypotheses
   from pairs of the longest segments and from single segments (a point at infinity), each
   scored by the length of the segments that point at it within ``inlier_deg`` (a truncated
   quadratic vote); the best is refined by weighted least squares on its inliers (the point
   nearest, algebraically, to all their lines). The strongest near-vertical point is sought
   this way, and ``manhattan_points`` points greedily among all segments.
2. Hypotheses of up: the vertical point; each of the points taken as the vertical one; each
   pair of strong points whose directions are perpendicular taken as the floor plan's two
   directions (up = their cross product: the horizon is the line through them). Without a given
   focal length, each hypothesis brings its own: from a horizontal point perpendicular to the
   vertical one, or the one that makes the pair perpendicular.
3. Each hypothesis is scored by the segments a Manhattan room would explain with it: the
   near-vertical segments pointing at up's vanishing point, and the vanishing points whose
   directions are perpendicular to up (``horizontal_tol_deg``). Verticals must confirm it
   (``min_inliers``, ``min_inlier_share``). The best explains the most length. A slanted family
   (a rail, a leaning shelf) longer than the room's verticals wins step 1 but not this: the
   room's verticals and floor-plan families together explain more.
4. Up by least squares on the chosen segments' interpretation planes (:func:`_fit_up`; the
   focal length stays the hypothesis's); pitch and roll from it, their spread from the fit's
   sandwich covariance scaled by ``sigma_scale``, a floor for what the fit does not see, and the
   focal length's own spread (found or the default).

Returns None when the lines are weak (no hypothesis confirmed by enough verticals, too little
inlier length, or a spread above ``max_sigma_deg``): the caller then keeps the camera the
scene gives.

Frames and units: pixels (u right, v down) for the image; the OpenCV camera frame and the
pitch/roll conventions of :mod:`holoscene.camera`; angles in radians unless a name ends in
``_deg``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from holoscene.camera import Intrinsics, pitch_roll_from_up
from holoscene.detect.lines import SegmentConfig, Segments, detect_segments_multiscale, drop_inside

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
    #: largest accepted spread of pitch or roll (degrees): the scene initialiser's default pitch
    #: prior (0.15 rad), beyond which the lines say less than the prior they replace. (6 degrees
    #: while the spread was the plain least-squares one, which came out about 0.55 of the true
    #: scatter; with the sandwich spread 6 gave up on one more of the 24 tuning scenes)
    max_sigma_deg: float = 8.6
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
    #: a found focal length more than this (log) from the default guess (the intrinsics' when
    #: not given: 0.6 x the diagonal, a phone's main camera) is not reported as the camera's,
    #: which keeps the default; up keeps the fit with it. On the rendered tuning scenes 4 of 21
    #: found ones lay beyond 1.5 x (0.4) of the default and in all 4 the default was nearer the
    #: truth (found 0.56-1.94 x the true focal length, default 0.93-1.22 x). Fitting up again
    #: with the default, on the verticals alone, lost one of them within 5 degrees (83 -> 79 %)
    #: and was not kept. None: a found focal length is always reported
    max_focal_log_ratio: float | None = 0.4
    #: a horizontal vanishing point belongs to the room's floor plan when its direction is within
    #: this angle of perpendicular to up; its segments then join the final fit of up
    horizontal_tol_deg: float = 2.0
    #: up chosen among hypotheses from every vanishing point (as the vertical one, or two as
    #: horizontal ones) by the segments each explains (a Manhattan room: verticals and the floor
    #: plan's horizontal families); False: the strongest vertical point alone. On the 24 rendered
    #: tuning scenes (with the coarse segment pass) pitch and roll within 5 degrees: 79 -> 88 %
    #: with the true focal length, 75 -> 83 % without
    manhattan: bool = True
    #: vanishing points sought for the hypotheses
    manhattan_points: int = 6
    #: accept an up that no verticals confirm, from horizontal families alone (the horizon). Off:
    #: on the 24 rendered tuning scenes it answered one more (8 degrees of roll off) and on the
    #: real photos of the homography test it answered 8 more pairs, 1 within 1.5 degrees (photos
    #: that are not rooms: chance pairs of perpendicular directions)
    horizon_only: bool = False
    #: without ``manhattan``: the horizontal families perpendicular to the vertical point join its fit
    joint_fit: bool = True
    #: the horizon's two vanishing points: each with this much inlier length (a fraction of the
    #: image height) ...
    min_horizon_length: float = 0.5
    #: ... and their directions within this of perpendicular (degrees): a room's two floor-plan
    #: directions; any two lines meet somewhere on some horizon, so this is what tests the pair
    horizon_orthogonal_tol_deg: float = 5.0
    #: the horizon's up: pitch within these bounds (degrees; indoor photos look at most this far
    #: down or up)
    pitch_range_deg: tuple[float, float] = (-45.0, 60.0)


@dataclass(frozen=True)
class LinesCamera:
    """The camera seen from the lines.

    Attributes:
        pitch, roll: radians (conventions of :mod:`holoscene.camera`).
        pitch_sigma, roll_sigma: their spreads (radians, one standard deviation).
        focal_px: the focal length the fit of up used (pixels): found from the lines when
            ``focal_found`` or when one was found beyond ``max_focal_log_ratio`` of the
            default, else the intrinsics'.
        focal_found: whether the focal length came from the lines and is reported as the
            camera's (:func:`detections_entries`).
        vanishing_point: (3,) homogeneous pixel coordinates of the vertical vanishing point
            (u, v, w): the point (u / w, v / w), at infinity when w = 0.
        inliers: number of segments in the fit (pointing at it or at a horizontal vanishing
            point of the floor plan); inlier_length: their total length (px).
        horizontal_families: horizontal vanishing points whose segments joined the fit.
        from_horizon: up came from two horizontal vanishing points without verticals to
            confirm it (only with ``VanishingConfig.horizon_only``).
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
    horizontal_families: int = 0
    from_horizon: bool = False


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


def _near_vertical(lines: _Lines, config: VanishingConfig) -> np.ndarray:
    """(N,) the segments within ``vertical_window_deg`` of the image's v axis."""
    return np.abs(lines.direction[:, 0]) <= math.sin(math.radians(config.vertical_window_deg))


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


def _points(lines: _Lines, usable: np.ndarray, count: int, min_inliers: int, config: VanishingConfig,
            scale: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to ``count`` vanishing points (3,) (centred px, homogeneous) among the usable segments,
    each with its inlier mask (N,), taken greedily: best vote first, its inliers out before the
    next is sought. Stops at the first with fewer than ``min_inliers`` inliers."""
    usable = usable.copy()
    inlier = math.radians(config.inlier_deg)
    found = []
    for _ in range(count):
        if usable.sum() < min_inliers:
            break
        hyps = _hypotheses(lines, np.nonzero(usable)[0], config.pair_candidates, scale)
        if not len(hyps):
            break
        point, mask = _refine(hyps[int(np.argmax(_votes(hyps, lines, usable, inlier)))], lines, usable, config, scale)
        if mask.sum() < min_inliers:
            break
        found.append((point, mask))
        usable &= ~mask
    return found


def _focal_range(width: int, config: VanishingConfig) -> tuple[float, float]:
    return config.focal_range[0] * width, config.focal_range[1] * width


def _perpendicular_focal(p: np.ndarray, q: np.ndarray, lo: float, hi: float) -> float | None:
    """The focal length (px) that makes the directions of the vanishing points p and q (3,)
    (centred px, homogeneous, both finite) perpendicular, f^2 = -(p_x q_x + p_y q_y) / (p_w q_w),
    when it lies in [lo, hi]; else None."""
    denom = p[2] * q[2]
    f_sq = -(p[0] * q[0] + p[1] * q[1]) / denom if abs(denom) > 1e-300 else -1.0
    return math.sqrt(f_sq) if f_sq > 0 and lo <= math.sqrt(f_sq) <= hi else None


def _find_focal(point: np.ndarray, horizontals: list[tuple[np.ndarray, np.ndarray]], width: int,
                config: VanishingConfig) -> float | None:
    """The focal length (px) from horizontal vanishing points H (:func:`_points` among the other
    segments): the direction of H is perpendicular to up, so f^2 = -(H_x V_x + H_y V_y) / (H_w V_w)
    (centred pixels). The strongest H whose focal length lies in ``focal_range`` wins. None when
    there is none or the camera is level (V_w = 0: the focal length does not move the pitch then,
    and cannot be read from V)."""
    lo, hi = _focal_range(width, config)
    vx, vy, vw = point
    if abs(vw) * hi < 1e-3 * math.hypot(vx, vy):  # vertical point at infinity
        return None
    for h, _ in horizontals:
        f = _perpendicular_focal(h, point, lo, hi)
        if f is not None:
            return f
    return None


def _direction(point: np.ndarray, focal: float) -> np.ndarray:
    """(3,) unit camera-frame direction ``K^-1 point`` of a vanishing point (x, y, w) (centred px)."""
    d = np.array([point[0], point[1], focal * point[2]], dtype=np.float64)
    return d / np.linalg.norm(d)


def _upright_up(up: np.ndarray, config: VanishingConfig) -> bool:
    """Whether up (3,) is an upright camera's: pitch in ``pitch_range_deg``, |roll| at most
    ``max_roll_deg``."""
    pitch, roll = (math.degrees(v) for v in pitch_roll_from_up(up))
    return config.pitch_range_deg[0] <= pitch <= config.pitch_range_deg[1] and abs(roll) <= config.max_roll_deg


def _signed_up(d: np.ndarray) -> np.ndarray:
    d = d / np.linalg.norm(d)
    return -d if d[1] > 0 else d  # up points to the image's top (camera -y)


def _candidates(points: list[tuple[np.ndarray, np.ndarray]], lines: _Lines, focal: float, focal_given: bool,
                width: int, height: int, config: VanishingConfig) -> list[tuple[np.ndarray, float, bool, int | None]]:
    """Hypotheses of up, each (up (3,), focal px, whether the focal length was found, and for a
    pair the horizontal families its support needs without verticals: 2, or 3 when the focal
    length came from making the pair perpendicular; None for a vertical point), from the
    vanishing points (:func:`_points` over every segment): each point taken as the vertical one
    (the focal length, when not given, from the others: :func:`_find_focal`), and each pair of
    points with ``min_horizon_length`` of inliers each and perpendicular directions (within
    ``horizon_orthogonal_tol_deg``) taken as the room's two horizontal ones (up = d1 x d2: the
    horizon is the line through them; without a given focal length, the one that makes them
    perpendicular (:func:`_perpendicular_focal`), when that lies in ``focal_range``; a pair
    with a point at infinity keeps the default focal length). Only upright cameras
    (:func:`_upright_up`) are kept."""
    lo, hi = _focal_range(width, config)
    scale = math.hypot(width, height)
    out = []
    for k, (v, _) in enumerate(points):
        f, found = focal, False
        if not focal_given:
            got = _find_focal(v, [q for i, q in enumerate(points) if i != k], width, config)
            f, found = (got, True) if got is not None else (focal, False)
        out.append((_up_from_point(v, f), f, found, None))
    strong = [h for h, m in points if lines.length[m].sum() >= config.min_horizon_length * height]
    for i in range(len(strong)):
        for j in range(i + 1, len(strong)):
            h1, h2 = strong[i], strong[j]
            f, found = focal, False
            # a point past 100 image diagonals is at infinity: the pair then keeps the focal length
            if not focal_given and min(abs(h[2]) * 100.0 * scale - math.hypot(h[0], h[1]) for h in (h1, h2)) > 0:
                got = _perpendicular_focal(h1, h2, lo, hi)
                if got is None:
                    continue  # no focal length in range makes them perpendicular
                f, found = got, True
            d1, d2 = _direction(h1, f), _direction(h2, f)
            if abs(float(d1 @ d2)) <= math.sin(math.radians(config.horizon_orthogonal_tol_deg)):
                out.append((_signed_up(np.cross(d1, d2)), f, found, 3 if found else 2))
    return [c for c in out if _upright_up(c[0], config)]


def _support(up: np.ndarray, focal: float, lines: _Lines, points: list[tuple[np.ndarray, np.ndarray]],
             config: VanishingConfig) -> tuple[float, np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """How well up explains the segments: (inlier length px, the vertical inliers (N,) mask, the
    horizontal families (direction (3,), inlier mask (N,))). Vertical inliers: near-vertical
    segments pointing at up's vanishing point within ``inlier_deg``; horizontal families: the
    vanishing points whose directions lie within ``horizontal_tol_deg`` of perpendicular to up,
    their segments not already vertical inliers."""
    vp = np.array([focal * up[0], focal * up[1], up[2]])
    vertical = _near_vertical(lines, config) & (_angles_to(vp[None], lines)[0] < math.radians(config.inlier_deg))
    tol = math.sin(math.radians(config.horizontal_tol_deg))
    families = []
    for h, m in points:
        d = _direction(h, focal)
        if abs(float(d @ up)) < tol and (m & ~vertical).sum() >= config.min_horizontal_inliers:
            families.append((d, m & ~vertical))
    used = vertical.copy()
    for _, m in families:
        used |= m
    return float(lines.length[used].sum()), vertical, families


def _fit_up(up0: np.ndarray, lines: _Lines, vertical: np.ndarray, families: list[tuple[np.ndarray, np.ndarray]],
            focal: float) -> tuple[np.ndarray, np.ndarray]:
    """Up fitted to the vertical segments and the horizontal families: least squares on the
    interpretation planes (a segment of direction d lies in the plane through the camera centre
    whose normal n has n . d = 0); residuals sqrt(length) n . d, with d = up for the vertical
    inliers and, for each family's, a direction perpendicular to up (one angle per family).

    The focal length stays fixed: fitted too (verticals and a family perpendicular to up fix
    it), it came out 26-48 % off on 4 of the 14 rendered tuning scenes where it was found, their
    pitch 3.4-5.6 degrees off at a reported spread of 0.6-1.2.

    Args:
        up0: (3,) the start. vertical: (N,) mask of the vertical inliers. families: (direction (3,)
            of the family's vanishing point, inlier mask (N,)) per horizontal family.
        focal: the focal length (px).

    Returns:
        up (3,) and the (2, 2) covariance of (pitch, roll) (radians) from the residuals.
    """
    n = _plane_normals(lines, focal)
    w = np.sqrt(lines.length)
    tangent = np.linalg.svd(up0[None])[2][1:]  # (2, 3), perpendicular to up0

    def frame(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        up = up0 + x[0] * tangent[0] + x[1] * tangent[1]
        up = up / np.linalg.norm(up)
        a = tangent[0] - (tangent[0] @ up) * up
        a = a / np.linalg.norm(a)
        return up, a, np.cross(up, a)

    _, a0, b0 = frame(np.zeros(2))
    x0 = np.concatenate([np.zeros(2), [math.atan2(float(d @ b0), float(d @ a0)) for d, _ in families]])

    def residuals(x: np.ndarray) -> np.ndarray:
        up, a, b = frame(x)
        parts = [w[vertical] * (n[vertical] @ up)]
        for i, (_, m) in enumerate(families):
            d = math.cos(x[2 + i]) * a + math.sin(x[2 + i]) * b
            parts.append(w[m] * (n[m] @ d))
        return np.concatenate(parts)

    count = int(vertical.sum()) + sum(int(m.sum()) for _, m in families)
    x = least_squares(residuals, x0, method="lm").x if count > len(x0) else x0
    jac = np.stack([(residuals(x + 1e-7 * e) - residuals(x - 1e-7 * e)) / 2e-7 for e in np.eye(len(x))], axis=1)
    r = residuals(x)
    # the sandwich (heteroscedasticity-consistent, HC3: each residual over its leverage)
    # covariance: a segment's noise in n . d shrinks with its length faster than the sqrt(length)
    # weights assume and a few long segments carry the fit; the plain sigma0^2 (J^T J)^-1 came
    # out 0.55-0.6 of the scatter over noise draws of one room
    bread = np.linalg.pinv(jac.T @ jac)
    leverage = np.clip(np.einsum("ij,jk,ik->i", jac, bread, jac), 0.0, 0.99)
    meat = (jac * (r / (1.0 - leverage))[:, None] ** 2).T @ jac
    cov_x = (bread @ meat @ bread)[:2, :2]
    up = frame(x)[0]
    # (pitch, roll) against the tangent offsets, numerically (the offsets are about up0's tangent)
    eps = 1e-6
    base = np.array(pitch_roll_from_up(up))
    jpr = np.stack([(np.array(pitch_roll_from_up(frame(x + eps * e)[0])) - base) / eps for e in np.eye(len(x))[:2]],
                   axis=1)
    return up, jpr @ cov_x @ jpr.T


def _vertical_point(lines: _Lines, height: int, scale: float,
                    config: VanishingConfig) -> tuple[np.ndarray, np.ndarray] | None:
    """The vertical vanishing point (3,) (centred px, homogeneous) and its inliers (N,) bool, or
    None when the verticals are weak (:class:`VanishingConfig`'s min_* thresholds)."""
    vertical = _near_vertical(lines, config)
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


_Choice = tuple[np.ndarray, float, bool, np.ndarray, list[tuple[np.ndarray, np.ndarray]]]


def _manhattan_up(lines: _Lines, found_point: tuple[np.ndarray, np.ndarray] | None, focal: float, focal_given: bool,
                  intr: Intrinsics, scale: float, config: VanishingConfig) -> _Choice | None:
    """Up chosen among the hypotheses (:func:`_candidates` and the strongest near-vertical point)
    by the segment length each explains (:func:`_support`): (up (3,), focal px, whether the
    focal length was found, vertical inliers (N,), horizontal families), or None."""
    points = _points(lines, np.ones(len(lines.length), bool), config.manhattan_points,
                     config.min_horizontal_inliers, config, scale)
    cands = _candidates(points, lines, focal, focal_given, intr.width, intr.height, config)
    if found_point is not None:
        others = _points(lines, ~found_point[1], config.horizontal_points, config.min_horizontal_inliers,
                         config, scale)
        f = None if focal_given else _find_focal(found_point[0], others, intr.width, config)
        up = _up_from_point(found_point[0], f or focal)
        if _upright_up(up, config):
            cands.append((up, f or focal, f is not None, None))
    near_vertical = float(lines.length[_near_vertical(lines, config)].sum())
    valid = []
    for up, f, fd, need in cands:
        length, vertical, families = _support(up, f, lines, points, config)
        # verticals count when they are many and most of the near-vertical length (clutter and
        # curves spread over the window); every hypothesis needs them, except with
        # ``horizon_only`` a horizontal pair with a test beyond itself: its perpendicularity
        # (2 families), or a third family when making it perpendicular gave the focal length
        verticals = (vertical.sum() >= config.min_inliers
                     and lines.length[vertical].sum() >= config.min_inlier_share * near_vertical)
        ok = verticals or (need is not None and config.horizon_only and len(families) >= need)
        if ok and length >= config.min_inlier_length * intr.height:
            valid.append((length, (up, f, fd, vertical, families)))
    if not valid:
        logger.debug("lines: no hypothesis of up explains %.0f px of segments", config.min_inlier_length * intr.height)
        return None
    length, choice = max(valid, key=lambda v: v[0])
    logger.debug("lines: up explains %.0f of %.0f px; %d vertical inliers, %d horizontal families",
                 length, lines.length.sum(), choice[3].sum(), len(choice[4]))
    return choice


def _vertical_up(lines: _Lines, found_point: tuple[np.ndarray, np.ndarray] | None, focal: float, focal_given: bool,
                 intr: Intrinsics, scale: float, config: VanishingConfig) -> _Choice | None:
    """Up from the strongest near-vertical point alone (``manhattan`` off); the horizontal
    families perpendicular to it join the fit with ``joint_fit``. Returns what
    :func:`_manhattan_up` does."""
    if found_point is None:
        return None
    point, vertical = found_point
    horizontals = _points(lines, ~vertical, config.horizontal_points, config.min_horizontal_inliers, config, scale)
    found = False
    if not focal_given:
        f = _find_focal(point, horizontals, intr.width, config)
        if f is not None:
            focal, found = f, True
    up = _up_from_point(point, focal)
    families = _support(up, focal, lines, horizontals, config)[2] if config.joint_fit else []
    return up, focal, found, vertical, families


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
    log_focal_sigma = 0.0 if focal_given else config.default_log_focal_sigma
    chosen = (_manhattan_up if config.manhattan else _vertical_up)(lines, found_point, float(intr.fx), focal_given,
                                                                   intr, scale, config)
    if chosen is None:
        return None
    up, focal, found, vertical, families = chosen
    from_horizon = bool(vertical.sum() < config.min_inliers)
    if found:
        log_focal_sigma = config.found_log_focal_sigma
    up, cov = _fit_up(up, lines, vertical, families, focal)
    cov = config.sigma_scale ** 2 * cov
    pitch, roll = pitch_roll_from_up(up)
    if log_focal_sigma > 0:  # the focal length's spread moves the pitch (tan(pitch) ~ f)
        k = math.exp(log_focal_sigma)
        lo, hi = (pitch_roll_from_up(np.array([up[0], up[1], s * up[2]]))[0] for s in (1 / k, k))
        cov[0, 0] += (0.5 * (hi - lo)) ** 2
    floor = math.radians(config.sigma_floor_deg) ** 2
    p_sigma, r_sigma = math.sqrt(cov[0, 0] + floor), math.sqrt(cov[1, 1] + floor)
    if max(p_sigma, r_sigma) > math.radians(config.max_sigma_deg):
        logger.debug("lines: spread %.1f / %.1f deg too wide", math.degrees(p_sigma), math.degrees(r_sigma))
        return None
    if found and config.max_focal_log_ratio is not None and abs(math.log(focal / float(intr.fx))) > config.max_focal_log_ratio:
        logger.debug("lines: focal length %.0f px found, %.2f x the default: not reported", focal, focal / intr.fx)
        found = False
    point = np.array([focal * up[0], focal * up[1], up[2]])  # the vertical vanishing point, centred px
    vp = np.array([point[0] + intr.cx * point[2], point[1] + intr.cy * point[2], point[2]])
    used = vertical | np.any([m for _, m in families], axis=0) if families else vertical
    return LinesCamera(pitch, roll, p_sigma, r_sigma, focal, found, vp, int(used.sum()),
                       float(lines.length[used].sum()), len(families), from_horizon)


def camera_from_image(rgb: np.ndarray, intr: Intrinsics | None = None, exclude: np.ndarray | None = None,
                      segments: SegmentConfig = DEFAULT_SEGMENTS,
                      config: VanishingConfig = VanishingConfig(),
                      coarse_sides: tuple[int, ...] = (320,)) -> LinesCamera | None:
    """Pitch and roll from a photo's lines (:func:`detect_segments_multiscale` then
    :func:`camera_from_segments`).

    Args:
        rgb: (H, W, 3) uint8 RGB image.
        intr: the caller's intrinsics (their focal length is then used as known); None: the
            default intrinsics of the image's size, and the focal length is searched.
        exclude: (M, 4) pixel boxes ``x1, y1, x2, y2`` whose segments are ignored (people).
        segments, config: thresholds.
        coarse_sides: working sizes of the segment detector's coarser passes (``()``: the fine
            pass alone). On the 24 rendered tuning scenes with the true focal length the
            coarse pass took the share of scenes within 5 degrees (pitch and roll) from 71 to
            88 % (docs/benchmarks.md, "Camera from the image's lines").

    Returns:
        :class:`LinesCamera`, or None when the lines are weak.

    Raises:
        InputError: field "image" for an array that is not (H, W, 3) uint8.
    """
    found = detect_segments_multiscale(rgb, segments, coarse_sides)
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
