"""Time per image of each built-in detector model (median over repeats), as a table.

    python benchmarks/detect.py [--repeats 20] [--threads 2]

Rows: first each model's invoke alone (the TFLite runtime on a fixed tensor), then end to end
on photos (decoding; detect_people with the lite, full and heavy landmark models; detect_objects;
detections_from_image) for scikit-image's astronaut (512 x 512), matplotlib's Grace Hopper
(512 x 600) and the astronaut upscaled to a 12-megapixel phone-sized photo (4000 x 3000 px).
Needs the [detect] extra and the models (python -m holoscene.detect.fetch).
"""

from __future__ import annotations

import argparse
import io
import statistics
import time
from collections.abc import Callable

import numpy as np
from machine_info import machine_line
from PIL import Image


def median_ms(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    fn()  # warm-up: model load, allocation
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), float(np.percentile(times, 90))


def photos() -> dict[str, np.ndarray]:
    import skimage.data
    from matplotlib import cbook

    astronaut = skimage.data.astronaut()
    with cbook.get_sample_data("grace_hopper.jpg") as fh:
        hopper = np.asarray(Image.open(fh).convert("RGB"))
    big = np.asarray(Image.fromarray(astronaut).resize((4000, 3000), Image.BICUBIC))
    return {"astronaut 512x512": astronaut, "grace_hopper 512x600": hopper, "astronaut 4000x3000": big}


def model_rows(repeats: int, threads: int) -> list[tuple[str, str, float, float]]:
    """The runtime alone: one invoke of each model on a fixed random tensor."""
    from holoscene.detect.runtime import load_model

    rng = np.random.default_rng(0)
    rows = []
    for name in ("pose_detection.tflite", "pose_landmark_lite.tflite", "pose_landmark_full.tflite",
                 "pose_landmark_heavy.tflite", "object_detection_ssd_mobilenetv2_oidv4_fp16.tflite"):
        model = load_model(name, threads)
        tensor = rng.uniform(-1, 1, model.input_shape).astype(np.float32)
        med, p90 = median_ms(lambda m=model, t=tensor: m.run(t), repeats)
        rows.append((f"{model.input_shape[1]}x{model.input_shape[2]} tensor", f"invoke {name}", med, p90))
    return rows


def image_rows(repeats: int, threads: int) -> list[tuple[str, str, float, float]]:
    """End to end on photos: decoding, pre/post-processing included."""
    from holoscene.detect import (
        ObjectConfig,
        PoseConfig,
        detect_objects,
        detect_people,
        detections_from_image,
        load_image,
    )

    pose_cfg = {m: PoseConfig(landmark_model=m, num_threads=threads) for m in ("lite", "full", "heavy")}
    obj_cfg = ObjectConfig(num_threads=threads)
    rows = []
    for name, image in photos().items():
        buf = io.BytesIO()
        Image.fromarray(image).save(buf, "JPEG", quality=90)
        jpeg = buf.getvalue()
        cases = {
            "load_image (JPEG decode)": lambda data=jpeg: load_image(data),
            **{f"detect_people ({m} landmarks)": (lambda m=m, im=image: detect_people(im, pose_cfg[m]))
               for m in ("lite", "full", "heavy")},
            "detect_objects (OIDv4 SSD)": lambda im=image: detect_objects(im, obj_cfg),
            "detections_from_image (full + SSD)": (
                lambda im=image: detections_from_image(im, pose_cfg["full"], obj_cfg)),
        }
        for case, fn in cases.items():
            med, p90 = median_ms(fn, repeats)
            rows.append((name, case, med, p90))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    models, images = model_rows(args.repeats, args.threads), image_rows(args.repeats, args.threads)
    rows = models + images
    # ratio: a model's invoke vs the full landmark model's; a photo step vs the same step on the
    # first (512 x 512) photo
    base = {case: med for name, case, med, _ in images if name == images[0][0]}
    full = next(med for _, case, med, _ in rows if case == "invoke pose_landmark_full.tflite")
    print(machine_line())
    print(f"threads={args.threads} repeats={args.repeats}")
    print(f"{'input':<22} {'step':<58} {'median ms':>10} {'p90 ms':>8} {'ratio':>6}")
    for name, case, med, p90 in rows:
        ratio = med / (full if case.startswith("invoke") else base[case])
        print(f"{name:<22} {case:<58} {med:>10.1f} {p90:>8.1f} {ratio:>6.2f}")


if __name__ == "__main__":
    main()
