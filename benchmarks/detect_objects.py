"""Furniture found in rendered photos: the Open Images SSD alone, NanoDet (COCO-80) alone, and both
merged as ``holoscene.detect.detect_objects`` returns them.

    python benchmarks/detect_objects.py tests/data/rendered out/rendered_heldout \\
        [--tuning-sets 1] [--json out/detect_objects.json]

Each DIR is a set of rendered scenes (``<id>/{image.jpg|png, gt.json}``, made by
``benchmarks/render_scenes.py``); the first ``--tuning-sets`` are the sets the thresholds of
:class:`holoscene.detect.objects.ObjectConfig` and :class:`holoscene.detect.coco.CocoConfig`
were chosen on (the 24 committed scenes), the others are held out.

Counting is benchmarks/image_fit.py's: a true piece counts when at least 10 % and 200 px of it
are visible; a detection is a true piece's when their 2D IoU is at least 0.5 and the category is
the same (the detector's label resolved by ``holoscene.scene.categories``), greedily, each used
once. Rows: per set, per detector, one column per category (true / predicted / matched) and
the overall recall and precision; then the median seconds per image of each detector.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from image_fit import countable, greedy_match, image_path
from machine_info import machine_line

from holoscene.detect import load_image
from holoscene.detect.coco import detect_coco_boxes
from holoscene.detect.objects import ObjectConfig, detect_furniture
from holoscene.scene.categories import resolve_category

DETECTORS = ("ssd", "nanodet", "merged")


def run_detector(name: str, image: np.ndarray) -> tuple[list[tuple[str, tuple]], float]:
    """(category, bbox) of one detector's furniture boxes on an image, and its seconds."""
    base = ObjectConfig()
    t = time.perf_counter()
    if name == "ssd":
        boxes = detect_furniture(image, replace(base, coco=None))
    elif name == "nanodet":
        boxes = [b for b in detect_coco_boxes(image, base.coco) if b.category is not None]
    else:
        boxes = detect_furniture(image, base)
    seconds = time.perf_counter() - t
    return [(resolve_category(b.category).name, b.bbox) for b in boxes], seconds


def score_scene(folder: Path) -> dict:
    gt = json.loads((folder / "gt.json").read_text())
    truth = [o for o in gt["objects"] if countable(o)]
    image = load_image(image_path(folder))
    out = {"scene": folder.name, "truth": [o["category"] for o in truth]}
    for name in DETECTORS:
        boxes, seconds = run_detector(name, image)
        matched: list[str] = []
        for c in {o["category"] for o in truth} | {b[0] for b in boxes}:
            pi = [b[1] for b in boxes if b[0] == c]
            ti = [o["bbox"] for o in truth if o["category"] == c]
            matched += [c] * len(greedy_match(pi, ti))
        out[name] = {"pred": [b[0] for b in boxes], "matched": matched, "seconds": seconds}
    return out


def print_set(title: str, rows: list[dict]) -> None:
    cats = sorted({c for r in rows for c in r["truth"]} | {c for r in rows for d in DETECTORS for c in r[d]["pred"]})
    print(f"\n## {title}: {len(rows)} scenes, true / predicted / matched per category\n")
    print("| detector | " + " | ".join(cats) + " | recall % | precision % | s / image (median) |")
    print("|---|" + "---|" * (len(cats) + 3))
    for d in DETECTORS:
        cells = []
        for c in cats:
            n = sum(r["truth"].count(c) for r in rows)
            p = sum(r[d]["pred"].count(c) for r in rows)
            m = sum(r[d]["matched"].count(c) for r in rows)
            cells.append(f"{n} / {p} / {m}")
        n = sum(len(r["truth"]) for r in rows)
        p = sum(len(r[d]["pred"]) for r in rows)
        m = sum(len(r[d]["matched"]) for r in rows)
        sec = float(np.median([r[d]["seconds"] for r in rows]))
        print(f"| {d} | " + " | ".join(cells) + f" | {100 * m / max(n, 1):.1f} | {100 * m / max(p, 1):.1f} | {sec:.3f} |")
    four = ("chair", "sofa", "table", "bed")
    line = []
    for d in DETECTORS:
        n = sum(sum(r["truth"].count(c) for c in four) for r in rows)
        m = sum(sum(r[d]["matched"].count(c) for c in four) for r in rows)
        line.append(f"{d} {100 * m / max(n, 1):.1f} %")
    print("\nrecall of chair, sofa, table and bed (issue 19's target 80 %): " + ", ".join(line))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--tuning-sets", type=int, default=1, help="how many of the first DIRs the thresholds were chosen on")
    ap.add_argument("--json", type=Path, default=None, help="also write every scene's boxes per detector")
    args = ap.parse_args()
    print(machine_line())
    per_set = {}
    for k, folder in enumerate(args.dirs):
        scenes = sorted(p for p in folder.iterdir() if (p / "gt.json").is_file())
        if not scenes:
            ap.error(f"{folder}: no scenes (<id>/gt.json)")
        rows = []
        for i, scene in enumerate(scenes):
            rows.append(score_scene(scene))
            print(f"\r{folder.name}: {i + 1}/{len(scenes)}", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
        per_set[str(folder)] = rows
        print_set(f"{folder} ({'tuning' if k < args.tuning_sets else 'held out'})", rows)
    if args.json is not None:
        args.json.write_text(json.dumps(per_set, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
