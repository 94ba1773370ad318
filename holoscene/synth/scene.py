"""Synthetic whole scenes with ground truth: a room, furniture from the templates standing on
the floor with random sizes and yaws, and an Anny body that interacts with them (standing
beside a piece, sitting on a chair, sofa or bed, a hand resting on a table), seen by a camera
with random pitch, roll and height; plus the noisy detections a 2D detector would give (box
jitter, sometimes one box missing, keypoint noise).

Frames: world +y up with the camera at the origin (:mod:`holoscene.camera`); boxes as in
:mod:`holoscene.scene.boxes`. Everything is seeded by ``seed``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import torch
import trimesh
from scipy.spatial.transform import Rotation

from holoscene.body.keypoints import from_internal
from holoscene.body.model import BodyModel, BodyParams
from holoscene.camera import Intrinsics, world_from_cam
from holoscene.io import Detections, ObjectDetection, PersonDetection
from holoscene.metrics import body_object_penetration
from holoscene.scene.categories import CATEGORIES
from holoscene.scene.sdf import yaw_matrix
from holoscene.scene.templates import builtin_templates
from holoscene.synth.body import (
    FOV_BINS,
    PITCH_BINS,
    bin_label,
    sample_shape,
    stratified_intrinsics,
)

logger = logging.getLogger(__name__)

INTERACTIONS = ("stand", "sit", "hand_on_table")
#: the synthetic scenes' camera when none is drawn (``fov_deg`` None): f = the image diagonal, the
#: fixed scene benchmark's camera since its first tables (a reader's default for an unknown
#: camera is :data:`holoscene.camera.DEFAULT_FOCAL_PER_DIAGONAL`, which detections without a
#: camera get)
BENCHMARK_FOCAL_PER_DIAGONAL = 1.0
SEATS = ("chair", "sofa", "bed")
TABLES = ("table", "desk")
FURNITURE = ("chair", "sofa", "bed", "table", "desk", "cabinet", "night_stand", "bookshelf")


@dataclass(frozen=True)
class SynthSceneConfig:
    """Ranges of the random scenes (metres, radians, pixels)."""

    image_size: tuple[int, int] = (640, 480)
    pitch_range: tuple[float, float] = (math.radians(5), math.radians(25))
    roll_range: tuple[float, float] = (math.radians(-5), math.radians(5))
    height_range: tuple[float, float] = (1.1, 1.7)
    objects_range: tuple[int, int] = (2, 4)       #: furniture pieces (inclusive)
    size_jitter: float = 0.15                     #: sizes = prior x U(1 - j, 1 + j) per axis
    yaw_range: float = math.radians(60)           #: object yaw in [-r, r] (front toward camera)
    distance_range: tuple[float, float] = (2.6, 5.5)
    box_jitter: float = 0.03                      #: box corner noise, fraction of the box side
    drop_box_probability: float = 0.2             #: chance that one box is missing
    keypoint_noise_px: float = 3.0
    max_gt_penetration_m: float = 0.01  #: exact mesh depth; the check sees convex parts, a few mm more
    attempts: int = 40
    #: horizontal field of view (degrees) of the true camera: f = (width / 2) / tan(fov / 2),
    #: square pixels, principal point centred; None: f = :data:`BENCHMARK_FOCAL_PER_DIAGONAL` x
    #: the image diagonal (43.6 degrees at 640 x 480)
    fov_deg: float | None = None
    #: the detections carry the true camera; False: none (``camera_given`` False and the
    #: intrinsics a reader assumes without one, ``Intrinsics.default_for_image``), as a photo
    #: without calibration gives them
    camera_given: bool = True
    #: refuse a seat that leaves a sitter's lowest sole point more than this above the floor
    #: (metres; a seat too high for the legs even with the toes down); None: keep it (the scene
    #: benchmark's draws). The check's support band is 10 mm: a sitter whose feet hang above it
    #: rests on its seat alone and tips (5 of the 20 stratified tuning sitters at 12-22 mm)
    max_sole_gap_m: float | None = None
    #: what the body may sit on, rest a hand on, and what else stands in the room
    seats: tuple[str, ...] = SEATS
    tables: tuple[str, ...] = TABLES
    furniture: tuple[str, ...] = FURNITURE

    def intrinsics(self) -> Intrinsics:
        """The true camera of a scene drawn with this configuration."""
        if self.fov_deg is None:
            return Intrinsics.centred(*self.image_size, BENCHMARK_FOCAL_PER_DIAGONAL * math.hypot(*self.image_size))
        return stratified_intrinsics(self.image_size, self.fov_deg)


@dataclass(frozen=True)
class SynthObject:
    """One ground-truth object: box (world) and its true image box (clipped to the image)."""

    category: str
    template: str
    centre: np.ndarray
    size: np.ndarray
    yaw: float
    bbox: np.ndarray


@dataclass(frozen=True)
class SynthScene:
    """A scene, its ground truth and its detections.

    Attributes:
        detection_object: for each detected object (in ``detections.objects`` order) the index of
            its ground-truth object.
        body_vertices_cam: (V, 3) ground-truth body (camera frame); body_keypoints_cam (23, 3).
    """

    seed: int
    interaction: str
    intrinsics: Intrinsics
    pitch: float
    roll: float
    floor_y: float
    objects: tuple[SynthObject, ...]
    body_params: BodyParams
    body_vertices_cam: np.ndarray
    body_keypoints_cam: np.ndarray
    detections: Detections
    detection_object: tuple[int, ...]


def placed_mesh(template_name: str, centre: np.ndarray, size: np.ndarray, yaw: float) -> trimesh.Trimesh:
    """The named built-in template placed by a world box, as a trimesh."""
    category = template_name.split("/")[0]
    template = next(t for t in builtin_templates(category) if t.name == template_name)
    rot = yaw_matrix(torch.tensor(float(yaw), dtype=torch.float64)).numpy()
    return trimesh.Trimesh(template.vertices * size @ rot.T + centre, template.faces, process=False)


def _cam(points_world: np.ndarray, pitch: float, roll: float) -> np.ndarray:
    return points_world @ world_from_cam(pitch, roll).numpy()


def _image_box(points_world: np.ndarray, pitch: float, roll: float, intr: Intrinsics) -> np.ndarray | None:
    """Clipped image box of world points, or None when it is mostly out of view."""
    cam = _cam(points_world, pitch, roll)
    if np.any(cam[:, 2] < 0.3):
        return None
    u = intr.fx * cam[:, 0] / cam[:, 2] + intr.cx
    v = intr.fy * cam[:, 1] / cam[:, 2] + intr.cy
    raw = np.array([u.min(), v.min(), u.max(), v.max()])
    box = np.clip(raw, 0, [intr.width, intr.height, intr.width, intr.height])
    full = (raw[2] - raw[0]) * (raw[3] - raw[1])
    if full <= 0 or (box[2] - box[0]) * (box[3] - box[1]) < 0.6 * full:
        return None
    return box


def _floor_rect_overlap(a: tuple[np.ndarray, np.ndarray, float], b: tuple[np.ndarray, np.ndarray, float],
                        gap: float) -> bool:
    from holoscene.metrics import iou_3d

    grown = (a[0], a[1] + 2 * gap, a[2])
    return iou_3d((np.array([grown[0][0], 0, grown[0][2]]), np.array([grown[1][0], 1, grown[1][2]]), grown[2]),
                  (np.array([b[0][0], 0, b[0][2]]), np.array([b[1][0], 1, b[1][2]]), b[2])) > 0


def _sample_objects(rng: np.random.Generator, n: int, categories: list[str], floor_y: float,
                    pitch: float, roll: float, intr: Intrinsics, config: SynthSceneConfig,
                    avoid: list[tuple[np.ndarray, np.ndarray, float]] = ()) -> list[SynthObject]:
    """Up to ``n`` objects on the floor, in view, not overlapping each other or ``avoid`` boxes."""
    objects: list[SynthObject] = []
    half_fov = math.atan(intr.width / 2 / intr.fx)
    for category in categories[:n]:
        for _ in range(config.attempts):
            size = np.array(CATEGORIES[category].size_prior) * rng.uniform(1 - config.size_jitter,
                                                                          1 + config.size_jitter, 3)
            dist = rng.uniform(*config.distance_range)
            azimuth = rng.uniform(-0.75, 0.75) * half_fov
            centre = np.array([dist * math.sin(azimuth), floor_y + size[1] / 2, -dist * math.cos(azimuth)])
            yaw = float(rng.uniform(-config.yaw_range, config.yaw_range) - azimuth)
            taken = [(o.centre, o.size, o.yaw) for o in objects] + list(avoid)
            if any(_floor_rect_overlap((centre, size, yaw), b, 0.1) for b in taken):
                continue
            template = builtin_templates(category)[int(rng.integers(len(builtin_templates(category))))]
            mesh = placed_mesh(template.name, centre, size, yaw)
            box = _image_box(np.asarray(mesh.vertices), pitch, roll, intr)
            if box is None:
                continue
            objects.append(SynthObject(category, template.name, centre, size, yaw, box))
            break
    return objects


_FLIP = np.diag([1.0, -1.0, -1.0])


class _Poser:
    """Poses one body (fixed shape) upright in the world with a yaw; returns world vertices."""

    def __init__(self, model: BodyModel, shape: torch.Tensor, pitch: float, roll: float) -> None:
        self.model, self.shape, self.pitch, self.roll = model, shape, pitch, roll
        self.rwc = world_from_cam(pitch, roll).numpy()
        self.regions = {r: model.region_vertex_ids(r).numpy() for r in ("soles", "seat", "hands", "back")}

    def params(self, pose: torch.Tensor, yaw: float, shift_world: np.ndarray) -> BodyParams:
        rot = self.rwc.T @ yaw_matrix(torch.tensor(yaw, dtype=torch.float64)).numpy() @ _FLIP
        rotvec = Rotation.from_matrix(rot).as_rotvec()
        return BodyParams(global_orient=torch.tensor(rotvec[None], dtype=torch.float32),
                          transl=torch.tensor((self.rwc.T @ shift_world)[None], dtype=torch.float32),
                          body_pose=pose[None].clone(), shape=self.shape[None].clone())

    def world(self, pose: torch.Tensor, yaw: float, shift_world: np.ndarray | None = None) -> np.ndarray:
        shift = np.zeros(3) if shift_world is None else shift_world
        with torch.no_grad():
            out = self.model(self.params(pose, yaw, shift))
        return out.vertices[0].double().numpy() @ self.rwc.T


def _bisect(f, lo: float, hi: float, iterations: int = 10) -> float:
    """Root of an increasing function on [lo, hi] (clamped to the ends)."""
    if f(lo) >= 0:
        return lo
    if f(hi) <= 0:
        return hi
    for _ in range(iterations):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return (lo + hi) / 2


def _surface_height(mesh: trimesh.Trimesh, x: float, z: float) -> float | None:
    """Height of the first surface hit by a ray cast straight down at world (x, z)."""
    top = float(mesh.bounds[1][1]) + 1.0
    hits, _, _ = mesh.ray.intersects_location([[x, top, z]], [[0.0, -1.0, 0.0]])
    return float(hits[:, 1].max()) if len(hits) else None


def _pose_with(model: BodyModel, base: str, changes: dict[str, tuple[int, float]]) -> torch.Tensor:
    pose = model.modes[base].clone()
    for bone, (axis, value) in changes.items():
        pose[model.free_bones.index(bone), axis] = value
    return pose


def seat_on_surface(poser: _Poser, seat_xz: np.ndarray, seat_y: float, yaw: float,
                    floor_y: float) -> tuple[torch.Tensor, np.ndarray, np.ndarray]:
    """Seat the posed body with its seat region centred on world ``seat_xz`` (2,) (x, z) at the
    height ``seat_y`` (m), turned by ``yaw``, and bend the legs until the soles reach the floor.

    The knees bend so that the shins stand upright (or, when the soles would go through the
    floor, open up to 145 degrees); when the seat is too high for the legs the feet point down
    (up to 50 degrees), as a short person on a high chair reaches the floor with the toes.
    Returns the pose (free bones x 3), the world shift (3,) that puts it on the seat and the
    shifted world vertices (V, 3). Used by the synthetic scenes and the rendered benchmark.
    """
    model = poser.model
    max_knee, max_foot = math.radians(145), math.radians(50)

    def placed(knee: float, foot: float = 0.0) -> tuple[torch.Tensor, np.ndarray, np.ndarray]:
        """The pose, its shift onto the seat and the shifted world vertices (one forward pass:
        a shift of the body is a shift of its vertices)."""
        pose = _pose_with(model, "sitting", {"lowerleg01.L": (0, knee), "lowerleg01.R": (0, knee),
                                             "foot.L": (0, foot), "foot.R": (0, foot)})
        verts = poser.world(pose, yaw)
        seat = verts[poser.regions["seat"]]
        shift = np.array([seat_xz[0] - seat[:, 0].mean(), seat_y + 0.005 - seat[:, 1].min(),
                          seat_xz[1] - seat[:, 2].mean()])
        return pose, shift, verts + shift

    def sole_gap(knee: float, foot: float = 0.0) -> float:
        return float(placed(knee, foot)[2][poser.regions["soles"], 1].min() - floor_y)

    knee, foot = math.radians(90), 0.0
    gap = sole_gap(knee)
    if gap < 0:
        knee = _bisect(sole_gap, knee, max_knee)
    elif gap > 0:  # toes down (plantar flexion lowers the soles)
        foot = _bisect(lambda a: -sole_gap(knee, a), 0.0, max_foot)
    return placed(knee, foot)


def _place_sitting(poser: _Poser, obj: SynthObject, floor_y: float,
                   max_sole_gap_m: float | None = None) -> tuple[torch.Tensor, float, np.ndarray] | None:
    """Seat the body on the object's seat, facing its front, feet on the floor
    (:func:`seat_on_surface`). Only a seat higher than the legs with the toes down leaves the
    feet in the air (benchmark seeds 0-29: two of the ten sitters, by 3.1 and 3.5 cm; with flat
    feet all ten hung 6.6-15 cm above the floor); with ``max_sole_gap_m`` such a seat is refused
    (None) when the lowest sole point stays more than that above the floor.
    """
    mesh = placed_mesh(obj.template, obj.centre, obj.size, obj.yaw)
    rot = yaw_matrix(torch.tensor(obj.yaw, dtype=torch.float64)).numpy()
    seat_local = np.array([0.0, 0.0, 0.15 * obj.size[2]])
    seat_xz = obj.centre + rot @ seat_local
    seat_y = _surface_height(mesh, seat_xz[0], seat_xz[2])
    if seat_y is None:
        return None
    pose, shift, _ = seat_on_surface(poser, seat_xz[[0, 2]], seat_y, obj.yaw, floor_y)
    verts = poser.world(pose, obj.yaw, shift)  # the model's own shift, as the scene uses
    low = verts[:, 1].min()
    if low < floor_y:
        shift[1] += floor_y - low
    elif max_sole_gap_m is not None and verts[poser.regions["soles"], 1].min() - floor_y > max_sole_gap_m:
        return None
    return pose, obj.yaw, shift


def _place_standing(poser: _Poser, obj: SynthObject, floor_y: float, rng: np.random.Generator,
                    hand_on_top: bool) -> tuple[torch.Tensor, float, np.ndarray]:
    """Stand beside the object (left or right side); with ``hand_on_top`` the right hand rests on it."""
    side = 1.0 if hand_on_top else float(rng.choice([-1.0, 1.0]))
    rot = yaw_matrix(torch.tensor(obj.yaw, dtype=torch.float64)).numpy()
    model = poser.model
    if hand_on_top:
        yaw = obj.yaw - math.pi / 2  # body at the object's +x side, facing it, right arm forward
        top = obj.centre[1] + obj.size[1] / 2

        def hand_gap(alpha: float) -> float:
            pose = _pose_with(model, "standing", {"upperarm01.R": (0, -alpha)})
            verts = poser.world(pose, yaw)
            return float(verts[poser.regions["hands"], 1].min() - verts[poser.regions["soles"], 1].min()
                         - (top - floor_y) - 0.004)

        alpha = _bisect(hand_gap, 0.0, 1.3)
        pose = _pose_with(model, "standing", {"upperarm01.R": (0, -alpha)})
    else:
        yaw = float(obj.yaw + rng.uniform(-0.6, 0.6))
        pose = model.modes["standing"]
    verts = poser.world(pose, yaw)
    soles = verts[poser.regions["soles"]]
    if hand_on_top:
        hand = verts[poser.regions["hands"]]
        target = obj.centre + rot @ np.array([0.5 * obj.size[0] - 0.08, 0.0, 0.0])
        ref = hand[hand[:, 1] < hand[:, 1].min() + 0.03].mean(axis=0)
    else:
        gap = rng.uniform(0.1, 0.35)
        target = obj.centre + rot @ np.array([side * (0.5 * obj.size[0] + gap + 0.25), 0.0, 0.1 * obj.size[2]])
        ref = soles.mean(axis=0)
    shift = np.array([target[0] - ref[0], floor_y - soles[:, 1].min(), target[2] - ref[2]])
    return pose, yaw, shift


def _detections(rng: np.random.Generator, objects: list[SynthObject], keypoints_cam: np.ndarray,
                intr: Intrinsics, config: SynthSceneConfig) -> tuple[Detections, tuple[int, ...]]:
    keep = list(range(len(objects)))
    if len(keep) > 1 and rng.random() < config.drop_box_probability:
        keep.pop(int(rng.integers(len(keep))))
    dets = []
    for i in keep:
        box = objects[i].bbox
        w, h = box[2] - box[0], box[3] - box[1]
        noisy = box + rng.normal(0, config.box_jitter, 4) * np.array([w, h, w, h])
        noisy = np.clip(noisy, 0, [intr.width, intr.height] * 2)
        if noisy[2] - noisy[0] < 2 or noisy[3] - noisy[1] < 2:
            noisy = box
        dets.append(ObjectDetection(objects[i].category, tuple(float(v) for v in noisy), 0.9))
    uv = keypoints_cam[:, :2] / keypoints_cam[:, 2:3] * [intr.fx, intr.fy] + [intr.cx, intr.cy]
    uv = uv + rng.normal(0, config.keypoint_noise_px, uv.shape)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < intr.width) & (uv[:, 1] >= 0) & (uv[:, 1] < intr.height)
    kps = np.concatenate([uv, inside[:, None].astype(float)], axis=1)
    person = PersonDetection(kps, "body25")
    if not config.camera_given:
        return (Detections(Intrinsics.default_for_image(intr.width, intr.height), (person,), tuple(dets),
                           camera_given=False), tuple(keep))
    return Detections(intr, (person,), tuple(dets), camera_given=True), tuple(keep)


def _try_scene(rng: np.random.Generator, model: BodyModel, interaction: str, config: SynthSceneConfig,
               intr: Intrinsics) -> tuple | None:
    pitch, roll = rng.uniform(*config.pitch_range), rng.uniform(*config.roll_range)
    floor_y = -rng.uniform(*config.height_range)
    first = {"sit": config.seats, "hand_on_table": config.tables, "stand": config.furniture}[interaction]
    n = int(rng.integers(config.objects_range[0], config.objects_range[1] + 1))
    categories = [str(rng.choice(first))] + [str(rng.choice(config.furniture)) for _ in range(n - 1)]
    anchor = _sample_objects(rng, 1, categories, floor_y, pitch, roll, intr, config)
    if not anchor:
        return None
    shape = torch.tensor(sample_shape(model, rng), dtype=torch.float32)  # adults, as the body benchmark
    poser = _Poser(model, shape, pitch, roll)
    if interaction == "sit":
        placed = _place_sitting(poser, anchor[0], floor_y, config.max_sole_gap_m)
        if placed is None:
            return None
    else:
        placed = _place_standing(poser, anchor[0], floor_y, rng, interaction == "hand_on_table")
    pose, yaw, shift = placed
    params = poser.params(pose, yaw, shift)
    with torch.no_grad():
        out = model(params)
    verts_cam, kps_cam = out.vertices[0].double().numpy(), out.keypoints[0].double().numpy()
    verts_w = verts_cam @ poser.rwc.T
    if np.any(kps_cam[:, 2] < 0.5):
        return None
    u = intr.fx * kps_cam[:, 0] / kps_cam[:, 2] + intr.cx
    v = intr.fy * kps_cam[:, 1] / kps_cam[:, 2] + intr.cy
    if np.any((u < 5) | (u > intr.width - 5) | (v < 5) | (v > intr.height - 5)):
        return None  # the whole body in view: a cut-off person is a different benchmark
    body_box = (verts_w.mean(0), np.ptp(verts_w, axis=0), 0.0)
    others = _sample_objects(rng, len(categories) - 1, categories[1:], floor_y, pitch, roll, intr, config,
                             avoid=[body_box] + [(o.centre, o.size, o.yaw) for o in anchor])
    objects = anchor + others
    meshes = [placed_mesh(o.template, o.centre, o.size, o.yaw) for o in objects]
    depth, _ = body_object_penetration(verts_w, meshes)
    if depth > config.max_gt_penetration_m:
        return None
    return pitch, roll, floor_y, objects, params, verts_cam, kps_cam


def make_scene(seed: int, model: BodyModel, config: SynthSceneConfig = SynthSceneConfig(),
               interaction: str | None = None) -> SynthScene:
    """A random scene with ground truth and noisy detections (deterministic in ``seed``).

    Args:
        seed: random seed. model: the body model (Anny). interaction: one of
            :data:`INTERACTIONS`, or None to pick by ``seed`` (round robin).
    """
    rng = np.random.default_rng(seed)
    interaction = interaction or INTERACTIONS[seed % len(INTERACTIONS)]
    if interaction not in INTERACTIONS:
        raise ValueError(f"interaction must be one of {INTERACTIONS}, got {interaction!r}")
    scene = _draw_scene(rng, seed, model, interaction, config)
    if scene is None:
        raise RuntimeError(f"no valid {interaction} scene in {config.attempts} attempts (seed {seed})")
    return scene


def _draw_scene(rng: np.random.Generator, seed: int, model: BodyModel, interaction: str,
                config: SynthSceneConfig) -> SynthScene | None:
    """Up to ``config.attempts`` tries of one scene from ``rng``; None when none is valid."""
    intr = config.intrinsics()
    for _ in range(config.attempts):
        found = _try_scene(rng, model, interaction, config, intr)
        if found is None:
            continue
        pitch, roll, floor_y, objects, params, verts_cam, kps_cam = found
        detections, keep = _detections(rng, objects, kps_cam, intr, config)
        return SynthScene(seed, interaction, intr, float(pitch), float(roll), float(floor_y), tuple(objects),
                          params.detach(), verts_cam, kps_cam, detections, keep)
    return None


#: the stratified benchmark's rooms: (what a body sits on, rests a hand on, what stands in it)
ROOMS: dict[str, tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {
    "dining": (("chair",), ("table",), ("chair", "table", "cabinet")),
    "living": (("sofa", "chair"), ("table",), ("sofa", "chair", "table", "cabinet", "bookshelf")),
    "office": (("chair",), ("desk",), ("desk", "chair", "bookshelf", "cabinet")),
    "bedroom": (("bed", "chair"), ("desk",), ("bed", "night_stand", "cabinet", "chair", "desk")),
}


@dataclass(frozen=True)
class StratifiedSceneConfig:
    """Capture conditions of the stratified scene benchmark (issue 17). Angles in degrees,
    lengths in metres, sizes in px.

    Set by the seed (so that any 9 consecutive seeds hold every interaction at every camera
    height): the interaction ``interactions[seed % 3]``, the camera height bin
    ``camera_height_bins_m[(seed // 3) % 3]`` (the height uniform in it), the camera given in
    the detections when ``(seed // 9) % 2 == 0`` (else none: the reader's default focal length).
    Drawn from the seed's own Generator: the room (its seats, tables and furniture,
    :data:`ROOMS`), the pitch, roll, horizontal field of view, image size, keypoint noise and
    number of objects, the camera redrawn (``camera_tries`` times, ``scene_attempts`` scenes
    each) while no valid scene exists with it (a low camera looking up sees no floor behind a
    table), so those ranges are sampled conditionally on a
    feasible scene; :class:`StratifiedScene` records what was drawn.
    """

    interactions: tuple[str, ...] = INTERACTIONS
    rooms: tuple[str, ...] = ("dining", "living", "office", "bedroom")
    camera_height_bins_m: tuple[tuple[float, float], ...] = ((0.6, 1.1), (1.1, 1.7), (1.7, 2.2))
    pitch_deg: tuple[float, float] = (-5.0, 35.0)
    roll_deg: tuple[float, float] = (-8.0, 8.0)
    fov_deg: tuple[float, float] = (40.0, 90.0)
    image_sizes: tuple[tuple[int, int], ...] = ((640, 480), (1280, 720), (1920, 1080))
    noise_levels_px: tuple[float, ...] = (0.0, 4.0, 8.0)
    objects_range: tuple[int, int] = (1, 5)
    camera_tries: int = 30
    scene_attempts: int = 8
    #: see :attr:`SynthSceneConfig.max_sole_gap_m`: the ground truth must pass the check
    max_sole_gap_m: float | None = 0.005

    def stratum_labels(self) -> dict[str, tuple[str, ...]]:
        """Every dimension of :attr:`StratifiedScene.strata` and its labels, in order."""
        return {"interaction": self.interactions, "room": self.rooms,
                "camera height": tuple(f"{lo:.1f}-{hi:.1f}m" for lo, hi in self.camera_height_bins_m),
                "camera": ("given", "not given"), "pitch": PITCH_BINS[1], "roll": ROLL_BINS[1],
                "fov": FOV_BINS[1], "noise": tuple(f"{n:g}px" for n in self.noise_levels_px),
                "image": tuple(f"{w}x{h}" for w, h in self.image_sizes), "objects": OBJECT_BINS[1]}


#: (inner edges, labels) of the binned strata beside the body benchmark's FOV_BINS and
#: PITCH_BINS (degrees; objects: count)
ROLL_BINS = ((3.0,), ("|roll|<3deg", "|roll|>=3deg"))
OBJECT_BINS = ((2.5,), ("1-2", "3-5"))


@dataclass(frozen=True)
class StratifiedScene:
    """One stratified scene: the scene (as :func:`make_scene` gives it) and its strata labels
    (dimension -> label; the drawn values are in the scene itself)."""

    scene: SynthScene
    strata: dict[str, str]


def stratified_scene_labels(seed: int, cfg: StratifiedSceneConfig = StratifiedSceneConfig()) -> tuple[str, int, bool]:
    """(interaction, camera height bin index, camera given) of ``seed``."""
    return (cfg.interactions[seed % len(cfg.interactions)], (seed // 3) % len(cfg.camera_height_bins_m),
            (seed // 9) % 2 == 0)


def sample_stratified_scene(seed: int, model: BodyModel,
                            cfg: StratifiedSceneConfig = StratifiedSceneConfig()) -> StratifiedScene:
    """The stratified benchmark's scene of ``seed`` (deterministic; see
    :class:`StratifiedSceneConfig`). Raises RuntimeError when no valid scene was found."""
    interaction, height_bin, given = stratified_scene_labels(seed, cfg)
    rng = np.random.default_rng([seed, 17])  # not make_scene's stream of the same seed
    room = cfg.rooms[int(rng.integers(len(cfg.rooms)))]
    seats, tables, furniture = ROOMS[room]
    lo, hi = cfg.camera_height_bins_m[height_bin]
    for _ in range(cfg.camera_tries):
        pitch = math.radians(rng.uniform(*cfg.pitch_deg))
        roll = math.radians(rng.uniform(*cfg.roll_deg))
        fov = rng.uniform(*cfg.fov_deg)
        size = cfg.image_sizes[int(rng.integers(len(cfg.image_sizes)))]
        noise = float(cfg.noise_levels_px[int(rng.integers(len(cfg.noise_levels_px)))])
        config = SynthSceneConfig(image_size=size, pitch_range=(pitch, pitch), roll_range=(roll, roll),
                                  height_range=(lo, hi), objects_range=cfg.objects_range, keypoint_noise_px=noise,
                                  attempts=cfg.scene_attempts, fov_deg=fov, camera_given=given,
                                  max_sole_gap_m=cfg.max_sole_gap_m,
                                  seats=seats, tables=tables, furniture=furniture)
        scene = _draw_scene(rng, seed, model, interaction, config)
        if scene is None:
            continue
        strata = {"interaction": interaction, "room": room,
                  "camera height": f"{lo:.1f}-{hi:.1f}m", "camera": "given" if given else "not given",
                  "pitch": bin_label(math.degrees(pitch), PITCH_BINS),
                  "roll": bin_label(abs(math.degrees(roll)), ROLL_BINS),
                  "fov": bin_label(fov, FOV_BINS), "noise": f"{noise:g}px", "image": f"{size[0]}x{size[1]}",
                  "objects": bin_label(len(scene.objects), OBJECT_BINS)}
        return StratifiedScene(scene, strata)
    raise RuntimeError(f"no valid stratified scene in {cfg.camera_tries} camera draws (seed {seed})")


def detections_to_json(detections: Detections) -> dict:
    """The project's detections document (see :mod:`holoscene.io`) for synthetic detections."""
    intr = detections.intrinsics
    doc = {"image_size": [intr.width, intr.height],
           "people": [{"format": "body25", "keypoints": from_internal(p.keypoints, "body25").tolist()}
                      for p in detections.people],
           "objects": [{"category": o.category, "bbox": list(o.bbox), "score": o.score} for o in detections.objects]}
    if detections.camera_given:
        doc["camera"] = {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy}
    if detections.camera_tilt is not None:
        t = detections.camera_tilt
        doc["camera_tilt"] = {"pitch": t.pitch, "roll": t.roll, "sigma": t.sigma}
    return doc
