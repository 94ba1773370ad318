"""Furniture boxes: MediaPipe Objectron's SSD MobileNetV2 (Open Images V4 labels) and NanoDet-m
(COCO-80, :mod:`holoscene.detect.coco`), merged per piece (:func:`merge_boxes`).

The SSD (``object_detection_ssd_mobilenetv2_oidv4_fp16.tflite``, 300 x 300 input stretched
from the whole image, values in [-1, 1]) scores 1,917 anchors over 24 classes (index 0 is the
background "???"); of the project's categories it covers chair, table and desk (NanoDet adds
sofa and bed; neither knows cabinets). Boxes are decoded TF-object-detection style ((y, x, h, w)
regressions, scales 10/10/5/5, exponential sizes) and suppressed per label with greedy NMS. Pre-
and post-processing are written here from the parameters of MediaPipe's ``object_detection_oid_v4``
graph.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from holoscene.detect.coco import COCO_TO_CATEGORY, CocoConfig, CocoScores, coco_boxes, run_nanodet
from holoscene.detect.crop import downscale, stretch_matrix, warp
from holoscene.detect.models import model_path
from holoscene.detect.runtime import load_model
from holoscene.detect.ssd import (
    AnchorSpec,
    BoxCoding,
    decode_boxes,
    iou_one_to_many,
    nms,
    sigmoid,
    ssd_anchors,
)

INPUT_SIZE = 300
MODEL = "object_detection_ssd_mobilenetv2_oidv4_fp16.tflite"
LABELS = "object_detection_oidv4_labelmap.txt"
ANCHORS = AnchorSpec(input_size=(300, 300), min_scale=0.2, max_scale=0.95,
                     strides=(16, 32, 64, 128, 256, 512),
                     aspect_ratios=(1.0, 2.0, 0.5, 3.0, 0.3333), reduce_boxes_in_lowest_layer=True)
CODING = BoxCoding(scale=(10.0, 10.0, 5.0, 5.0), yx_order=True, exp_size=True)

#: Open Images label -> the project's object category (labels not listed are not furniture).
OID_TO_CATEGORY: dict[str, str] = {"Chair": "chair", "Table": "table", "Desk": "desk"}
#: The project's categories the detectors can produce (the SSD's and COCO's).
CATEGORIES: tuple[str, ...] = tuple(sorted(set(OID_TO_CATEGORY.values()) | set(COCO_TO_CATEGORY.values())))


@dataclass(frozen=True)
class ObjectConfig:
    """Settings of :func:`detect_objects`.

    Attributes:
        min_score: class probability (sigmoid) a box needs.
        nms_iou: boxes of the same label overlapping more than this are suppressed.
        max_objects: at most this many boxes per label.
        max_working_side: a larger photo is first shrunk to this longer side (the model sees
            300 x 300 px).
        num_threads: TFLite threads.
        coco: NanoDet's settings, or None for the SSD alone.
        same_iou: a box overlapping a better-scored box of the same category (the other
            detector's) by more than this is the same piece and is dropped.
        other_iou: the same across categories (one box per piece, the better-scored category):
            on the 24 committed renders, 0.8 lost 2 of 19 correct boxes (beds scored lower than
            "sofa" on the same piece) and saved 4 doubled pieces.
    """

    min_score: float = 0.5
    nms_iou: float = 0.4
    max_objects: int = 20
    max_working_side: int = 1600
    num_threads: int = 2
    coco: CocoConfig | None = field(default_factory=CocoConfig)
    same_iou: float = 0.5
    other_iou: float = 0.8

    def __post_init__(self) -> None:
        if not all(0.0 <= v <= 1.0 for v in (self.min_score, self.nms_iou, self.same_iou, self.other_iou)):
            raise ValueError(f"min_score, nms_iou, same_iou and other_iou must be in [0, 1]: {self}")
        if self.max_objects < 1 or self.num_threads < 1 or self.max_working_side < INPUT_SIZE:
            raise ValueError(f"max_objects, num_threads >= 1 and max_working_side >= {INPUT_SIZE}: {self}")


@dataclass(frozen=True)
class ObjectBox:
    """One detected object.

    Attributes:
        category: the project's category ("chair", "table", "desk") or None for labels that are
            not furniture (only :func:`detect_labelled_boxes` returns those).
        bbox: (x1, y1, x2, y2) image pixels, clipped to the image.
        score: class probability in [0, 1].
        label: the model's label, e.g. "Chair", "Bicycle" (Open Images), "couch" (COCO).
        source: the detector, "ssd-oidv4" or "nanodet-coco".
    """

    category: str | None
    bbox: tuple[float, float, float, float]
    score: float
    label: str
    source: str = "ssd-oidv4"


@functools.lru_cache(maxsize=1)
def labels() -> tuple[str, ...]:
    """The model's 24 labels, index = class id (0 is the background, "???")."""
    text = model_path(LABELS, verify=True).read_text(encoding="utf-8")
    return tuple(line.strip() for line in text.splitlines() if line.strip())


@functools.lru_cache(maxsize=1)
def _anchors() -> np.ndarray:
    return ssd_anchors(ANCHORS)


def detect_labelled_boxes(image: np.ndarray, config: ObjectConfig) -> list[ObjectBox]:
    """Every label's boxes (furniture or not) on a validated (H, W, 3) uint8 image, best first."""
    small, k = downscale(image, config.max_working_side)
    h, w = image.shape[:2]
    return [scale_box(b, k, w, h) for b in _boxes_small(small, config)]


def scale_box(box: ObjectBox, k: float, width: int, height: int) -> ObjectBox:
    """The box with pixel coordinates multiplied by ``k``, clipped to a width x height image."""
    limits = (width, height, width, height)
    bbox = tuple(float(min(max(v * k, 0.0), lim)) for v, lim in zip(box.bbox, limits))
    return ObjectBox(box.category, bbox, box.score, box.label, box.source)


def _boxes_small(image: np.ndarray, config: ObjectConfig) -> list[ObjectBox]:
    h, w = image.shape[:2]
    tensor = warp(image, stretch_matrix(w, h, INPUT_SIZE, INPUT_SIZE), INPUT_SIZE, INPUT_SIZE, "zero")
    out = load_model(MODEL, config.num_threads).run((tensor / 127.5 - 1.0)[None])
    raw = out["raw_outputs/box_encodings"][0]
    probs = sigmoid(out["raw_outputs/class_predictions"][0])
    probs[:, 0] = 0.0  # background
    cls = probs.argmax(axis=1)
    score = probs[np.arange(len(cls)), cls]
    keep = score >= config.min_score
    boxes, _ = decode_boxes(raw[keep], _anchors()[keep], CODING)
    boxes = np.clip(boxes * [w, h, w, h], 0, [w, h, w, h])
    cls, score = cls[keep], score[keep]
    names = labels()
    found: list[ObjectBox] = []
    for c in np.unique(cls):
        idx = np.flatnonzero(cls == c)
        for i in nms(boxes[idx], score[idx], config.nms_iou, config.max_objects):
            x1, y1, x2, y2 = (float(v) for v in boxes[idx[i]])
            if x2 - x1 < 1 or y2 - y1 < 1:
                continue
            label = names[c]
            found.append(ObjectBox(OID_TO_CATEGORY.get(label), (x1, y1, x2, y2), float(score[idx[i]]), label))
    return sorted(found, key=lambda b: -b.score)


def merge_boxes(boxes: list[ObjectBox], same_iou: float, other_iou: float) -> list[ObjectBox]:
    """One box per piece from several detectors' boxes: greedily by score, a box is dropped when
    it overlaps a kept one by IoU above ``same_iou`` (same category) or ``other_iou`` (another)."""
    kept: list[ObjectBox] = []
    for box in sorted(boxes, key=lambda b: -b.score):
        if kept:
            ious = iou_one_to_many(np.array(box.bbox), np.array([k.bbox for k in kept]))
            limits = np.array([same_iou if k.category == box.category else other_iou for k in kept])
            if bool((ious > limits).any()):
                continue
        kept.append(box)
    return kept


def detect_furniture(image: np.ndarray, config: ObjectConfig, coco: CocoScores | None = None) -> list[ObjectBox]:
    """The boxes whose label maps to one of the project's :data:`CATEGORIES`, best first: the
    SSD's and, with ``config.coco``, NanoDet's, merged (:func:`merge_boxes`). ``coco``: NanoDet's
    scores of this image when the caller has them already (one run serves the people too)."""
    found = [b for b in detect_labelled_boxes(image, config) if b.category is not None]
    if config.coco is None:
        return found
    h, w = image.shape[:2]
    if coco is None:
        small, _ = downscale(image, config.max_working_side)
        coco = run_nanodet(small, config.coco.num_threads)
    boxes = [b for b in coco_boxes(coco.resized(w, h), config.coco) if b.category is not None]
    return merge_boxes(found + boxes, config.same_iou, config.other_iou)
