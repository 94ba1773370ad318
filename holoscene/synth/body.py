"""Seeded generator of ground-truth bodies and their 2D keypoint detections.

A body is posed with any :class:`~holoscene.body.model.BodyModel` (Anny or SMPL-X), stood upright
on a floor in the **world** frame (glTF, +y up, origin at the camera), turned about world up, and
expressed in the **camera** frame (OpenCV) of a camera pitched down by 0-30 degrees
(:func:`holoscene.camera.world_from_cam`). Its 23 keypoints are projected with a pinhole camera
(f = 1000 px, 1280 x 960 by default) and then corrupted like a detector would: Gaussian pixel
noise, dropped keypoints (confidence 0) and, for some bodies, one left/right pair swapped.

Two steps, so that one set of ground-truth bodies can be observed at several noise levels:

- :func:`generate_bodies` / :func:`sample_body` -> :class:`SynthBody` (ground truth);
- :func:`observe` -> :class:`SynthObservation` (noisy keypoints and a detections document in the
  project's format, :mod:`holoscene.io`).

Pose classes: ``standing``, ``sitting``, ``crouching`` (the model's own modes plus random joint
variation) and ``reaching`` (standing legs, one or both arms reaching forward and up); every
pose is clamped to the model's joint limits. Everything is drawn from one ``numpy`` Generator,
so a seed gives the same bodies on every machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from holoscene.body.keypoints import INDEX, NAMES, from_internal
from holoscene.body.model import BodyModel, BodyParams
from holoscene.camera import Intrinsics, world_from_cam
from holoscene.io import Detections, parse_detections

POSE_CLASSES: tuple[str, ...] = ("standing", "sitting", "reaching", "crouching")

#: Left/right pairs a simulated detector may swap (one pair per affected body).
SWAP_PAIRS: tuple[tuple[str, str], ...] = tuple(
    (f"left_{p}", f"right_{p}") for p in ("elbow", "wrist", "knee", "ankle"))

_D = math.radians

# Reaching arm poses per backend: (bone of the left side, lower xyz, upper xyz) in degrees, in the
# backend's bone axes (see each backend's module docstring). The right arm is the mirror image.
# Anny's rest pose has the arms 45 degrees down (A-pose); SMPL-X's is a T-pose.
_REACH: dict[str, tuple[tuple[str, tuple[float, ...], tuple[float, ...]], ...]] = {
    "anny": (
        ("upperarm01.L", (-55.0, -90.0, -75.0), (0.0, -70.0, -55.0)),
        ("lowerarm01.L", (0.0, 0.0, -30.0), (0.0, 0.0, 0.0)),
    ),
    "smplx": (  # Rx(-a) Ry(-b), a in [0, 40], b in [70, 100] degrees: forward and up
        ("left_shoulder", (-35.0, -100.0, 0.0), (0.0, -70.0, 35.0)),
        ("left_elbow", (0.0, -30.0, 0.0), (0.0, 0.0, 0.0)),
    ),
}


# Per-backend standard deviations of the shape coefficients, as multiples of
# ``SynthConfig.shape_std``. Anny's phenotype logits move the standing height (mean 1.625 m) by
# about 0.24 m per unit of ``height`` and 0.3 m per unit of ``age`` (which spans newborn to old
# age): their spreads are reduced so that the standing height has an adult-like spread
# (measured: about 0.1 m standard deviation, 1.4 to 1.9 m).
_SHAPE_STD: dict[str, tuple[float, ...]] = {"anny": (1.0, 0.2, 1.0, 1.0, 0.35, 1.0)}


def _mirror_bone(name: str) -> str:
    if name.endswith(".L"):
        return name[:-2] + ".R"
    if name.startswith("left_"):
        return "right_" + name[5:]
    return name


@dataclass(frozen=True)
class SynthConfig:
    """How ground-truth bodies are drawn. Angles in degrees, lengths in metres.

    Attributes:
        image_size: (width, height) px.
        focal_px: focal length (px), principal point at the image centre.
        distance_m: range of the camera-to-pelvis distance.
        pitch_deg: range of the camera pitch (positive = looking down).
        yaw_deg: range of the body's turn about world up (0 = facing along the optical axis).
        camera_height_m: range of the camera height above the floor the body stands or sits on.
        azimuth_deg: range of the body's horizontal direction from the optical axis.
        pose_jitter_deg: standard deviation of the per-component joint variation.
        shape_std: standard deviation of the shape coefficients (clipped at 2.5 std; scaled
            per coefficient for some backends, see ``_SHAPE_STD``).
        margin_px: every vertex must project this far inside the image.
        placement_tries: placements tried per pose before a new pose is drawn.
    """

    image_size: tuple[int, int] = (1280, 960)
    focal_px: float = 1000.0
    distance_m: tuple[float, float] = (2.0, 5.0)
    pitch_deg: tuple[float, float] = (0.0, 30.0)
    yaw_deg: tuple[float, float] = (-60.0, 60.0)
    camera_height_m: tuple[float, float] = (0.5, 2.5)
    azimuth_deg: tuple[float, float] = (-20.0, 20.0)
    pose_jitter_deg: float = 8.0
    shape_std: float = 1.0
    margin_px: float = 8.0
    placement_tries: int = 300

    def intrinsics(self) -> Intrinsics:
        w, h = self.image_size
        return Intrinsics.centred(w, h, self.focal_px)


@dataclass(frozen=True)
class NoiseConfig:
    """How a simulated detector corrupts the true keypoints.

    Attributes:
        noise_px: standard deviation (px) of the Gaussian noise on each pixel coordinate.
        drop_probability: chance that each keypoint is missing (confidence 0).
        swap_probability: chance that a body has one pair of :data:`SWAP_PAIRS` swapped.
        confidence: range of the confidence given to visible keypoints.
        keypoint_format: "body25" (23 internal points incl. feet) or "coco17" (no feet).
    """

    noise_px: float = 3.0
    drop_probability: float = 0.05
    swap_probability: float = 0.2
    confidence: tuple[float, float] = (0.5, 1.0)
    keypoint_format: str = "body25"


@dataclass(frozen=True)
class SynthBody:
    """One ground-truth body (camera frame, metres) and its camera.

    Attributes:
        pose_class: one of :data:`POSE_CLASSES`.
        params: ground-truth :class:`BodyParams`, batch 1, float32.
        vertices: (V, 3) posed vertices, camera frame.
        keypoints3d: (23, 3) internal keypoints, camera frame.
        keypoints2d: (23, 2) their exact projections (px).
        intrinsics: the true camera.
        pitch_rad: camera pitch (radians, positive down); roll is 0.
        yaw_rad: body turn about world up.
        floor_y: world-frame floor height (negative: the camera is above the floor).
        distance_m: camera-to-pelvis distance (pelvis = midpoint of the hip keypoints).
        height_m: the body's standing height (rest pose) for its shape.
    """

    pose_class: str
    params: BodyParams
    vertices: np.ndarray
    keypoints3d: np.ndarray
    keypoints2d: np.ndarray
    intrinsics: Intrinsics
    pitch_rad: float
    yaw_rad: float
    floor_y: float
    distance_m: float
    height_m: float


@dataclass(frozen=True)
class SynthObservation:
    """What a detector reports for one body.

    Attributes:
        keypoints: (23, 3) (u, v, confidence) in the internal order; missing = (0, 0, 0).
        dropped: internal indices of the keypoints reported missing.
        swapped: the left/right name pairs that were swapped.
        document: the detections JSON document (``image_size``, ``camera``, ``people``).
    """

    keypoints: np.ndarray
    dropped: tuple[int, ...]
    swapped: tuple[tuple[str, str], ...]
    document: dict = field(default_factory=dict)

    def detections(self) -> Detections:
        """The document parsed by :func:`holoscene.io.parse_detections`."""
        return parse_detections(self.document)


def sample_shape(model: BodyModel, rng: np.random.Generator, shape_std: float = 1.0) -> np.ndarray:
    """(S,) shape coefficients of an adult-like body: N(0, 1) clipped at 2.5 std, times
    ``shape_std`` and the backend's per-coefficient spread (``_SHAPE_STD``: Anny's age and height
    are narrowed so that the standing height spreads about 0.1 m around 1.63 m)."""
    std = shape_std * np.asarray(_SHAPE_STD.get(model.name, (1.0,) * model.num_shape))
    return np.clip(rng.normal(size=model.num_shape), -2.5, 2.5) * std


def standing_height_m(model: BodyModel, shape: torch.Tensor) -> float:
    """Vertical extent (m) of the body in its rest pose for shape coefficients (S,)."""
    params = model.zero_params(1)
    params = params.with_(shape=shape.reshape(1, -1).to(params.shape.dtype))
    with torch.no_grad():
        verts = model(params).vertices[0]
    return float(verts[:, 1].max() - verts[:, 1].min())


def _clamp_to_limits(model: BodyModel, pose: torch.Tensor) -> torch.Tensor:
    return torch.maximum(torch.minimum(pose, model.pose_upper), model.pose_lower)


def sample_pose(model: BodyModel, pose_class: str, rng: np.random.Generator,
                jitter_deg: float = 8.0) -> torch.Tensor:
    """A random (NB, 3) body pose (radians) of class ``pose_class`` within the joint limits."""
    if pose_class not in POSE_CLASSES:
        raise ValueError(f"unknown pose class {pose_class!r}; expected one of {POSE_CLASSES}")
    base = "standing" if pose_class == "reaching" else pose_class
    pose = model.modes[base].clone().float()
    pose += torch.from_numpy(rng.normal(scale=_D(jitter_deg), size=tuple(pose.shape))).float()
    if pose_class == "reaching":
        if model.name not in _REACH:
            raise ValueError(f"no reaching pose for backend {model.name!r}; known: {sorted(_REACH)}")
        sides = [("left",), ("right",), ("left", "right")][int(rng.integers(3))]
        for bone, lo, hi in _REACH[model.name]:
            left = np.radians(rng.uniform(lo, hi))
            if "left" in sides:
                pose[model.free_bones.index(bone)] = torch.tensor(left, dtype=torch.float32)
            if "right" in sides:
                mirrored = np.radians(rng.uniform(lo, hi)) * np.array([1.0, -1.0, -1.0])
                pose[model.free_bones.index(_mirror_bone(bone))] = torch.tensor(mirrored, dtype=torch.float32)
    return _clamp_to_limits(model, pose)


def _global_orient(pitch: float, yaw: float) -> np.ndarray:
    """Axis-angle (3,) that turns the canonical camera-frame body (upright along camera -y,
    facing the camera) into a body upright in the world, turned by ``yaw`` about world up,
    seen by a camera pitched by ``pitch``: R_go = world_from_cam(pitch, 0)^T Ry(yaw) F."""
    flip = np.diag([1.0, -1.0, -1.0])  # world_from_cam(0, 0)
    r_wc = world_from_cam(float(pitch), 0.0).numpy()
    r_go = r_wc.T @ Rotation.from_rotvec([0.0, yaw, 0.0]).as_matrix() @ flip
    return Rotation.from_matrix(r_go).as_rotvec()


def _place(verts_cam0: np.ndarray, pelvis_cam0: np.ndarray, r_wc: np.ndarray, cfg: SynthConfig,
           rng: np.random.Generator) -> tuple[np.ndarray, float] | None:
    """Find a camera-frame translation (3,) that puts the body on a floor, at a sampled
    distance and azimuth, fully in view; returns it with the floor height, or None."""
    intr = cfg.intrinsics()
    verts_w0 = verts_cam0 @ r_wc.T
    pelvis_w0 = r_wc @ pelvis_cam0
    for _ in range(cfg.placement_tries):
        height = rng.uniform(*cfg.camera_height_m)
        dist = rng.uniform(*cfg.distance_m)
        azimuth = _D(rng.uniform(*cfg.azimuth_deg))
        offset_y = -height - verts_w0[:, 1].min()  # lowest vertex on the floor y = -height
        pelvis_y = pelvis_w0[1] + offset_y
        if dist <= abs(pelvis_y):
            continue
        radius = math.sqrt(dist * dist - pelvis_y * pelvis_y)
        pelvis_w = np.array([radius * math.sin(azimuth), pelvis_y, -radius * math.cos(azimuth)])
        transl_cam = r_wc.T @ (pelvis_w - pelvis_w0)
        verts = verts_cam0 + transl_cam
        if verts[:, 2].min() < 0.3:
            continue
        uv = verts[:, :2] / verts[:, 2:] * cfg.focal_px + np.array([intr.cx, intr.cy])
        m = cfg.margin_px
        if uv.min() >= m and uv[:, 0].max() <= intr.width - m and uv[:, 1].max() <= intr.height - m:
            return transl_cam, -height
    return None


def sample_body(model: BodyModel, pose_class: str, rng: np.random.Generator,
                cfg: SynthConfig = SynthConfig()) -> SynthBody:
    """Draw one ground-truth body of class ``pose_class`` (see :class:`SynthConfig`)."""
    pitch = _D(rng.uniform(*cfg.pitch_deg))
    r_wc = world_from_cam(pitch, 0.0).numpy()
    hips = [INDEX["left_hip"], INDEX["right_hip"]]
    for _ in range(20):
        yaw = _D(rng.uniform(*cfg.yaw_deg))
        shape = sample_shape(model, rng, cfg.shape_std)
        params = model.zero_params(1).with_(
            global_orient=torch.tensor(_global_orient(pitch, yaw), dtype=torch.float32)[None],
            body_pose=sample_pose(model, pose_class, rng, cfg.pose_jitter_deg)[None],
            shape=torch.tensor(shape, dtype=torch.float32)[None])
        with torch.no_grad():
            out = model(params)
        verts0 = out.vertices[0].double().numpy()
        kp0 = out.keypoints[0].double().numpy()
        placed = _place(verts0, kp0[hips].mean(0), r_wc, cfg, rng)
        if placed is not None:
            break
    else:
        raise ValueError(f"could not place a {pose_class} body in view; widen SynthConfig ranges")
    transl, floor_y = placed
    params = params.with_(transl=torch.tensor(transl, dtype=torch.float32)[None])
    kp3d = kp0 + transl
    intr = cfg.intrinsics()
    kp2d = kp3d[:, :2] / kp3d[:, 2:] * cfg.focal_px + np.array([intr.cx, intr.cy])
    return SynthBody(pose_class=pose_class, params=params.detach(), vertices=verts0 + transl,
                     keypoints3d=kp3d, keypoints2d=kp2d, intrinsics=intr, pitch_rad=pitch, yaw_rad=yaw,
                     floor_y=floor_y, distance_m=float(np.linalg.norm(kp3d[hips].mean(0))),
                     height_m=standing_height_m(model, params.shape[0]))


def generate_bodies(model: BodyModel, n: int, seed: int, cfg: SynthConfig = SynthConfig(),
                    pose_classes: tuple[str, ...] = POSE_CLASSES) -> list[SynthBody]:
    """``n`` ground-truth bodies, cycling through ``pose_classes`` (balanced classes)."""
    rng = np.random.default_rng(seed)
    return [sample_body(model, pose_classes[i % len(pose_classes)], rng, cfg) for i in range(n)]


def _document(keypoints: np.ndarray, intr: Intrinsics, fmt: str) -> dict:
    """The project's detections document for one person ((23, 3) internal keypoints)."""
    if fmt not in ("body25", "coco17"):
        raise ValueError(f"keypoint_format must be 'body25' or 'coco17', got {fmt!r}")
    out = from_internal(keypoints, fmt)
    if fmt == "body25":  # neck and mid-hip: midpoints only where both ends are visible
        for j, (a, b) in ((1, ("left_shoulder", "right_shoulder")), (8, ("left_hip", "right_hip"))):
            ka, kb = keypoints[INDEX[a]], keypoints[INDEX[b]]
            out[j] = 0.0 if min(ka[2], kb[2]) == 0 else [*(0.5 * (ka[:2] + kb[:2])), min(ka[2], kb[2])]
    return {"image_size": [intr.width, intr.height],
            "camera": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy},
            "people": [{"format": fmt, "keypoints": out.round(3).tolist()}]}


def observe(body: SynthBody, noise: NoiseConfig, rng: np.random.Generator) -> SynthObservation:
    """Corrupt the body's true keypoints like a detector would (see :class:`NoiseConfig`)."""
    k = len(NAMES)
    uv = body.keypoints2d + rng.normal(scale=noise.noise_px, size=(k, 2))
    conf = rng.uniform(*noise.confidence, size=k)
    keypoints = np.concatenate([uv, conf[:, None]], axis=1)
    swapped: tuple[tuple[str, str], ...] = ()
    if rng.uniform() < noise.swap_probability:
        pair = SWAP_PAIRS[int(rng.integers(len(SWAP_PAIRS)))]
        ia, ib = INDEX[pair[0]], INDEX[pair[1]]
        keypoints[[ia, ib], :2] = keypoints[[ib, ia], :2]
        swapped = (pair,)
    drop = rng.uniform(size=k) < noise.drop_probability
    if drop.all():
        drop[int(rng.integers(k))] = False
    keypoints[drop] = 0.0
    dropped = tuple(int(i) for i in np.nonzero(drop)[0])
    return SynthObservation(keypoints=keypoints, dropped=dropped, swapped=swapped,
                            document=_document(keypoints, body.intrinsics, noise.keypoint_format))


# ---------------------------------------------------------------------------------------------
# Stratified sampler (issue 17): wide, stated capture conditions, one body per seed, each with
# the labels of the strata it belongs to. Independent of the draws above: ``SynthConfig`` and
# ``generate_bodies`` produce what they always did.
# ---------------------------------------------------------------------------------------------

#: Pose classes of the stratified sampler: :data:`POSE_CLASSES` plus ``walking``.
STRATIFIED_POSE_CLASSES: tuple[str, ...] = ("standing", "sitting", "crouching", "reaching", "walking")

#: Keypoints a table in front of the person hides (``legs`` occluded): knees, ankles and feet.
LEG_KEYPOINTS: tuple[str, ...] = tuple(f"{side}_{p}" for p in ("knee", "ankle", "big_toe", "small_toe", "heel")
                                       for side in ("left", "right"))

# Walking per backend, for a left swing: the bones (swing hip, swing knee, stance hip, stance
# knee) and, in the same order, the lower and upper xyz rotations (degrees, in the left side's
# axes; the right swing is the mirror image). Anny: x < 0 at the hip swings the thigh forward,
# x > 0 at the knee bends it (sitting is -90 / +90).
_WALK: dict[str, tuple[tuple[str, str, str, str], tuple[tuple[tuple[float, ...], tuple[float, ...]], ...]]] = {
    "anny": (("upperleg01.L", "lowerleg01.L", "upperleg01.R", "lowerleg01.R"),
             (((-45.0, -5.0, -5.0), (-20.0, 5.0, 5.0)),   # swing hip: thigh forward
              ((40.0, 0.0, 0.0), (75.0, 0.0, 0.0)),       # swing knee: bent, foot lifted
              ((0.0, -5.0, -5.0), (15.0, 5.0, 5.0)),      # stance hip: straight to slightly back
              ((0.0, 0.0, 0.0), (8.0, 0.0, 0.0)))),       # stance knee: nearly straight
}


@dataclass(frozen=True)
class StratifiedConfig:
    """The capture conditions of the stratified benchmark (issue 17). Angles in degrees, lengths
    in metres, sizes in px.

    Balanced by seed (so that any 15 consecutive seeds cover every pose class x size bin and
    every noise level equally, and 30 every camera stratum): ``pose_classes[seed % 5]``,
    ``size_bins_px[(seed // 5) % 3]``, ``noise_levels_px[seed % 3]``, camera given when
    ``(seed // 15) % 2 == 0``. Drawn from the seed's Generator: everything else.

    Attributes:
        pose_classes: see :data:`STRATIFIED_POSE_CLASSES` (walking: one foot off the floor).
        size_bins_px: (low, high) ranges of the person's height in the image (vertical extent of
            the projected mesh); a body's height is uniform in its bin.
        size_bin_names: one label per bin.
        image_sizes: (width, height) choices; a body draws one of those whose height is at least
            ``person_height / max_image_fraction``.
        max_image_fraction: the person's height at most this fraction of the image height.
        fov_deg: range of the horizontal field of view; f = (width / 2) / tan(fov / 2), square
            pixels, principal point at the image centre.
        camera_height_m: range of the camera height above the floor.
        distance_m: range of the camera-to-pelvis distance, a room's: a view that puts the
            person outside it is redrawn (so a person 80 px tall is seen in a small image or with
            a wide field of view, not 40 m away in a 4000 px image).
        pitch_deg: range of the camera pitch (positive = looking down).
        roll_deg: range of the camera roll.
        yaw_deg: range of the body's turn about world up (0 = facing the camera).
        azimuth_fraction: the body's direction from the optical axis within this fraction of the
            half horizontal field of view.
        noise_levels_px: Gaussian keypoint noise levels (standard deviation per coordinate, px).
        missing_keypoints: (low, high) inclusive range of the number of keypoints reported missing.
        swap_probability: chance that a body has one pair of :data:`SWAP_PAIRS` swapped.
        legs_occluded_probability: chance that :data:`LEG_KEYPOINTS` are all missing.
        confidence: range of the confidence of visible keypoints.
        pose_jitter_deg, shape_std: as in :class:`SynthConfig`.
        margin_px: every vertex projects this far inside the image.
        camera_tries: camera draws (height, pitch, roll, image, fov, azimuth) per pose before a
            new pose is drawn; pose_tries: poses before giving up. A draw that cannot show the
            person whole at its pixel height is redrawn, so the camera ranges are sampled
            conditionally on a feasible view (recorded per body).
        keypoint_format: "body25" or "coco17" (see :class:`NoiseConfig`).
    """

    pose_classes: tuple[str, ...] = STRATIFIED_POSE_CLASSES
    size_bins_px: tuple[tuple[float, float], ...] = ((80.0, 150.0), (150.0, 400.0), (400.0, 800.0))
    size_bin_names: tuple[str, ...] = ("<150px", "150-400px", ">400px")
    image_sizes: tuple[tuple[int, int], ...] = ((640, 480), (1280, 720), (1920, 1080), (2592, 1944),
                                                (4000, 3000))
    max_image_fraction: float = 0.85
    fov_deg: tuple[float, float] = (40.0, 90.0)
    camera_height_m: tuple[float, float] = (0.6, 2.2)
    distance_m: tuple[float, float] = (1.0, 12.0)
    pitch_deg: tuple[float, float] = (-5.0, 35.0)
    roll_deg: tuple[float, float] = (-8.0, 8.0)
    yaw_deg: tuple[float, float] = (-60.0, 60.0)
    azimuth_fraction: float = 0.8
    noise_levels_px: tuple[float, ...] = (0.0, 4.0, 8.0)
    missing_keypoints: tuple[int, int] = (0, 4)
    swap_probability: float = 0.3
    legs_occluded_probability: float = 0.25
    confidence: tuple[float, float] = (0.5, 1.0)
    pose_jitter_deg: float = 8.0
    shape_std: float = 1.0
    margin_px: float = 4.0
    camera_tries: int = 200
    pose_tries: int = 10
    keypoint_format: str = "body25"

    def stratum_labels(self) -> dict[str, tuple[str, ...]]:
        """Every dimension of :class:`Strata` -> its labels in table order."""
        return {"pose": self.pose_classes, "size": self.size_bin_names,
                "noise": tuple(f"{x:g}px" for x in self.noise_levels_px), "camera": ("given", "not given"),
                "legs": ("visible", "occluded"), "swap": ("none", "swapped"), "fov": FOV_BINS[1],
                "pitch": PITCH_BINS[1]}


#: Bins of the horizontal field of view and the pitch (degrees): upper edges of all but the last.
#: (inner edges, labels) of the binned strata (degrees), shared with the stratified scenes
FOV_BINS = ((55.0, 70.0), ("40-55deg", "55-70deg", "70-90deg"))
PITCH_BINS = ((10.0, 20.0), ("<10deg", "10-20deg", ">20deg"))


@dataclass(frozen=True)
class Strata:
    """The stratum labels of one stratified body (one per benchmark table)."""

    pose: str
    size: str
    noise: str
    camera: str  # "given" or "not given"
    legs: str  # "visible" or "occluded"
    swap: str  # "none" or "swapped"
    fov: str  # "40-55deg", "55-70deg", "70-90deg"
    pitch: str  # "<10deg", "10-20deg", ">20deg"

    def as_dict(self) -> dict[str, str]:
        return dict(self.__dict__)


#: Table order of :class:`Strata`'s dimensions.
STRATUM_DIMENSIONS: tuple[str, ...] = ("pose", "size", "noise", "camera", "legs", "swap", "fov", "pitch")


@dataclass(frozen=True)
class StratifiedBody:
    """One stratified draw: the ground truth, what the detector reports, and the conditions.

    Attributes:
        seed: the body's seed.
        body: ground truth (``body.intrinsics`` is the true camera even when not given).
        observation: the noisy keypoints and the detections document (without ``camera`` when
            the camera is not given).
        strata: the labels.
        roll_rad: camera roll (radians; ``body.pitch_rad`` is the pitch).
        camera_height_m: camera height above the floor (m).
        fov_deg: horizontal field of view (degrees).
        person_height_px: vertical extent of the projected mesh (px).
        camera_given: whether the document carries the intrinsics.
        legs_occluded: whether :data:`LEG_KEYPOINTS` are all reported missing.
    """

    seed: int
    body: SynthBody
    observation: SynthObservation
    strata: Strata
    roll_rad: float
    camera_height_m: float
    fov_deg: float
    person_height_px: float
    camera_given: bool
    legs_occluded: bool


def bin_label(value: float, bins: tuple[tuple[float, ...], tuple[str, ...]]) -> str:
    """The label of the bin (``(inner edges, labels)``, e.g. :data:`FOV_BINS`) ``value`` falls in."""
    edges, labels = bins
    return labels[int(np.searchsorted(np.asarray(edges), value, side="right"))]


def sample_stratified_pose(model: BodyModel, pose_class: str, rng: np.random.Generator,
                           jitter_deg: float = 8.0) -> torch.Tensor:
    """A random (NB, 3) body pose (radians) of a :data:`STRATIFIED_POSE_CLASSES` class within the
    joint limits. ``walking``: standing arms and trunk, the left or right thigh swung forward
    with its knee bent (that foot off the floor), the other leg straight."""
    if pose_class != "walking":
        return sample_pose(model, pose_class, rng, jitter_deg)
    if model.name not in _WALK:
        raise ValueError(f"no walking pose for backend {model.name!r}; known: {sorted(_WALK)}")
    pose = model.modes["standing"].clone().float()
    pose += torch.from_numpy(rng.normal(scale=_D(jitter_deg), size=tuple(pose.shape))).float()
    bones, ranges = _WALK[model.name]
    left_swings = bool(rng.integers(2))
    for bone, (lo, hi) in zip(bones, ranges):  # ranges in the left side's axes
        values = np.radians(rng.uniform(lo, hi))
        if not left_swings:  # the mirror image: the right leg swings
            bone = bone[:-2] + (".R" if bone.endswith(".L") else ".L")
        if bone.endswith(".R"):
            values = values * np.array([1.0, -1.0, -1.0])
        pose[model.free_bones.index(bone)] = torch.tensor(values, dtype=torch.float32)
    return _clamp_to_limits(model, pose)


def stratified_intrinsics(image_size: tuple[int, int], fov_deg: float) -> Intrinsics:
    """Square-pixel intrinsics of horizontal field of view ``fov_deg`` (degrees), principal point
    at the centre of an image of (width, height) px."""
    w, h = image_size
    return Intrinsics.centred(w, h, 0.5 * w / math.tan(0.5 * _D(fov_deg)))


def _project_np(points_cam: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(N, 3) camera-frame points -> (N, 2) px."""
    return points_cam[:, :2] / points_cam[:, 2:] * np.array([intr.fx, intr.fy]) + np.array([intr.cx, intr.cy])


def _offset_at(verts_w0: np.ndarray, pelvis_w0: np.ndarray, height_m: float, azimuth: float,
               radius: float) -> np.ndarray:
    """World translation (3,) putting the lowest vertex on the floor y = -height_m and the pelvis
    at horizontal distance ``radius`` (m) from the camera in direction ``azimuth`` (rad)."""
    return np.array([radius * math.sin(azimuth) - pelvis_w0[0], -height_m - verts_w0[:, 1].min(),
                     -radius * math.cos(azimuth) - pelvis_w0[2]])


def _pixel_height(verts_w: np.ndarray, r_wc: np.ndarray, intr: Intrinsics) -> float:
    """Vertical extent (px) of world-frame vertices (N, 3) seen by the camera; inf when a vertex
    is nearer than 0.3 m (in front) or behind the camera."""
    cam = verts_w @ r_wc  # rows: r_wc.T @ v
    if cam[:, 2].min() < 0.3:
        return math.inf
    v = _project_np(cam, intr)[:, 1]
    return float(v.max() - v.min())


def _place_at_pixel_height(verts_w0: np.ndarray, pelvis_w0: np.ndarray, r_wc: np.ndarray,
                           intr: Intrinsics, target_px: float, height_m: float, azimuth: float,
                           margin_px: float) -> np.ndarray | None:
    """The world translation (3,) at which the body, on the floor, is ``target_px`` tall in the
    image (bisection on the distance, on every 8th vertex), or None if it is not then fully in
    view (every vertex ``margin_px`` inside the image, at least 0.3 m in front)."""
    sub = verts_w0[::8]
    lo, hi = 0.05, 400.0
    if _pixel_height(sub + _offset_at(verts_w0, pelvis_w0, height_m, azimuth, hi), r_wc, intr) > target_px:
        return None
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        px = _pixel_height(sub + _offset_at(verts_w0, pelvis_w0, height_m, azimuth, mid), r_wc, intr)
        lo, hi = (mid, hi) if px > target_px else (lo, mid)
    offset = _offset_at(verts_w0, pelvis_w0, height_m, azimuth, hi)
    cam = (verts_w0 + offset) @ r_wc
    if cam[:, 2].min() < 0.3:
        return None
    uv = _project_np(cam, intr)
    if uv.min() < margin_px or uv[:, 0].max() > intr.width - margin_px or uv[:, 1].max() > intr.height - margin_px:
        return None
    return offset


def stratified_labels(seed: int, cfg: StratifiedConfig = StratifiedConfig()) -> tuple[str, int, float, bool]:
    """The balanced part of a body's strata: (pose class, size bin index, noise px, camera given);
    see :class:`StratifiedConfig`."""
    return (cfg.pose_classes[seed % len(cfg.pose_classes)], (seed // 5) % len(cfg.size_bins_px),
            cfg.noise_levels_px[seed % len(cfg.noise_levels_px)], (seed // 15) % 2 == 0)


def observe_stratified(body: SynthBody, noise_px: float, legs_occluded: bool, cfg: StratifiedConfig,
                       rng: np.random.Generator) -> SynthObservation:
    """A detector's report of ``body``: Gaussian noise of ``noise_px`` px per coordinate, a number
    of missing keypoints uniform in ``cfg.missing_keypoints`` (never a shoulder or a hip), one
    left/right pair of :data:`SWAP_PAIRS` swapped with ``cfg.swap_probability``, and every
    :data:`LEG_KEYPOINTS` missing when ``legs_occluded``. The document carries the true camera."""
    k = len(NAMES)
    uv = body.keypoints2d + rng.normal(scale=noise_px, size=(k, 2))
    conf = rng.uniform(*cfg.confidence, size=k)
    keypoints = np.concatenate([uv, conf[:, None]], axis=1)
    swapped: tuple[tuple[str, str], ...] = ()
    if rng.uniform() < cfg.swap_probability:
        pair = SWAP_PAIRS[int(rng.integers(len(SWAP_PAIRS)))]
        ia, ib = INDEX[pair[0]], INDEX[pair[1]]
        keypoints[[ia, ib], :2] = keypoints[[ib, ia], :2]
        swapped = (pair,)
    torso = {INDEX[n] for n in ("left_shoulder", "right_shoulder", "left_hip", "right_hip")}
    candidates = np.array([i for i in range(k) if i not in torso])
    n_missing = int(rng.integers(cfg.missing_keypoints[0], cfg.missing_keypoints[1] + 1))
    drop = np.zeros(k, dtype=bool)
    drop[rng.choice(candidates, size=n_missing, replace=False)] = True
    if legs_occluded:
        drop[[INDEX[n] for n in LEG_KEYPOINTS]] = True
    keypoints[drop] = 0.0
    dropped = tuple(int(i) for i in np.nonzero(drop)[0])
    return SynthObservation(keypoints=keypoints, dropped=dropped, swapped=swapped,
                            document=_document(keypoints, body.intrinsics, cfg.keypoint_format))


def _draw_view(cfg: StratifiedConfig, target_px: float, rng: np.random.Generator) -> tuple[Intrinsics, float, float, float, float]:
    """One camera draw: (intrinsics, horizontal fov deg, pitch rad, roll rad, height m), with an
    image size tall enough for a person ``target_px`` px tall."""
    sizes = [s for s in cfg.image_sizes if s[1] * cfg.max_image_fraction >= target_px]
    if not sizes:
        raise ValueError(f"no image size in {cfg.image_sizes} holds a person {target_px:.0f} px tall")
    size = sizes[int(rng.integers(len(sizes)))]
    fov = float(rng.uniform(*cfg.fov_deg))
    pitch, roll = _D(rng.uniform(*cfg.pitch_deg)), _D(rng.uniform(*cfg.roll_deg))
    return stratified_intrinsics(size, fov), fov, pitch, roll, float(rng.uniform(*cfg.camera_height_m))


def sample_stratified_body(model: BodyModel, seed: int, cfg: StratifiedConfig = StratifiedConfig()) -> StratifiedBody:
    """Draw the stratified body of ``seed`` (deterministic in the seed alone; see
    :class:`StratifiedConfig` for what is balanced and what is drawn).

    The body stands (or sits, crouches...) with its lowest vertex on a floor ``camera_height_m``
    below a camera pitched and rolled as drawn, is as tall in the image as its size bin says and
    is fully in view. Raises ValueError when no view is found within the tries.
    """
    pose_class, size_index, noise_px, camera_given = stratified_labels(seed, cfg)
    rng = np.random.default_rng([seed, 17])
    legs_occluded = bool(rng.uniform() < cfg.legs_occluded_probability)
    hips = [INDEX["left_hip"], INDEX["right_hip"]]
    flip = np.diag([1.0, -1.0, -1.0])
    bin_lo, bin_hi = cfg.size_bins_px[size_index]
    for _ in range(cfg.pose_tries):
        yaw = _D(rng.uniform(*cfg.yaw_deg))
        r_world = Rotation.from_rotvec([0.0, yaw, 0.0]).as_matrix() @ flip  # world from canonical
        shape = torch.tensor(sample_shape(model, rng, cfg.shape_std), dtype=torch.float32)[None]
        pose = sample_stratified_pose(model, pose_class, rng, cfg.pose_jitter_deg)[None]
        params = model.zero_params(1).with_(body_pose=pose, shape=shape)
        with torch.no_grad():
            out0 = model(params)
        verts_w0 = out0.vertices[0].double().numpy() @ r_world.T
        pelvis_w0 = out0.keypoints[0, hips].double().numpy().mean(0) @ r_world.T
        for _ in range(cfg.camera_tries):
            target = float(rng.uniform(bin_lo, bin_hi))
            intr, fov, pitch, roll, height = _draw_view(cfg, target, rng)
            r_wc = world_from_cam(pitch, roll).numpy()
            azimuth = _D(rng.uniform(-1.0, 1.0) * cfg.azimuth_fraction * 0.5 * fov)
            offset = _place_at_pixel_height(verts_w0, pelvis_w0, r_wc, intr, target, height, azimuth,
                                            cfg.margin_px)
            if offset is None or not (cfg.distance_m[0] <= np.linalg.norm(pelvis_w0 + offset) <= cfg.distance_m[1]):
                continue
            if bin_lo <= _pixel_height(verts_w0 + offset, r_wc, intr) < bin_hi:
                return _stratified_result(model, seed, cfg, params, r_world, r_wc, offset, verts_w0, intr,
                                          (pose_class, size_index, noise_px, camera_given, legs_occluded),
                                          (fov, pitch, roll, height, yaw), rng)
    raise ValueError(f"seed {seed}: could not place a {pose_class} body {bin_lo:.0f}-{bin_hi:.0f} px tall "
                     "in view; widen StratifiedConfig ranges")


def _stratified_result(model: BodyModel, seed: int, cfg: StratifiedConfig, params: BodyParams,
                       r_world: np.ndarray, r_wc: np.ndarray, offset_w: np.ndarray, verts_w0: np.ndarray,
                       intr: Intrinsics, labels: tuple, view: tuple, rng: np.random.Generator) -> StratifiedBody:
    """Pose the placed body in the camera frame (global orientation R = r_wc^T r_world, the
    translation absorbing the backend's rotation centre), observe it and label it."""
    pose_class, size_index, noise_px, camera_given, legs_occluded = labels
    fov, pitch, roll, height, yaw = view
    r_go = r_wc.T @ r_world
    params = params.with_(global_orient=torch.tensor(Rotation.from_matrix(r_go).as_rotvec(),
                                                     dtype=torch.float32)[None])
    target_cam = (verts_w0 + offset_w) @ r_wc
    with torch.no_grad():
        moved = model(params).vertices[0].double().numpy()
    params = params.with_(transl=torch.tensor((target_cam - moved).mean(0), dtype=torch.float32)[None])
    with torch.no_grad():
        out = model(params)
    verts = out.vertices[0].double().numpy()
    kp3d = out.keypoints[0].double().numpy()
    hips = [INDEX["left_hip"], INDEX["right_hip"]]
    body = SynthBody(pose_class=pose_class, params=params.detach(), vertices=verts, keypoints3d=kp3d,
                     keypoints2d=_project_np(kp3d, intr), intrinsics=intr, pitch_rad=pitch, yaw_rad=yaw,
                     floor_y=-height, distance_m=float(np.linalg.norm(kp3d[hips].mean(0))),
                     height_m=standing_height_m(model, params.shape[0]))
    obs = observe_stratified(body, noise_px, legs_occluded, cfg, rng)
    if not camera_given:
        obs = SynthObservation(obs.keypoints, obs.dropped, obs.swapped,
                               {k: v for k, v in obs.document.items() if k != "camera"})
    v = _project_np(verts, intr)[:, 1]
    person_px = float(v.max() - v.min())
    strata = Strata(pose=pose_class, size=cfg.size_bin_names[size_index], noise=f"{noise_px:g}px",
                    camera="given" if camera_given else "not given",
                    legs="occluded" if legs_occluded else "visible",
                    swap="swapped" if obs.swapped else "none",
                    fov=bin_label(fov, FOV_BINS),
                    pitch=bin_label(math.degrees(pitch), PITCH_BINS))
    return StratifiedBody(seed=seed, body=body, observation=obs, strata=strata, roll_rad=roll,
                          camera_height_m=height, fov_deg=fov, person_height_px=person_px,
                          camera_given=camera_given, legs_occluded=legs_occluded)


def generate_stratified(model: BodyModel, first_seed: int, n: int,
                        cfg: StratifiedConfig = StratifiedConfig()) -> list[StratifiedBody]:
    """The stratified bodies of seeds ``first_seed`` .. ``first_seed + n - 1``."""
    return [sample_stratified_body(model, s, cfg) for s in range(first_seed, first_seed + n)]
