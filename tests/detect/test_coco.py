"""NanoDet-m (COCO-80) boxes: the decoding against a slow reference, the merge of two detectors'
boxes, and the model itself on photos the set-up copies."""

from __future__ import annotations

import math

import numpy as np
import pytest
from detect_helpers import darknet_photo

from holoscene.detect import coco
from holoscene.detect.objects import ObjectBox, merge_boxes

RNG = np.random.default_rng(3)


def slow_decode(class_probs, box_logits, strides, input_size, reg_max):
    """One cell at a time, from NanoDet's head definition: softmax over the distance bins of each
    side, the expected bin times the stride, measured from the cell's centre."""
    boxes, probs = [], []
    for cls, reg, s in zip(class_probs, box_logits, strides):
        n = input_size // s
        for row in range(n):
            for col in range(n):
                k = row * n + col
                sides = []
                for side in range(4):
                    logits = reg[k, side * (reg_max + 1):(side + 1) * (reg_max + 1)]
                    w = [math.exp(v - max(logits)) for v in logits]
                    sides.append(s * sum(i * wi for i, wi in enumerate(w)) / sum(w))
                cx, cy = (col + 0.5) * s, (row + 0.5) * s
                boxes.append([cx - sides[0], cy - sides[1], cx + sides[2], cy + sides[3]])
                probs.append(cls[k])
    return np.array(boxes), np.array(probs)


def test_decoding_matches_the_cell_by_cell_reference():
    strides, size, reg_max = (8, 16), 32, 3
    cls = [RNG.uniform(size=((size // s) ** 2, 5)) for s in strides]
    reg = [RNG.normal(scale=2.0, size=((size // s) ** 2, 4 * (reg_max + 1))) for s in strides]
    boxes, probs = coco.decode_levels(cls, reg, strides, size, reg_max)
    ref_boxes, ref_probs = slow_decode(cls, reg, strides, size, reg_max)
    np.testing.assert_allclose(boxes, ref_boxes, atol=1e-9)
    np.testing.assert_array_equal(probs, ref_probs)
    # a peaked distribution at bin 2 on every side: a box of 2 strides around the cell centre
    peaked = [np.tile(np.where(np.arange(reg_max + 1) == 2, 50.0, 0.0), 4)[None].repeat(16, 0), reg[1]]
    b, _ = coco.decode_levels(cls, peaked, strides, size, reg_max)
    np.testing.assert_allclose(b[5], [12 - 16, 12 - 16, 12 + 16, 12 + 16], atol=1e-6)  # row 1, col 1 of stride 8
    with pytest.raises(ValueError, match="stride 8"):
        coco.decode_levels([cls[0][:-1], cls[1]], reg, strides, size, reg_max)


def box(category, bbox, score, source="ssd-oidv4"):
    return ObjectBox(category, tuple(float(v) for v in bbox), score, category or "x", source)


def test_merge_keeps_one_box_per_piece():
    a = box("chair", (0, 0, 10, 10), 0.9)
    same = box("chair", (1, 0, 11, 10), 0.5, "nanodet-coco")  # IoU 0.82 with a: the same chair
    other = box("sofa", (0, 0, 10, 9.5), 0.6, "nanodet-coco")  # IoU 0.95, another category
    beside = box("table", (30, 0, 40, 10), 0.4, "nanodet-coco")
    loose = box("bed", (4, 0, 14, 10), 0.7, "nanodet-coco")  # IoU 0.43 with a: a piece of its own
    kept = merge_boxes([same, other, beside, a, loose], same_iou=0.5, other_iou=0.8)
    assert kept == [a, loose, beside]
    assert merge_boxes([same, other], same_iou=0.5, other_iou=1.0) == [other, same]


def test_nanodet_finds_the_person_and_the_dog():
    from holoscene.detect import load_image

    image = load_image(darknet_photo("person.jpg"))  # darknet's person, dog and horse, 640 x 424
    found = coco.detect_coco_boxes(image, coco.CocoConfig(labels=("person", "dog", "horse")))
    person = [b for b in found if b.label == "person"]
    assert person and person[0].score > 0.4 and person[0].source == "nanodet-coco"  # 0.44 (letterboxed)
    x1, y1, x2, y2 = person[0].bbox  # the girl stands in the middle, about x 190-275, y 100-380
    assert 150 < x1 < 220 and 250 < x2 < 310 and y1 < 130 and y2 > 340
    assert any(b.label == "dog" and b.score > 0.5 and b.bbox[0] < 120 and b.bbox[1] > 220 for b in found)  # 0.62
    horse = [b for b in found if b.label == "horse"]  # 0.40 (and "cow" 0.49 on the same box: not asked for)
    assert horse and horse[0].bbox[0] > 380 and horse[0].bbox[2] > 580


def test_bad_settings_are_refused_with_the_setting_named():
    from holoscene.detect.pose import FusionConfig

    with pytest.raises(ValueError, match=r"\['sofa'\] are not COCO-80 labels"):
        coco.CocoConfig(labels=("couch", "sofa"))  # COCO calls it "couch"
    with pytest.raises(ValueError, match="min_score and nms_iou"):
        coco.CocoConfig(min_score=1.5)
    with pytest.raises(ValueError, match="box_crop_scale"):
        FusionConfig(box_crop_scale=5.0)
    with pytest.raises(ValueError, match="box_inside"):
        FusionConfig(box_inside=1.2)
