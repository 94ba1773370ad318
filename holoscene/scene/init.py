"""Geometric scene initialisation: our replacement for the paper's ODN and LEN networks.

- Objects: each 3D box starts from its 2D box, the category's size prior and the intrinsics.
  For each of several yaw candidates the box centre is solved so that the projected box best
  matches the 2D box (L-BFGS on the SmoothL1 reprojection, all candidates batched); the
  candidate with the lowest reprojection error wins.
- Floor and camera: the floor plane (and so pitch, roll and the camera height) is a robust
  least-squares plane (Cauchy loss, scale ``robust_scale_m``) through the objects' bottom
  centres and the body's soles, pulled toward a prior up direction: a standing body's
  ankle-to-shoulder direction, else a default pitch. With the new pitch and roll the boxes are
  solved again (``rounds`` times). The joint floor solve
  (:func:`holoscene.scene.floor_solve.solve_on_floor`) then refines camera and boxes together.
  A measured camera tilt (the detections' ``camera_tilt``) replaces the default pitch and roll
  as the prior: the pitch is what limits this initialiser (the README's scene benchmark: with a
  1-degree tilt 3D IoU 39.2 -> 44.5 %, camera height error 12.7 -> 7.4 cm on seeds 0-29).
- Layout: a world-axis-aligned box enclosing the body and the objects with a margin, from the
  floor up to ``max(room_height_m, top of the tallest thing + margin)``.

Frames: world (+y up) as in :mod:`holoscene.camera`; boxes as in :mod:`holoscene.scene.boxes`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from scipy.optimize import least_squares

from holoscene.camera import Intrinsics, backproject, pitch_roll_from_up, world_from_cam
from holoscene.errors import FitError
from holoscene.losses.scene import projected_boxes
from holoscene.scene.boxes import box_corners_world, place_points, unit_corners, world_to_cam
from holoscene.scene.floor_solve import CameraPrior, FloorSolveConfig, solve_on_floor
from holoscene.scene.overlap import OverlapConfig, TemplateSolids, candidate_overlaps, pick_yaws

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SceneInitConfig:
    """Settings of the geometric initialisation (metres, radians)."""

    yaw_candidates: int = 12          #: evenly spaced over [-pi/2, pi/2): front toward the camera
    default_pitch: float = 0.15       #: prior pitch when no standing body gives the up direction
    default_roll: float = 0.0
    default_up_weight: float = 0.5    #: weight (m) of the default pitch/roll's up in the floor fit
    body_up_weight: float = 0.5       #: weight (m) of the body's up direction in the floor fit
    body_support_weight: float = 0.5  #: weight of the body's feet among the support points
    robust_scale_m: float = 0.10      #: Cauchy scale of the floor fit's residuals
    rounds: int = 2                   #: floor fit <-> box solve alternations
    centre_iterations: int = 60       #: L-BFGS iterations of each box solve
    yaw_prior_px: float = 2.0         #: reprojection px per radian of |yaw| (ties: face the camera)
    seat_yaw_from_body: bool = True   #: a sitting body's seat faces where the body faces
    seat_min_height_m: float = 0.25   #: hips this far above the floor (and thighs flat) = sitting
    seat_max_distance_m: float = 0.6  #: the seat's centre within this of the hips (floor plan)
    floor_solve: bool = True          #: finish with the joint camera + boxes-on-the-floor solve
    floor: FloorSolveConfig = field(default_factory=FloorSolveConfig)
    #: choose the objects' yaws together so that their templates do not overlap (needs the
    #: templates: ``initialise_scene(solids=...)``); None: each object's best yaw on its own
    overlap: OverlapConfig | None = field(default_factory=OverlapConfig)
    floor_rounds: int = 2             #: yaw pick <-> joint solve alternations
    default_pitch_sigma: float = 0.15  #: floor solve: spread of the default pitch (radians) ...
    default_roll_sigma: float = 0.05   #: ... and roll (photos are mostly level)
    body_roll_sigma: float = 0.02      #: spread of a body's roll (its up axis in the image plane) ...
    #: ... and of a standing body's pitch (ankles to shoulders) and another body's (its root
    #: frame). A 2D fit sees a body's lean toward the camera poorly: on the 30 benchmark scenes
    #: the Stage I body's pitch was off by 4.8 deg RMS standing and 5.6 deg seated (0.05 / 0.07
    #: here gave a camera pitch error of 2.25 deg, 0.10 gives 1.90).
    standing_pitch_sigma: float = 0.10
    seated_pitch_sigma: float = 0.10
    #: the body's priors on the camera are on its up direction, sharp across the ray from the
    #: camera to the body and loose along it (``CameraPrior.ray``); False: on pitch and roll, as
    #: if the body stood on the optical axis. Off by default: with ``body_noise_gain`` 2.5 it took
    #: the stratified tuning scenes' camera from 37.1 to 30.4 cm, pitch 4.25 -> 3.42, roll 3.02 ->
    #: 1.80 deg, but the scene benchmark's training seeds 0-79 from 83.8 to 78.8 % passing the
    #: physics check and 3D IoU 32.8 -> 31.9 (docs/experiments.md, 2026-12-24 "camera priors")
    body_prior_along_ray: bool = False
    #: the body's spreads grow with its fit's noise: sigma = hypot(sigma, gain x the 2D fit's RMS
    #: keypoint error / the keypoints' image extent), radians per unit of that ratio; 0: fixed
    #: spreads. A body 150 px across fitted to 4 px (the residual ~3 px) widens 0.02 to 0.054
    #: rad. Stratified tuning seeds 0-59 (the initialiser's camera): 0 / 1 / 2.5 / 5 / 10 gave
    #: camera height 39.0 / 32.2 / 30.6 / 30.0 / 25.9 cm mean, roll 2.52 / 1.90 / 1.80 / 2.14 /
    #: 2.47 deg, pitch 4.11 / 4.05 / 3.46 / 3.34 / 3.57 deg (with ``body_prior_along_ray``;
    #: docs/experiments.md). Off by default for the same reason as ``body_prior_along_ray``
    body_noise_gain: float = 0.0
    #: the loss of the body's priors on the camera: "soft_l1", "cauchy" (heavy tailed,
    #: :attr:`CameraPrior.heavy_tailed`, scale ``floor.heavy_tail_sigmas`` spreads) or "gated"
    #: (the joint solve run with both; the Cauchy camera taken only where its pitch or roll
    #: differs from the soft one's by more than ``body_prior_gate_deg``: the body's prior an
    #: outlier that the boxes disagree with; elsewhere the soft camera, unchanged). The Stage I
    #: body's up direction is right to a degree or two in most scenes and 10-35 degrees off in a
    #: few (stratified tuning seeds 0-59: its roll 1.1 deg off at the median, over 5 deg in 11 of
    #: 60, sitters and 8 px of noise the most), and soft L1 lets those few roll and tilt the camera
    #: against every box. The initialiser's camera on those seeds, soft / cauchy: height 32.5 /
    #: 24.1 cm mean, pitch 4.21 / 3.29, roll 2.90 / 1.85 deg (Cauchy scale 2 spreads: 30.5 cm;
    #: 0.5: 26.7). "cauchy" moves the camera a little everywhere, and the whole fit's physics
    #: verdicts with it (the scene benchmark's training seeds 0-79 over two draws: passing 81.9 ->
    #: 81.2 %, free of hard failures 93.8 -> 91.2 %; docs/experiments.md); "gated" leaves the
    #: scenes whose body agrees with the boxes as they were (10 of those 80 changed: passing 81.9
    #: -> 80.6 %, free of hard failures 93.8 -> 95.0 %; stratified tuning camera height 24.0 cm,
    #: held out 1000-1059 33.0 -> 28.4 cm)
    body_prior_tail: str = "gated"
    body_prior_gate_deg: float = 1.0  #: "gated": the Cauchy camera's pitch or roll this far off (deg)
    yaw_prior_cost: float = 0.5       #: floor solve: cost per radian of |yaw| (ties: face the camera)
    room_height_m: float = 2.6
    layout_margin_m: float = 0.3
    standing_straightness: float = 0.9  #: |shoulder-ankle| / path length above which a body stands

    def __post_init__(self) -> None:
        if self.body_prior_tail not in ("soft_l1", "cauchy", "gated"):
            raise ValueError(f"body_prior_tail must be soft_l1, cauchy or gated, not {self.body_prior_tail!r}")


@dataclass(frozen=True)
class SceneInit:
    """The initial scene (world frame unless stated).

    Attributes:
        centre, size: (O, 3) float64 boxes; yaw: (O,) radians.
        pitch, roll: camera (radians); floor_y: floor height (world y, metres; negative).
        layout_centre, layout_size: (3,) the room box (yaw 0).
    """

    centre: np.ndarray
    size: np.ndarray
    yaw: np.ndarray
    pitch: float
    roll: float
    floor_y: float
    layout_centre: np.ndarray
    layout_size: np.ndarray
    #: (3, 3) covariance of (pitch, roll, log camera height) from the joint floor solve
    #: (:attr:`holoscene.scene.floor_solve.FloorSolution.camera_cov`), or None
    camera_cov: np.ndarray | None = None


def solve_candidates(boxes_2d: np.ndarray, sizes: np.ndarray, yaws: np.ndarray, intr: Intrinsics, pitch: float,
                     roll: float, iterations: int, outline: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """For every object and yaw candidate, the centre whose projected box best fits the 2D box.

    Args:
        boxes_2d: (O, 4) pixel boxes. sizes: (O, 3). yaws: (K,) candidates (radians).
        outline: (O, P, 3) unit-cube points whose projections bound each object (a template's
            hull, :func:`holoscene.scene.templates.stack_outlines`); None: the box corners.

    Returns:
        centres (O, K, 3) world metres and their SmoothL1 reprojection errors (O, K), pixels.
    """
    o, k = len(boxes_2d), len(yaws)
    # start: the box's 2D centre, at the depth where the object's size fits the box's diagonal
    diag_px = np.hypot(boxes_2d[:, 2] - boxes_2d[:, 0], boxes_2d[:, 3] - boxes_2d[:, 1])
    depth = 0.5 * (intr.fx + intr.fy) * np.linalg.norm(sizes, axis=1) / np.maximum(diag_px, 1.0)
    mid = np.stack([(boxes_2d[:, 0] + boxes_2d[:, 2]) / 2, (boxes_2d[:, 1] + boxes_2d[:, 3]) / 2], 1)
    rot = world_from_cam(pitch, roll).numpy()
    start = np.repeat(backproject(mid, depth, intr) @ rot.T, k, axis=0)  # (O*K, 3), object-major
    # optimise log-depth along the start ray and an image-plane offset: well scaled for L-BFGS
    ray = torch.tensor(start, dtype=torch.float32)
    log_scale = torch.zeros(o * k, 1, requires_grad=True)
    offset = torch.zeros(o * k, 3, requires_grad=True)
    size_t = torch.tensor(np.repeat(sizes, k, axis=0), dtype=torch.float32)
    yaw_t = torch.tensor(np.tile(yaws, o), dtype=torch.float32)
    target = torch.tensor(np.repeat(boxes_2d, k, axis=0), dtype=torch.float32)
    pts = unit_corners() if outline is None else torch.tensor(np.repeat(outline, k, axis=0), dtype=torch.float32)
    pitch_t, roll_t = torch.tensor(pitch, dtype=torch.float32), torch.tensor(roll, dtype=torch.float32)

    def centre() -> torch.Tensor:
        return ray * log_scale.exp() + offset

    def per_candidate() -> torch.Tensor:
        corners = world_to_cam(place_points(pts, centre(), size_t, yaw_t), pitch_t, roll_t)
        pred = projected_boxes(corners, intr)
        return torch.nn.functional.smooth_l1_loss(pred, target, reduction="none", beta=4.0).sum(dim=1)

    opt = torch.optim.LBFGS([log_scale, offset], lr=1.0, max_iter=iterations, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = per_candidate().sum()
        loss.backward()
        return loss

    opt.step(closure)
    with torch.no_grad():
        centres, err = centre().view(o, k, 3).double().numpy(), per_candidate().view(o, k).double().numpy()
    # a candidate that runs off (behind the camera, where projections are clamped, and on to an
    # overflow) spoils the shared line search of every other: its objects are solved again one at
    # a time, and what still diverges keeps its start and can never be picked (argmin would take a
    # NaN error first)
    bad = ~(np.isfinite(centres).all(axis=2) & np.isfinite(err))
    if bad.any() and o > 1:
        logger.debug("box solve: %d of %d candidates diverged; solving their objects alone", int(bad.sum()), bad.size)
        for i in np.flatnonzero(bad.any(axis=1)):
            centres[i], err[i] = (a[0] for a in solve_candidates(
                boxes_2d[i:i + 1], sizes[i:i + 1], yaws, intr, pitch, roll, iterations,
                None if outline is None else outline[i:i + 1]))
        bad = ~(np.isfinite(centres).all(axis=2) & np.isfinite(err))
    if bad.any():
        logger.warning("box solve: %d of %d yaw candidates diverged and are dropped", int(bad.sum()), bad.size)
        centres[bad] = start.reshape(o, k, 3)[bad]
        err[bad] = np.inf
    return centres, err


def body_seat(centre: np.ndarray, pitch: float, roll: float, floor_y: float, keypoints_cam: np.ndarray,
              config: SceneInitConfig) -> tuple[int, float] | None:
    """The object a sitting body sits on and the yaw it faces: (index, yaw) or None.

    The body sits when its hips are ``seat_min_height_m`` above the floor and its thighs are
    closer to horizontal than vertical; its seat is the object whose centre lies nearest the hip
    midpoint on the floor plan, within ``seat_max_distance_m``. A square-ish box fits every yaw in
    2D, so without this a chair often faces the camera while its sitter faces sideways.

    Args:
        centre: (O, 3) the boxes' centres (world); keypoints_cam: (23, 3) the body (camera).
    """
    from holoscene.body.keypoints import INDEX

    if not len(centre):
        return None
    rot = world_from_cam(pitch, roll).numpy()
    kp = np.asarray(keypoints_cam, dtype=np.float64) @ rot.T  # world
    hips = 0.5 * (kp[INDEX["left_hip"]] + kp[INDEX["right_hip"]])
    knees = 0.5 * (kp[INDEX["left_knee"]] + kp[INDEX["right_knee"]])
    thigh = knees - hips
    sitting = hips[1] - floor_y > config.seat_min_height_m and abs(thigh[1]) < np.hypot(thigh[0], thigh[2])
    dist = np.hypot(centre[:, 0] - hips[0], centre[:, 2] - hips[2])
    seat = int(dist.argmin())
    if not sitting or dist[seat] > config.seat_max_distance_m:
        return None
    left = kp[INDEX["left_hip"]] - kp[INDEX["right_hip"]]
    forward = np.cross(left, [0.0, 1.0, 0.0])  # body faces left x up (Anny: left = +x, up = +z, faces -y)
    return seat, math.atan2(forward[0], forward[2])  # the template's front is local +z


def seat_from_body(centre: np.ndarray, yaw: np.ndarray, boxes_2d: np.ndarray, sizes: np.ndarray,
                   intr: Intrinsics, pitch: float, roll: float, floor_y: float,
                   keypoints_cam: np.ndarray, config: SceneInitConfig,
                   outline: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The boxes with a sitting body's seat (see :func:`body_seat`) re-solved at the body's yaw.

    Args:
        centre (O, 3), yaw (O,): the solved boxes (world); keypoints_cam: (23, 3) the body.

    Returns:
        (centre, yaw) with the seat's entry replaced (copies).
    """
    found = body_seat(centre, pitch, roll, floor_y, keypoints_cam, config)
    if found is None:
        return centre, yaw
    seat, seat_yaw = found
    c, _ = solve_candidates(boxes_2d[seat:seat + 1], sizes[seat:seat + 1], np.array([seat_yaw]), intr, pitch,
                            roll, config.centre_iterations, None if outline is None else outline[seat:seat + 1])
    centre, yaw = centre.copy(), yaw.copy()
    centre[seat], yaw[seat] = c[0, 0], seat_yaw
    logger.debug("seat %d: yaw %.2f from the sitting body", seat, seat_yaw)
    return centre, yaw


def solve_boxes(boxes_2d: np.ndarray, sizes: np.ndarray, intr: Intrinsics, pitch: float, roll: float,
                config: SceneInitConfig, outline: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Box centres and yaws that best reproject onto the 2D boxes, sizes held at ``sizes``.

    A box's 2D extent (4 numbers) against its centre and yaw (4 unknowns) often has several
    exact solutions; ``yaw_prior_px`` per radian of |yaw| (0 = facing the camera) breaks the tie.

    Args:
        boxes_2d: (O, 4) pixel boxes. sizes: (O, 3) full extents (metres). pitch, roll: camera.
        outline: see :func:`solve_candidates`.

    Returns:
        centre (O, 3) world metres, yaw (O,) radians.
    """
    o, k = len(boxes_2d), config.yaw_candidates
    if o == 0:
        return np.zeros((0, 3)), np.zeros(0)
    yaws = -math.pi / 2 + math.pi * np.arange(k) / k
    centres, err = solve_candidates(boxes_2d, sizes, yaws, intr, pitch, roll, config.centre_iterations, outline)
    best = (err + config.yaw_prior_px * np.abs(yaws)[None]).argmin(axis=1)
    return centres[np.arange(o), best], yaws[best]


def is_standing(keypoints_cam: np.ndarray, straightness: float) -> bool:
    """True when the body is stretched from ankles to shoulders (internal keypoint order)."""
    kp = np.asarray(keypoints_cam, dtype=np.float64)
    shoulder, hip = (kp[5] + kp[6]) / 2, (kp[11] + kp[12]) / 2
    knee, ankle = (kp[13] + kp[14]) / 2, (kp[15] + kp[16]) / 2
    path = np.linalg.norm(shoulder - hip) + np.linalg.norm(hip - knee) + np.linalg.norm(knee - ankle)
    return bool(np.linalg.norm(shoulder - ankle) > straightness * path)


def up_prior(keypoints_cam: np.ndarray | None, config: SceneInitConfig) -> np.ndarray:
    """(3,) prior unit up vector in the camera frame: a standing body's ankle-shoulder axis, another
    body's hip-shoulder axis, else the default pitch and roll."""
    if keypoints_cam is not None:
        kp = np.asarray(keypoints_cam, dtype=np.float64)
        shoulders = (kp[5] + kp[6]) / 2
        if is_standing(kp, config.standing_straightness):
            axis = shoulders - (kp[15] + kp[16]) / 2
        else:  # sitting or crouching: the torso is close to upright
            axis = shoulders - (kp[11] + kp[12]) / 2
        return axis / np.linalg.norm(axis)
    return up_from_pitch_roll(config.default_pitch, config.default_roll)


def up_from_pitch_roll(pitch: float, roll: float) -> np.ndarray:
    """(3,) world up in the camera frame of a camera at ``pitch``, ``roll`` (radians)."""
    return world_from_cam(pitch, roll).numpy().T @ np.array([0.0, 1.0, 0.0])


def foot_point(sole_points_cam: np.ndarray, up_cam: np.ndarray, lowest: int = 20) -> np.ndarray:
    """(1, 3) one support point for a body: the mean of its ``lowest`` sole points along ``up_cam``.

    One point per body (like one per object) keeps a foot's thousand vertices from outvoting
    the objects and from tilting the plane to the shape of a sole.
    """
    pts = np.asarray(sole_points_cam, dtype=np.float64).reshape(-1, 3)
    order = np.argsort(pts @ up_cam)
    return pts[order[:lowest]].mean(axis=0, keepdims=True)


def fit_floor(points_cam: np.ndarray, weights: np.ndarray, priors: list[tuple[np.ndarray, float]],
              config: SceneInitConfig) -> tuple[float, float, float]:
    """Robust floor plane through weighted camera-frame support points, pulled toward prior ups.

    Args:
        points_cam: (N, 3) support points (object bottoms, a body's feet), camera frame.
        weights: (N,) their weights. priors: (unit up vector (3,), weight in metres) pairs.

    Returns:
        pitch, roll (radians) and floor_y (world y of the floor, metres).
    """
    pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    total = sum(wp for _, wp in priors) or 1.0
    mean_up = sum(wp * up for up, wp in priors) / total
    p0, r0 = pitch_roll_from_up(mean_up if np.linalg.norm(mean_up) > 1e-9 else np.array([0.0, -1.0, 0.0]))

    def normal(pr: np.ndarray) -> np.ndarray:
        return world_from_cam(float(pr[0]), float(pr[1])).numpy().T @ np.array([0.0, 1.0, 0.0])

    def residuals(x: np.ndarray) -> np.ndarray:
        n = normal(x[:2])
        plane = w * (pts @ n + x[2])  # weighted height of each point above the floor (metres)
        prior = [wp * (n - up) for up, wp in priors]
        return np.concatenate([plane] + prior)

    up_guess = normal(np.array([p0, r0]))
    offset0 = float(np.median(-(pts @ up_guess))) if len(pts) else 1.5
    sol = least_squares(residuals, np.array([p0, r0, offset0]), loss="cauchy",
                        f_scale=config.robust_scale_m)
    pitch, roll, offset = (float(v) for v in sol.x)
    return pitch, roll, -offset


def layout_around(points_world: np.ndarray, floor_y: float, config: SceneInitConfig) -> tuple[np.ndarray, np.ndarray]:
    """A yaw-0 room box enclosing (N, 3) world points, from the floor up: centre (3,), size (3,)."""
    pts = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    m = config.layout_margin_m
    lo, hi = pts.min(axis=0) - m, pts.max(axis=0) + m
    top = max(floor_y + config.room_height_m, hi[1])
    lo[1], hi[1] = floor_y, top
    return (lo + hi) / 2, hi - lo


def _boxes_on_floor(boxes_2d: np.ndarray, prior: np.ndarray, intr: Intrinsics, pitch: float, roll: float,
                    floor_y: float, priors: list[CameraPrior], foot: np.ndarray | None,
                    keypoints_cam: np.ndarray | None, outline: np.ndarray | None, config: SceneInitConfig,
                    solids: TemplateSolids | None = None,
                    outlier_priors: list[CameraPrior] | None = None) -> tuple:
    """Yaws by candidates on the floor (camera fixed), then the joint camera + boxes solve
    (:func:`holoscene.scene.floor_solve.solve_on_floor`), ``floor_rounds`` times. With the
    templates' ``solids`` the yaws are chosen together, so that no two templates overlap
    (:func:`holoscene.scene.overlap.pick_yaws`); else each object's best on its own. With
    ``outlier_priors`` (the priors again, the body's heavy tailed) each joint solve runs with
    those too, and their camera is taken where its pitch or roll differs from the first one's by
    more than ``config.body_prior_gate_deg`` (see ``SceneInitConfig.body_prior_tail``).

    Returns:
        centre (O, 3), size (O, 3), yaw (O,), pitch, roll, floor_y, and the camera's covariance
        from the last joint solve (or None).
    """
    o, k = len(boxes_2d), config.yaw_candidates
    yaws = -math.pi / 2 + math.pi * np.arange(k) / k
    rows = np.arange(o)
    rounds = max(1, config.floor_rounds)
    for round_ in range(rounds):
        starts, _ = solve_candidates(boxes_2d, prior, yaws, intr, pitch, roll, config.centre_iterations, outline)
        cand = solve_on_floor(np.repeat(boxes_2d, k, axis=0), np.repeat(prior, k, axis=0), np.tile(yaws, o),
                              starts[..., [0, 2]].reshape(-1, 2), np.repeat(prior, k, axis=0), pitch, roll,
                              floor_y, intr, False, [], None, config.floor,
                              None if outline is None else np.repeat(outline, k, axis=0))
        own = cand.cost.reshape(o, k) + config.yaw_prior_cost * np.abs(yaws)[None]
        finite = (np.isfinite(cand.centre).all(axis=1) & np.isfinite(cand.size).all(axis=1)
                  & (cand.size > 0).all(axis=1)).reshape(o, k)
        own = np.where(finite & np.isfinite(own), own, np.inf)
        if not np.isfinite(own).any(axis=1).all():  # an object that no yaw could place at this camera
            if round_ == 0:
                raise FitError("scene init: no yaw candidate of an object stands on the floor (non-finite boxes)")
            logger.warning("scene init: an object had no finite yaw candidate at pitch %.3f, roll %.3f; "
                           "the last round's camera and boxes are kept", pitch, roll)
            break
        best = own.argmin(axis=1)
        if solids is not None and o > 1 and config.overlap is not None:
            depth = candidate_overlaps(solids, torch.tensor(cand.centre).reshape(o, k, 3),
                                       torch.tensor(cand.size).reshape(o, k, 3),
                                       torch.tensor(np.tile(yaws, (o, 1))), config.overlap.samples).numpy()
            apart = pick_yaws(own, depth, config.overlap)
            if np.any(apart != best):
                logger.debug("scene init: yaws %s -> %s to keep the objects apart (deepest overlap %.2f -> %.2f m)",
                             yaws[best].round(2), yaws[apart].round(2), _deepest(depth, best), _deepest(depth, apart))
            best = apart
        pick = rows * k + best
        yaw, xz, size = yaws[best], cand.centre[pick][:, [0, 2]], cand.size[pick]
        if keypoints_cam is not None and config.seat_yaw_from_body:
            found = body_seat(cand.centre[pick], pitch, roll, floor_y, keypoints_cam, config)
            if found is not None:
                i, seat_yaw = found
                one = solve_on_floor(boxes_2d[i:i + 1], prior[i:i + 1], np.array([seat_yaw]), xz[i:i + 1],
                                     size[i:i + 1], pitch, roll, floor_y, intr, False, [], None, config.floor,
                                     None if outline is None else outline[i:i + 1])
                yaw[i], xz[i], size[i] = seat_yaw, one.centre[0, [0, 2]], one.size[0]
        last = round_ == rounds - 1  # the camera's covariance: the last round's only
        sol = solve_on_floor(boxes_2d, prior, yaw, xz, size, pitch, roll, floor_y, intr, True, priors, foot,
                             config.floor, outline, covariance=last)
        if outlier_priors is not None:
            args = (boxes_2d, prior, yaw, xz, size, pitch, roll, floor_y, intr, True, outlier_priors, foot,
                    config.floor, outline)
            alt = solve_on_floor(*args)  # the covariance's Hessian only for a solve that is taken (below)
            moved = math.degrees(max(abs(alt.pitch - sol.pitch), abs(alt.roll - sol.roll)))
            if _finite_solution(alt) and (not _finite_solution(sol) or moved > config.body_prior_gate_deg):
                logger.debug("scene init: the body's camera prior is an outlier (its heavy-tailed solve moves the "
                             "camera %.1f deg): pitch %.3f -> %.3f, roll %.3f -> %.3f", moved, sol.pitch, alt.pitch,
                             sol.roll, alt.roll)
                sol = solve_on_floor(*args, covariance=True) if last else alt  # the same solve, with its covariance
        if not _finite_solution(sol):
            # seen on a rendered scene whose bed fills the image's corner: the camera went to 1e38
            logger.warning("scene init: the joint camera and floor solve diverged; the camera keeps its "
                           "pitch %.3f, roll %.3f and floor %.2f m", pitch, roll, floor_y)
            sol = solve_on_floor(boxes_2d, prior, yaw, xz, size, pitch, roll, floor_y, intr, False, [], None,
                                 config.floor, outline)
            if not _finite_solution(sol):
                raise FitError("scene init: the boxes on the floor diverged (non-finite box or camera)")
        pitch, roll, floor_y = sol.pitch, sol.roll, sol.floor_y
    return sol.centre, sol.size, yaw, pitch, roll, floor_y, sol.camera_cov


def _finite_solution(sol) -> bool:
    """A floor solution with finite, positive boxes and a camera within a quarter turn of level."""
    return bool(np.all(np.isfinite(sol.centre)) and np.all(np.isfinite(sol.size)) and np.all(sol.size > 0)
                and abs(sol.pitch) < math.pi / 2 and abs(sol.roll) < math.pi / 2 and np.isfinite(sol.floor_y))


def _deepest(depth: np.ndarray, pick: np.ndarray) -> float:
    o = len(pick)
    return max((float(depth[i, pick[i], j, pick[j]]) for i in range(o) for j in range(o) if i != j), default=0.0)


def initialise_scene(boxes_2d: np.ndarray, sizes: np.ndarray, intr: Intrinsics,
                     body_vertices_cam: np.ndarray | None, body_keypoints_cam: np.ndarray | None,
                     sole_points_cam: np.ndarray | None, config: SceneInitConfig,
                     outline: np.ndarray | None = None, body_root_up_cam: np.ndarray | None = None,
                     measured_tilt: CameraPrior | None = None, solids: TemplateSolids | None = None,
                     body_noise: float | None = None,
                     other_sole_points_cam: tuple[np.ndarray, ...] = ()) -> SceneInit:
    """Objects, floor, camera pitch/roll and layout from 2D boxes, size priors and an optional body.

    Args:
        boxes_2d: (O, 4) pixel boxes. sizes: (O, 3) size priors (metres).
        body_vertices_cam: (V, 3) the Stage I body (camera frame) or None.
        body_keypoints_cam: (23, 3) its 3D keypoints (camera frame) or None.
        sole_points_cam: (S, 3) points on the soles (camera frame) or None.
        outline: (O, P, 3) unit-cube points bounding each object's image box (its template's hull,
            :func:`holoscene.scene.templates.stack_outlines`); None: the box corners.
        body_root_up_cam: (3,) the body's root-frame up (:func:`holoscene.body.model.root_up`):
            the pitch prior of a body that does not stand (its torso leans), or None.
        measured_tilt: a measured camera pitch and roll with their spread (the detections'
            ``camera_tilt``), or None. It replaces the default pitch and roll as the start and
            joins the floor solve's camera priors; the first floor fits weigh its up direction by
            ``default_up_weight`` scaled by how much sharper it is than the default.
        solids: the objects' templates (surface samples and distance grids): the yaws are then
            chosen so that the templates do not overlap (``config.overlap``); None: each on its own.
        body_noise: the body fit's RMS 2D keypoint error over its keypoints' image extent
            (dimensionless), which widens the body's priors (``config.body_noise_gain``); None: not.
        other_sole_points_cam: (S, 3) sole points (camera frame) of each further person: each one's
            foot point joins the floor fit beside the body's (``body_support_weight``), its up
            direction and pose do not.
    """
    boxes_2d = np.asarray(boxes_2d, dtype=np.float64).reshape(-1, 4)
    sizes = np.asarray(sizes, dtype=np.float64).reshape(-1, 3)
    camera = measured_tilt or CameraPrior(config.default_pitch, config.default_roll, config.default_pitch_sigma,
                                          config.default_roll_sigma)
    default_up = up_from_pitch_roll(camera.pitch, camera.roll)
    weight = config.default_up_weight
    if measured_tilt is not None:  # weighed by how much sharper it is than the default
        sigma = min(s for s in (camera.pitch_sigma, camera.roll_sigma, 1.0) if s)
        weight = config.default_up_weight * config.default_pitch_sigma / sigma
    priors = [(default_up, weight)]
    body_up = None
    if body_keypoints_cam is not None:
        body_up = up_prior(body_keypoints_cam, config)
        priors.append((body_up, config.body_up_weight))
    start = default_up if measured_tilt is not None or body_up is None or len(boxes_2d) else body_up
    pitch, roll = pitch_roll_from_up(start)
    floor_y = -1.5
    soles_up = body_up if body_up is not None else default_up  # the feet's lowest points along it
    all_soles = ([] if sole_points_cam is None else [sole_points_cam]) + list(other_sole_points_cam)
    for _ in range(max(1, config.rounds)):
        centre, yaw = solve_boxes(boxes_2d, sizes, intr, pitch, roll, config, outline)
        rot = world_from_cam(pitch, roll).numpy()
        pts = [(centre - np.array([0.0, 1.0, 0.0]) * sizes[:, 1:2] / 2) @ rot]  # object bottoms, camera frame
        weights = [np.ones(len(centre))]
        for soles in all_soles:
            pts.append(foot_point(soles, soles_up))
            weights.append(np.array([config.body_support_weight if len(centre) else 1.0]))
        pts_all, w_all = np.concatenate(pts), np.concatenate(weights)
        if len(pts_all) and w_all.sum() > 0:
            pitch, roll, floor_y = fit_floor(pts_all, w_all, priors, config)
    foot = np.concatenate([foot_point(soles, soles_up) for soles in all_soles]) if all_soles else None
    if config.floor_solve and len(boxes_2d):
        cam_priors = [camera]
        if body_up is not None:
            bp, br = pitch_roll_from_up(body_up)
            ray = None
            if config.body_prior_along_ray:
                ray = tuple(float(v) for v in np.asarray(body_keypoints_cam, dtype=np.float64).mean(axis=0))
            widen = config.body_noise_gain * (body_noise or 0.0)
            heavy = config.body_prior_tail == "cauchy"

            def spread(sigma: float) -> float:
                return math.hypot(sigma, widen)

            if is_standing(body_keypoints_cam, config.standing_straightness):
                cam_priors.append(CameraPrior(bp, br, spread(config.standing_pitch_sigma),
                                              spread(config.body_roll_sigma), ray, heavy))
            else:
                cam_priors.append(CameraPrior(bp, br, None, spread(config.body_roll_sigma), ray, heavy))
                if body_root_up_cam is not None:
                    # the root frame's own up: its pitch (its roll unused without a ray)
                    rp, rr = pitch_roll_from_up(np.asarray(body_root_up_cam, dtype=np.float64))
                    cam_priors.append(CameraPrior(rp, rr, spread(config.seated_pitch_sigma), None, ray, heavy))
        outlier_priors = None
        if config.body_prior_tail == "gated" and len(cam_priors) > 1:  # the body's, heavy tailed
            outlier_priors = cam_priors[:1] + [replace(p, heavy_tailed=True) for p in cam_priors[1:]]
        centre, sizes, yaw, pitch, roll, floor_y, camera_cov = _boxes_on_floor(
            boxes_2d, sizes, intr, pitch, roll, floor_y, cam_priors, foot, body_keypoints_cam, outline, config,
            solids, outlier_priors)
    else:
        camera_cov = None
        centre, yaw = solve_boxes(boxes_2d, sizes, intr, pitch, roll, config, outline)
        if body_keypoints_cam is not None and config.seat_yaw_from_body:
            centre, yaw = seat_from_body(centre, yaw, boxes_2d, sizes, intr, pitch, roll, floor_y,
                                         body_keypoints_cam, config, outline)
    everything = [box_corners_world(torch.tensor(centre), torch.tensor(sizes),
                                    torch.tensor(yaw)).numpy().reshape(-1, 3)]
    if body_vertices_cam is not None:
        everything.append(np.asarray(body_vertices_cam) @ world_from_cam(pitch, roll).numpy().T)
    lay_c, lay_s = layout_around(np.concatenate(everything), floor_y, config)
    logger.debug("scene init: pitch %.3f roll %.3f floor_y %.3f", pitch, roll, floor_y)
    return SceneInit(centre, sizes.copy(), yaw, pitch, roll, floor_y, lay_c, lay_s, camera_cov)
