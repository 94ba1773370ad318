"""People found in rendered photos: BlazePose alone, BlazePose + MoveNet multipose, and both with NanoDet's person boxes.

    python benchmarks/detect_people.py tests/data/rendered out/rendered_heldout \\
        [--tuning-sets 1] [--repeats 5] [--photos] [--json out/detect_people.json]

Each DIR is a set of rendered scenes (``<id>/{image.jpg|png, gt.json}``, made by
``benchmarks/render_scenes.py``); the first ``--tuning-sets`` are the sets the thresholds of
:class:`holoscene.detect.pose.FusionConfig` were chosen on, the others are held out.

Rows: per set and per stratum (how many people of the ground truth are countable: visible
fraction >= 0.1 and >= 200 visible pixels, as ``render_scenes.countable``), then the set's
overall row. Columns per detector: true people, found (a detected person whose keypoint box
(confidence >= 0.3, inside the image, small toes left out) overlaps a true person's projected
keypoint box by IoU >= 0.5, greedily, each used once; the rule of tests/test_rendered.py),
recall, false people (detected and matched to no countable person) and false people per image.

A second table counts by the keypoint rule: a detection is a true person's when the median
distance of its keypoints (confidence >= 0.3, inside the image) from that person's true
keypoints is at most 0.1 of the true keypoint box's longer side. The box rule counts a correct
detection of a partly hidden person (legs behind a desk, a body cut by the border: the truth's
box holds the hidden joints, the detection's does not) as a miss plus a false person.

``--photos``: real photos with a known head count (:func:`photos`), people found by each.

Timing (``--repeats`` > 0), per detector: :func:`holoscene.detect.detections_from_image` (people,
furniture and the camera from the lines) and :func:`holoscene.detect.detect_people` alone on the
first ``--time-images`` 640 x 480 images of the first set, each run ``--repeats`` times after one
warm-up; median wall and CPU seconds per image (``time.process_time`` counts all the process's
threads: on a shared machine it is the steadier one).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from holoscene.body.keypoints import INDEX, to_internal
from holoscene.detect import (
    FusionConfig,
    PoseConfig,
    detect_people,
    detections_from_image,
    load_image,
)
from holoscene.metrics import iou_2d

sys.path.insert(0, str(Path(__file__).resolve().parent))
from image_fit import countable, keypoint_box  # the photo-path benchmark's counting rules

DETECTORS = {"BlazePose": PoseConfig(fusion=None), "BlazePose+MoveNet": PoseConfig(fusion=FusionConfig(coco_person=None)),
             "+NanoDet boxes": PoseConfig()}


def truth_boxes(gt: dict) -> list[np.ndarray | None]:
    """Keypoint boxes of the countable true people."""
    w, h = gt["image_size"]
    return [keypoint_box(np.c_[np.array(p["keypoints2d"]["uv"]), np.ones(23)], w, h)
            for p in gt["people"] if countable(p)]


def _greedy(scores: list[tuple[float, int, int]], accept) -> tuple[set[int], set[int]]:
    """Pairs (prediction, truth) by decreasing score while ``accept(score)``, each used once."""
    used_pred: set[int] = set()
    used_true: set[int] = set()
    for value, i, j in sorted(scores, key=lambda x: -x[0]):
        if not accept(value):
            break
        if i not in used_pred and j not in used_true:
            used_pred.add(i)
            used_true.add(j)
    return used_pred, used_true


def keypoint_agreement(pred: np.ndarray, true_uv: np.ndarray, width: int, height: int) -> float:
    """Median distance of the prediction's keypoints (internal order, confidence >= 0.3, inside
    the image) from the same true keypoints, over the true keypoint box's longer side; inf under 3."""
    ok = (pred[:, 2] >= 0.3) & (pred[:, 0] >= 0) & (pred[:, 0] <= width) & (pred[:, 1] >= 0) & (pred[:, 1] <= height)
    ok[[INDEX["left_small_toe"], INDEX["right_small_toe"]]] = False
    box = keypoint_box(np.c_[true_uv, np.ones(len(true_uv))], width, height)
    if ok.sum() < 3 or box is None:
        return np.inf
    side = max(box[2] - box[0], box[3] - box[1], 1.0)
    return float(np.median(np.hypot(*(pred[ok, :2] - true_uv[ok]).T)) / side)


def score_people(people: list, gt: dict) -> dict[str, int]:
    """Counts of detected ``people`` (PersonKeypoints) on one scene: ``true`` countable people;
    by the box rule (keypoint-box IoU >= 0.5, as tests/test_rendered.py) ``found`` / ``false``;
    by the keypoint rule (median keypoint distance <= 0.1 of the true box's side, which a correct
    detection of a partly hidden person also meets) ``found_kp`` / ``false_kp``."""
    w, h = gt["image_size"]
    truth = truth_boxes(gt)
    true_uv = [np.array(p["keypoints2d"]["uv"]) for p in gt["people"] if countable(p)]
    internal = [to_internal(p.keypoints, p.format) for p in people]
    boxes = [keypoint_box(k, w, h) for k in internal]
    ious = [(iou_2d(b, t), i, j) for i, b in enumerate(boxes) for j, t in enumerate(truth)
            if b is not None and t is not None]
    pred, true = _greedy(ious, lambda v: v >= 0.5)
    dists = [(-keypoint_agreement(k, uv, w, h), i, j) for i, k in enumerate(internal) for j, uv in enumerate(true_uv)]
    pred_kp, true_kp = _greedy(dists, lambda v: v >= -0.1)
    return {"true": len(truth), "found": len(true), "false": len(people) - len(pred),
            "found_kp": len(true_kp), "false_kp": len(people) - len(pred_kp)}


def scenes(folder: Path) -> list[Path]:
    return sorted(p.parent for p in folder.glob("*/gt.json"))


def image_path(folder: Path) -> Path:
    for name in ("image.png", "image.jpg"):
        if (folder / name).exists():
            return folder / name
    raise FileNotFoundError(f"no image.png or image.jpg in {folder}")


def run_set(folder: Path) -> list[dict]:
    """One row per scene: {scene, true, <detector>: [found, false, sources per person]}."""
    rows = []
    for scene in scenes(folder):
        gt = json.loads((scene / "gt.json").read_text())
        rgb = load_image(image_path(scene))
        row = {"scene": scene.name}
        for name, config in DETECTORS.items():
            people = detect_people(rgb, config)
            counts = score_people(people, gt)
            row["true"] = counts.pop("true")
            row[name] = counts | {"sources": ["+".join(p.sources) for p in people]}
        rows.append(row)
    return rows


def stratum(n: int) -> str:
    return f"{min(n, 2)} {'person' if n == 1 else 'people'}"


def table(results: dict[str, list[dict]], suffix: str = "") -> str:
    """The Markdown table: one row per set and stratum, then the set's overall row; ``suffix``
    "" for the box rule, "_kp" for the keypoint rule."""
    head = ["set", "stratum", "images", "people"]
    for name in DETECTORS:
        head += [f"{name} found", "recall", "false / image"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for set_name, rows in results.items():
        groups = {s: [r for r in rows if stratum(r["true"]) == s] for s in sorted({stratum(r["true"]) for r in rows})}
        groups["overall"] = rows
        for s, group in groups.items():
            true = sum(r["true"] for r in group)
            cells = [set_name, s, str(len(group)), str(true)]
            for name in DETECTORS:
                found = sum(r[name]["found" + suffix] for r in group)
                false = sum(r[name]["false" + suffix] for r in group)
                recall = f"{found / true:.2f}" if true else "-"
                cells += [f"{found}", recall, f"{false / len(group):.2f} ({false})"]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def photos() -> dict[str, tuple[np.ndarray, int]]:
    """Real photos with a known head count: scikit-image's astronaut (1) and it twice side by side
    (2), matplotlib's Grace Hopper (1), and from the set-up's test photos (when present) Debian
    darknet's person.jpg (1) and dog.jpg (0) and Sweet Home 3D's 13 furniture renders (0 each)."""
    from PIL import Image

    from holoscene.detect.models import models_dir

    out: dict[str, tuple[np.ndarray, int]] = {}
    try:
        from skimage import data

        a = data.astronaut()
        out["astronaut"] = (a, 1)
        out["astronaut x 2"] = (np.ascontiguousarray(np.concatenate([a, a[:, ::-1]], axis=1)), 2)
    except ImportError:
        pass
    try:
        from matplotlib import cbook

        with cbook.get_sample_data("grace_hopper.jpg") as fh:
            out["grace_hopper"] = (np.asarray(Image.open(fh).convert("RGB")), 1)
    except ImportError:
        pass
    folder = models_dir() / "test-photos"
    for name, count in (("person.jpg", 1), ("dog.jpg", 0)):
        if (folder / name).is_file():
            out[name] = (load_image(folder / name), count)
    for icon in sorted((folder / "sweethome3d").glob("*.png")):
        out[f"sweethome3d/{icon.name}"] = (load_image(icon), 0)
    return out


def photo_table() -> str:
    """People found per real photo by each detector against its known head count."""
    rows = ["| photo | people | " + " | ".join(DETECTORS) + " |", "|---|---|" + "---|" * len(DETECTORS)]
    icons = {name: 0 for name in DETECTORS}
    n_icons = 0
    for name, (rgb, count) in photos().items():
        found = {d: detect_people(rgb, config) for d, config in DETECTORS.items()}
        if name.startswith("sweethome3d/"):
            n_icons += 1
            for d in DETECTORS:
                icons[d] += len(found[d])
            continue
        cells = [" ".join(["+".join(p.sources) for p in found[d]]) or "none" for d in DETECTORS]
        rows.append(f"| {name} | {count} | " + " | ".join(f"{len(found[d])}: {c}" for d, c in zip(DETECTORS, cells)) + " |")
    if n_icons:
        rows.append(f"| {n_icons} Sweet Home 3D furniture renders | 0 | " + " | ".join(str(icons[d]) for d in DETECTORS) + " |")
    return "\n".join(rows)


def timing(folder: Path, images: int, repeats: int) -> dict[str, dict[str, float]]:
    """Per detector: median wall and CPU seconds of detections_from_image (people, furniture,
    camera) and of detect_people alone per 640 x 480 image."""
    paths = [image_path(s) for s in scenes(folder)]
    paths = [p for p in paths if load_image(p).shape[:2] == (480, 640)][:images]
    out = {}
    for name, config in DETECTORS.items():
        for what, fn in (("detections", lambda rgb, c=config: detections_from_image(rgb, c)),
                         ("people", lambda rgb, c=config: detect_people(rgb, c))):
            wall, cpu = [], []
            for path in paths:
                rgb = load_image(path)
                fn(rgb)  # warm-up: models loaded and checksummed once
                for _ in range(repeats):
                    t, c = time.perf_counter(), time.process_time()
                    fn(rgb)
                    wall.append(time.perf_counter() - t)
                    cpu.append(time.process_time() - c)
            out[f"{name} {what}"] = {"images": len(paths), "runs": len(wall), "wall_s": statistics.median(wall),
                                     "cpu_s": statistics.median(cpu)}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("sets", nargs="+", type=Path)
    parser.add_argument("--tuning-sets", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--time-images", type=int, default=4)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--photos", action="store_true", help="also the real photos of photo_table()")
    args = parser.parse_args(argv)
    results = {}
    for k, folder in enumerate(args.sets):
        name = f"{'tuning' if k < args.tuning_sets else 'held out'} {folder.name}"
        results[name] = run_set(folder)
        print(f"{name}: {len(results[name])} scenes", file=sys.stderr)
    print("box rule (keypoint-box IoU >= 0.5):\n")
    print(table(results))
    print("\nkeypoint rule (median keypoint distance <= 0.1 of the true box's side):\n")
    print(table(results, "_kp"))
    doc = {"results": results}
    if args.photos:
        print("\nreal photos (people found: the detectors of each):\n")
        print(photo_table())
    if args.repeats > 0:
        doc["timing"] = timing(args.sets[0], args.time_images, args.repeats)
        print("\n| per 640 x 480 image | images x runs | median wall s | median CPU s |\n|---|---|---|---|")
        for name, t in doc["timing"].items():
            print(f"| {name} | {t['images']} x {args.repeats} | {t['wall_s']:.3f} | {t['cpu_s']:.3f} |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
