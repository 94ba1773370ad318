"""Body keypoints with MediaPipe's BlazePose models (33 landmarks per person), run with TFLite.

Two stages, as in MediaPipe's pose graphs (the pre- and post-processing is written here from
their published parameters):

1. ``pose_detection.tflite`` on the letterboxed image (224 x 224, values in [-1, 1]): an SSD with
   2,254 anchors giving a face box and 4 alignment points per person (0 mid-hip, 1 a point whose
   distance from the hip gives the body's size and whose direction gives its rotation). Weighted
   NMS merges the overlapping detections.
2. ``pose_landmark_{lite,full,heavy}.tflite`` on a rotated square crop around each detection
   (256 x 256, values in [0, 1]; side = 2.5 x the hip-to-point distance, rotated so the body is
   upright): 39 landmarks (33 body + 2 auxiliary + 4 unused) with visibility and presence logits,
   a pose-presence score and a 64 x 64 heatmap per landmark used to refine the positions.

Unlike MediaPipe's single-person solution, every detection above the threshold is kept, so
several people come out when the detector sees several faces. Output keypoints are image pixels
(continuous coordinates, see :mod:`holoscene.detect.crop`), order ``MEDIAPIPE33_NAMES``.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from holoscene.detect.coco import CocoConfig, CocoScores, coco_boxes, run_nanodet
from holoscene.detect.crop import (
    apply_matrix,
    downscale,
    letterbox_matrix,
    rotated_square_matrix,
    warp,
)
from holoscene.detect.multipose import MovenetPerson, MultiposeConfig, detect_multipose
from holoscene.detect.runtime import load_model
from holoscene.detect.ssd import (
    AnchorSpec,
    BoxCoding,
    decode_boxes,
    iou_one_to_many,
    sigmoid,
    ssd_anchors,
    weighted_nms,
)

DETECTOR_SIZE = 224
LANDMARK_SIZE = 256
NUM_LANDMARKS = 33
DETECTOR_ANCHORS = AnchorSpec(input_size=(224, 224), min_scale=0.1484375, max_scale=0.75,
                              strides=(8, 16, 32, 32, 32), fixed_anchor_size=True)
DETECTOR_CODING = BoxCoding(scale=(224.0, 224.0, 224.0, 224.0), num_keypoints=4)
#: ROI side = ROI_SCALE * |alignment point 1 - alignment point 0| (MediaPipe: 2 x, then 1.25 x).
ROI_SCALE = 2.5
LANDMARK_MODELS = {"lite": "pose_landmark_lite.tflite", "full": "pose_landmark_full.tflite",
                   "heavy": "pose_landmark_heavy.tflite"}

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FusionConfig:
    """How BlazePose and MoveNet multipose decide together who stands in the photo.

    A person is kept when two cues agree, or when one cue alone is strong:

    1. a BlazePose person and a MoveNet person *agree* when their keypoint boxes overlap by
       ``match_iou`` or more, or their shared keypoints lie within ``match_distance`` of the
       MoveNet keypoint box's longer side on average; the pair stands when MoveNet's score is
       ``agree_movenet_score`` or more (BlazePose's own thresholds of :class:`PoseConfig` apply);
    2. a BlazePose person no MoveNet person agrees with stands alone when its pose-presence score
       is ``alone_blazepose_score`` or more;
    3. a MoveNet person no BlazePose person agrees with, of score ``crop_movenet_score`` or more,
       gets BlazePose's landmark model run on a crop around it (:func:`region_from_movenet`);
       when that finds a pose (presence >= ``PoseConfig.min_presence_score``) whose keypoints
       agree with MoveNet's (``match_distance``), the person stands with BlazePose's 33 keypoints;
    4. otherwise it stands with MoveNet's 17 keypoints alone when its score is
       ``alone_movenet_score`` or more;
    5. a NanoDet (COCO) person box of score ``coco_person.min_score`` or more where no person of
       1-4 stands (keypoint-box IoU over ``box_iou``) gets BlazePose's landmark model on an
       upright square crop around it (``box_crop_scale`` x its longer side); the person stands
       when that finds a pose whose keypoint box lies ``box_inside`` inside the box and overlaps
       it by ``box_iou`` or more: the people cut by the border or half hidden, whom neither
       BlazePose's detector nor MoveNet saw (on the 24 committed renders 21 -> 23 of 28 found,
       no false person more; box score 0.2-0.3 tie there, 0.4 finds one fewer).

    The defaults were chosen on the 24 committed rendered scenes (tests/data/rendered: 21 of 28
    people found, 1 false person, against BlazePose alone's 10 and 2; many settings tie there).
    ``agree_movenet_score`` 0.3 would score one false person fewer on that set, but that person
    is real (scene 00022: legs hidden by a desk, which the box-overlap count takes for a false
    person), so 0.15 was kept. MoveNet's input side 256 did as well as 320 or 384 (20-21 found).
    docs/benchmarks.md has the held-out figures.

    Attributes:
        movenet: MoveNet's own settings (its ``min_score`` bounds every score here from below).
        match_iou, match_distance: the agreement tests of 1 and 3 (IoU; fraction of the side).
        min_keypoint_score: a MoveNet keypoint counts (boxes, agreement, crops) from this score.
        coco_person: NanoDet's person boxes of rule 5 (its ``labels``: "person"), None: off.
        box_iou, box_inside, box_crop_scale: rule 5's tests and crop (see above).
    """

    movenet: MultiposeConfig = field(default_factory=MultiposeConfig)
    match_iou: float = 0.4
    match_distance: float = 0.15
    agree_movenet_score: float = 0.15
    alone_blazepose_score: float = 0.95
    crop_movenet_score: float = 0.2
    alone_movenet_score: float = 0.5
    min_keypoint_score: float = 0.2
    coco_person: CocoConfig | None = field(default_factory=lambda: CocoConfig(min_score=0.3, labels=("person",)))
    box_iou: float = 0.3
    box_inside: float = 0.7
    box_crop_scale: float = 1.25

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and f.name != "box_crop_scale" and not 0.0 <= v <= 1.0:
                raise ValueError(f"{f.name} must be in [0, 1], got {v}")
        if not 0.5 <= self.box_crop_scale <= 4.0:
            raise ValueError(f"box_crop_scale must be in [0.5, 4], got {self.box_crop_scale}")


@dataclass(frozen=True)
class PoseConfig:
    """Settings of :func:`detect_people`.

    Attributes:
        landmark_model: "lite", "full" or "heavy" (accuracy and time grow in that order).
        min_detection_score: detector score (after sigmoid) a person needs.
        detection_nms_iou: IoU above which two detections merge (weighted NMS).
        min_presence_score: the landmark model's pose-presence score a person needs.
        max_people: at most this many people, best detections first.
        duplicate_iou: a person whose keypoint box overlaps a better one's by more is dropped.
        heatmap_kernel: window (cells of the 64 x 64 heatmap) for the refinement; 0 disables it.
        max_working_side: a larger photo is first shrunk to this longer side (the models see
            at most 256 px of it anyway; this bounds the cost of 12-megapixel photos).
        num_threads: TFLite threads.
        fusion: how MoveNet multipose confirms, adds and rejects people (:class:`FusionConfig`);
            None runs BlazePose alone.
    """

    landmark_model: str = "full"
    min_detection_score: float = 0.5
    detection_nms_iou: float = 0.3
    min_presence_score: float = 0.5
    max_people: int = 5
    duplicate_iou: float = 0.5
    heatmap_kernel: int = 7
    max_working_side: int = 1600
    num_threads: int = 2
    fusion: FusionConfig | None = field(default_factory=FusionConfig)

    def __post_init__(self) -> None:
        if self.landmark_model not in LANDMARK_MODELS:
            raise ValueError(f"landmark_model must be one of {sorted(LANDMARK_MODELS)}, got {self.landmark_model!r}")
        for name in ("min_detection_score", "detection_nms_iou", "min_presence_score", "duplicate_iou"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.max_people < 1 or self.num_threads < 1 or self.max_working_side < 256 or self.heatmap_kernel < 0:
            raise ValueError(f"max_people, num_threads >= 1, max_working_side >= 256, heatmap_kernel >= 0: {self}")


@dataclass(frozen=True)
class PoseRegion:
    """One person found by the detector: a rotated square around the body.

    Attributes:
        center: (2,) ROI centre, image px. side: ROI side, px. angle: rotation, radians,
        clockwise on screen. score: detector score in [0, 1].
    """

    center: np.ndarray
    side: float
    angle: float
    score: float


@dataclass(frozen=True)
class PersonKeypoints:
    """One person's 33 MediaPipe landmarks in image pixels.

    Attributes:
        keypoints: (33, 3) float64 (x px, y px, visibility in [0, 1]), order MEDIAPIPE33_NAMES.
        presence: (33,) probability that each landmark lies inside the image (MediaPipe's
            "presence").
        score: the pose-presence score of the landmark model, in [0, 1].
        region: the detector's region the landmarks were computed in (for a person found by
            MoveNet: the crop around it).
        format: always "mediapipe33" (the detections format's name for this order); a person
            with MoveNet's keypoints alone has its 17 COCO points in their MediaPipe rows and
            confidence 0 in the 16 others.
        sources: the detectors that found the person: "blazepose" (on the whole image),
            "movenet", "nanodet" (a COCO person box), "blazepose-crop" (BlazePose on a crop
            around MoveNet's person or NanoDet's box).
        scores: each source's score in [0, 1] (BlazePose: pose presence; MoveNet and NanoDet:
            person score).
    """

    keypoints: np.ndarray
    presence: np.ndarray
    score: float
    region: PoseRegion
    format: str = "mediapipe33"
    sources: tuple[str, ...] = ("blazepose",)
    scores: dict[str, float] = field(default_factory=dict)


def _region_from_alignment(hip: np.ndarray, scale_pt: np.ndarray, score: float) -> PoseRegion:
    d = scale_pt - hip
    angle = math.atan2(d[0], -d[1])  # clockwise rotation taking "up" to the hip->point direction
    side = ROI_SCALE * float(np.hypot(d[0], d[1]))
    return PoseRegion(center=hip.copy(), side=side, angle=angle, score=float(score))


def detect_regions(image: np.ndarray, config: PoseConfig) -> list[PoseRegion]:
    """Stage 1: the detector's people, best first (at most ``config.max_people``).

    Args:
        image: (H, W, 3) uint8 RGB.
    """
    h, w = image.shape[:2]
    matrix = letterbox_matrix(w, h, DETECTOR_SIZE)
    tensor = warp(image, matrix, DETECTOR_SIZE, DETECTOR_SIZE, border="zero") / 127.5 - 1.0
    out = load_model("pose_detection.tflite", config.num_threads).run(tensor[None])
    raw, logits = out["Identity"][0], out["Identity_1"][0, :, 0]
    scores = sigmoid(logits)
    keep = scores >= config.min_detection_score
    if not np.any(keep):
        return []
    boxes, kps = decode_boxes(raw[keep], _detector_anchors()[keep], DETECTOR_CODING)
    boxes, kps, scores = weighted_nms(boxes, kps, scores[keep], config.detection_nms_iou, config.max_people)
    kps_img = apply_matrix(matrix, kps * DETECTOR_SIZE)  # (M, 4, 2) image px
    return [_region_from_alignment(k[0], k[1], s) for k, s in zip(kps_img, scores)]


@functools.lru_cache(maxsize=1)
def _detector_anchors() -> np.ndarray:
    return ssd_anchors(DETECTOR_ANCHORS)


def refine_with_heatmap(xy: np.ndarray, heatmap: np.ndarray, kernel: int) -> np.ndarray:
    """Refine landmark positions by the sigmoid-weighted mean of their heatmap window.

    Args:
        xy: (L, 2) positions normalised to the crop ([0, 1]). heatmap: (Hm, Wm, L) logits.
        kernel: window side in heatmap cells (odd).

    Returns:
        (L, 2) refined positions; a landmark whose window is empty or whose heatmap peak is
        below 0.5 keeps its position.
    """
    hm_h, hm_w = heatmap.shape[:2]
    out = xy.copy()
    half = kernel // 2
    for i in range(min(len(xy), heatmap.shape[2])):
        col, row = int(xy[i, 0] * hm_w), int(xy[i, 1] * hm_h)
        r0, r1 = max(row - half, 0), min(row + half + 1, hm_h)
        c0, c1 = max(col - half, 0), min(col + half + 1, hm_w)
        if r0 >= r1 or c0 >= c1:
            continue
        conf = sigmoid(heatmap[r0:r1, c0:c1, i])
        if conf.max() < 0.5:
            continue
        rows, cols = np.mgrid[r0:r1, c0:c1]
        out[i, 0] = (cols * conf).sum() / conf.sum() / hm_w  # cell index / size, as trained
        out[i, 1] = (rows * conf).sum() / conf.sum() / hm_h
    return out


def landmarks_in_region(image: np.ndarray, region: PoseRegion, config: PoseConfig) -> PersonKeypoints | None:
    """Stage 2: the 33 landmarks inside one region, or None when the model sees no pose there."""
    matrix = rotated_square_matrix(region.center, region.side, region.angle, LANDMARK_SIZE)
    tensor = warp(image, matrix, LANDMARK_SIZE, LANDMARK_SIZE, border="replicate") / 255.0
    model = load_model(LANDMARK_MODELS[config.landmark_model], config.num_threads)
    out = model.run(tensor[None])
    score = float(np.clip(out["Identity_1"].reshape(-1)[0], 0.0, 1.0))
    if score < config.min_presence_score:
        return None
    raw = out["Identity"].reshape(-1, 5)[:NUM_LANDMARKS]
    xy = raw[:, :2] / LANDMARK_SIZE
    if config.heatmap_kernel > 0:
        xy = refine_with_heatmap(xy, out["Identity_3"][0], config.heatmap_kernel)
    pts = apply_matrix(matrix, xy * LANDMARK_SIZE)
    keypoints = np.column_stack([pts, sigmoid(raw[:, 3])])
    return PersonKeypoints(keypoints=keypoints, presence=sigmoid(raw[:, 4]), score=score, region=region,
                           scores={"blazepose": score})


def _keypoint_box(person: PersonKeypoints) -> np.ndarray:
    pts = person.keypoints[:, :2]
    return np.array([pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()])


def scale_person(person: PersonKeypoints, k: float) -> PersonKeypoints:
    """The same person with pixel coordinates multiplied by ``k`` (another image resolution)."""
    if k == 1.0:
        return person
    kps = person.keypoints.copy()
    kps[:, :2] *= k
    r = person.region
    region = PoseRegion(center=r.center * k, side=r.side * k, angle=r.angle, score=r.score)
    return dataclasses.replace(person, keypoints=kps, region=region)


def detect_people_rgb(image: np.ndarray, config: PoseConfig, coco: CocoScores | None = None) -> list[PersonKeypoints]:
    """People in a validated (H, W, 3) uint8 image, best first: BlazePose's (both stages,
    duplicates removed) and, with ``config.fusion``, decided together with MoveNet multipose and
    NanoDet's person boxes (:class:`FusionConfig`). ``coco``: NanoDet's scores of this image when
    the caller has them already."""
    small, k = downscale(image, config.max_working_side)
    if config.fusion is None:
        people = _detect_people_small(small, config)
    else:
        people = fuse_people(gather_candidates(small, config, coco), config)
    return [scale_person(p, k) for p in people]


def _detect_people_small(image: np.ndarray, config: PoseConfig) -> list[PersonKeypoints]:
    people: list[PersonKeypoints] = []
    for region in detect_regions(image, config):
        person = landmarks_in_region(image, region, config)
        if person is None:
            continue
        box = _keypoint_box(person)
        if people and np.max(iou_one_to_many(box, np.array([_keypoint_box(p) for p in people]))) > config.duplicate_iou:
            continue
        people.append(person)
    return people


# ---------------------------------------------------------------- BlazePose + MoveNet

#: MediaPipe row of each COCO-17 keypoint (nose, eyes, ears, shoulders, elbows, wrists, hips,
#: knees, ankles).
COCO_IN_MEDIAPIPE = np.array([0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28])


@dataclass(frozen=True)
class PeopleCandidates:
    """What the detectors saw in one image, before :func:`fuse_people` decides.

    Attributes:
        blazepose: BlazePose's people on the whole image (its thresholds, duplicates removed).
        movenet: MoveNet's people (score >= its ``min_score``), best first.
        crops: for each MoveNet person, BlazePose on a crop around it, or None (not agreeing with
            MoveNet's keypoints, no pose found, or not tried: the person agreed with a BlazePose
            person or its score was under ``crop_movenet_score``).
        boxes: NanoDet's person boxes (x1, y1, x2, y2 px) and scores, best first.
        box_crops: for each box, BlazePose on a crop around it, or None (no pose found, or not
            tried: a person of rules 1-4 stands there).
    """

    blazepose: tuple[PersonKeypoints, ...]
    movenet: tuple[MovenetPerson, ...]
    crops: tuple[PersonKeypoints | None, ...]
    boxes: tuple[tuple[np.ndarray, float], ...] = ()
    box_crops: tuple[PersonKeypoints | None, ...] = ()


def movenet_keypoint_box(person: MovenetPerson, min_score: float) -> np.ndarray:
    """(4,) box of the keypoints of score >= ``min_score`` (MoveNet's own box when under 2)."""
    ok = person.keypoints[:, 2] >= min_score
    if ok.sum() < 2:
        return person.box.copy()
    pts = person.keypoints[ok, :2]
    return np.concatenate([pts.min(0), pts.max(0)])


def blazepose_keypoint_box(person: PersonKeypoints, min_visibility: float = 0.5) -> np.ndarray:
    """(4,) box of the COCO keypoints of visibility >= ``min_visibility`` (all when under 2)."""
    kps = person.keypoints[COCO_IN_MEDIAPIPE]
    ok = kps[:, 2] >= min_visibility
    pts = kps[ok, :2] if ok.sum() >= 2 else kps[:, :2]
    return np.concatenate([pts.min(0), pts.max(0)])


def keypoint_distance(blaze: PersonKeypoints, move: MovenetPerson, min_score: float) -> float:
    """Mean distance between the COCO keypoints both detectors see (BlazePose visibility >= 0.5,
    MoveNet score >= ``min_score``), over the MoveNet keypoint box's longer side; inf under 3."""
    b = blaze.keypoints[COCO_IN_MEDIAPIPE]
    ok = (b[:, 2] >= 0.5) & (move.keypoints[:, 2] >= min_score)
    if ok.sum() < 3:
        return math.inf
    box = movenet_keypoint_box(move, min_score)
    side = max(box[2] - box[0], box[3] - box[1], 1.0)
    return float(np.mean(np.hypot(*(b[ok, :2] - move.keypoints[ok, :2]).T)) / side)


def agree(blaze: PersonKeypoints, move: MovenetPerson, fusion: FusionConfig) -> bool:
    """Whether a BlazePose and a MoveNet person are the same person (see :class:`FusionConfig`)."""
    iou = iou_one_to_many(blazepose_keypoint_box(blaze), movenet_keypoint_box(move, fusion.min_keypoint_score)[None])[0]
    return bool(iou >= fusion.match_iou or
                keypoint_distance(blaze, move, fusion.min_keypoint_score) <= fusion.match_distance)


def region_from_movenet(person: MovenetPerson, min_score: float) -> PoseRegion:
    """A BlazePose ROI around a MoveNet person: centred on its hips (its box's centre when no hip
    is seen), upright along hips -> shoulders, side ROI_SCALE x the farthest keypoint's distance
    from the centre x 1.15 (the head's top lies past the eyes), or 1.25 x the box's longer side."""
    k = person.keypoints
    seen = k[:, 2] >= min_score
    hips, shoulders = [11, 12], [5, 6]
    box = person.box
    if seen[hips].any():
        centre = k[hips][seen[hips], :2].mean(0)
        radius = 1.15 * float(np.max(np.hypot(*(k[seen, :2] - centre).T)))
    else:
        centre = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
        radius = 0.0
    radius = max(radius, 0.5 * max(box[2] - box[0], box[3] - box[1]))
    angle = 0.0
    if seen[hips].any() and seen[shoulders].any():
        d = k[shoulders][seen[shoulders], :2].mean(0) - centre
        angle = math.atan2(d[0], -d[1])
    return PoseRegion(center=centre, side=ROI_SCALE * radius, angle=angle, score=person.score)


def _matches(blaze: tuple[PersonKeypoints, ...], move: tuple[MovenetPerson, ...],
             fusion: FusionConfig) -> list[int | None]:
    """For each MoveNet person, the BlazePose person it is paired with (greedy, best MoveNet
    first, by keypoint-box IoU among the agreeing ones) or None."""
    taken: set[int] = set()
    pairs: list[int | None] = []
    for m in move:
        box = movenet_keypoint_box(m, fusion.min_keypoint_score)
        best, best_iou = None, -1.0
        for i, b in enumerate(blaze):
            if i in taken or not agree(b, m, fusion):
                continue
            iou = float(iou_one_to_many(blazepose_keypoint_box(b), box[None])[0])
            if iou > best_iou:
                best, best_iou = i, iou
        if best is not None:
            taken.add(best)
        pairs.append(best)
    return pairs


def crop_person(image: np.ndarray, move: MovenetPerson, config: PoseConfig) -> PersonKeypoints | None:
    """BlazePose's landmark model on a crop around a MoveNet person, kept when its keypoints
    agree with MoveNet's (``match_distance``); None otherwise."""
    fusion = config.fusion or FusionConfig()
    person = landmarks_in_region(image, region_from_movenet(move, fusion.min_keypoint_score), config)
    if person is None or keypoint_distance(person, move, fusion.min_keypoint_score) > fusion.match_distance:
        return None
    return person


def region_from_box(box: np.ndarray, scale: float, score: float) -> PoseRegion:
    """An upright BlazePose ROI around a person box (x1, y1, x2, y2 px): its centre, side
    ``scale`` x its longer side."""
    x1, y1, x2, y2 = (float(v) for v in box)
    return PoseRegion(center=np.array([(x1 + x2) / 2, (y1 + y2) / 2]), side=scale * max(x2 - x1, y2 - y1),
                      angle=0.0, score=score)


def _on_someone(box: np.ndarray, standing: list[np.ndarray], fusion: FusionConfig) -> bool:
    """Whether a person box overlaps one of the ``standing`` people's keypoint boxes by IoU over
    ``box_iou`` (rule 5: someone of rules 1-4 stands there)."""
    return bool(standing) and float(np.max(iou_one_to_many(box, np.array(standing)))) > fusion.box_iou


def box_agrees(person: PersonKeypoints, box: np.ndarray, fusion: FusionConfig) -> bool:
    """Rule 5's test: the person's keypoint box (visibility >= 0.5) lies ``box_inside`` inside
    ``box`` and overlaps it by IoU ``box_iou`` or more."""
    kb = blazepose_keypoint_box(person)
    ix = max(0.0, min(kb[2], box[2]) - max(kb[0], box[0]))
    iy = max(0.0, min(kb[3], box[3]) - max(kb[1], box[1]))
    inside = ix * iy / max((kb[2] - kb[0]) * (kb[3] - kb[1]), 1e-9)
    return inside >= fusion.box_inside and float(iou_one_to_many(kb, np.asarray(box)[None])[0]) >= fusion.box_iou


def gather_candidates(image: np.ndarray, config: PoseConfig, coco: CocoScores | None = None) -> PeopleCandidates:
    """Run BlazePose and MoveNet on an (H, W, 3) uint8 image, and BlazePose on a crop around
    each MoveNet person of score >= ``crop_movenet_score`` that no BlazePose person agrees with;
    with ``fusion.coco_person``, NanoDet's person boxes (from ``coco``, or a run of its own) and
    BlazePose on a crop around each box where rules 1-4 keep nobody.

    Raises:
        ModelUnavailableError: a model or the runtime is missing.
    """
    fusion = config.fusion or FusionConfig()
    blaze = tuple(_detect_people_small(image, config))
    move = tuple(detect_multipose(image, fusion.movenet))
    crops = tuple(crop_person(image, m, config) if pair is None and m.score >= fusion.crop_movenet_score else None
                  for m, pair in zip(move, _matches(blaze, move, fusion)))
    cands = PeopleCandidates(blaze, move, crops)
    if fusion.coco_person is None:
        return cands
    h, w = image.shape[:2]
    coco = run_nanodet(image, fusion.coco_person.num_threads) if coco is None else coco.resized(w, h)
    boxes = tuple((np.array(b.bbox), b.score) for b in coco_boxes(coco, fusion.coco_person) if b.label == "person")
    standing = [blazepose_keypoint_box(p, 0.3) for p in _standing(cands, fusion)]
    box_crops = tuple(None if _on_someone(box, standing, fusion) else
                      landmarks_in_region(image, region_from_box(box, fusion.box_crop_scale, score), config)
                      for box, score in boxes)
    return dataclasses.replace(cands, boxes=boxes, box_crops=box_crops)


def movenet_as_mediapipe(person: MovenetPerson, min_score: float) -> PersonKeypoints:
    """A MoveNet person in the MediaPipe-33 layout: its COCO points (score as visibility, 0 under
    ``min_score``) in their rows, confidence 0 elsewhere."""
    kps = np.zeros((NUM_LANDMARKS, 3))
    kps[COCO_IN_MEDIAPIPE] = person.keypoints
    kps[COCO_IN_MEDIAPIPE[person.keypoints[:, 2] < min_score], 2] = 0.0
    presence = np.zeros(NUM_LANDMARKS)
    presence[COCO_IN_MEDIAPIPE] = person.keypoints[:, 2]
    return PersonKeypoints(keypoints=kps, presence=presence, score=person.score,
                           region=region_from_movenet(person, min_score), sources=("movenet",),
                           scores={"movenet": person.score})


def fuse_people(cands: PeopleCandidates, config: PoseConfig) -> list[PersonKeypoints]:
    """The people who stand (rules of :class:`FusionConfig`), by best score first, at most
    ``config.max_people``; a person overlapping a kept one by ``duplicate_iou`` is dropped."""
    fusion = config.fusion or FusionConfig()
    out = _standing(cands, fusion)
    standing = [blazepose_keypoint_box(p, 0.3) for p in out]
    for (box, score), crop in zip(cands.boxes, cands.box_crops):
        if crop is None or _on_someone(box, standing, fusion):  # hand-made candidates are checked too
            continue
        if box_agrees(crop, box, fusion):
            out.append(dataclasses.replace(crop, sources=("nanodet", "blazepose-crop"),
                                           scores={"nanodet": score, "blazepose-crop": crop.score}))
    out.sort(key=lambda p: -max(p.scores.values(), default=p.score))
    kept: list[PersonKeypoints] = []
    for p in out:
        box = blazepose_keypoint_box(p, 0.3)
        if kept and np.max(iou_one_to_many(box, np.array([blazepose_keypoint_box(q, 0.3) for q in kept]))) > \
                config.duplicate_iou:
            continue
        kept.append(p)
        if len(kept) == config.max_people:
            break
    log.debug("people: %d BlazePose, %d MoveNet, %d person boxes -> %d", len(cands.blazepose), len(cands.movenet),
              len(cands.boxes), len(kept))
    return kept


def _standing(cands: PeopleCandidates, fusion: FusionConfig) -> list[PersonKeypoints]:
    """The people of rules 1-4 of :class:`FusionConfig` (unsorted, duplicates not yet removed)."""
    pairs = _matches(cands.blazepose, cands.movenet, fusion)
    out: list[PersonKeypoints] = []
    for m, pair, crop in zip(cands.movenet, pairs, cands.crops):
        if pair is not None:
            if m.score >= fusion.agree_movenet_score:
                b = cands.blazepose[pair]
                out.append(dataclasses.replace(b, sources=("blazepose", "movenet"),
                                               scores={"blazepose": b.score, "movenet": m.score}))
        elif crop is not None and m.score >= fusion.crop_movenet_score:
            out.append(dataclasses.replace(crop, sources=("movenet", "blazepose-crop"),
                                           scores={"movenet": m.score, "blazepose-crop": crop.score}))
        elif m.score >= fusion.alone_movenet_score:
            out.append(movenet_as_mediapipe(m, fusion.min_keypoint_score))
    paired = {p for p in pairs if p is not None}
    for i, b in enumerate(cands.blazepose):
        if i not in paired and b.score >= fusion.alone_blazepose_score:
            out.append(b)
    return out
