"""Are the camera's spreads in result.json honest? Pitch, roll and camera height errors of the
scene initialiser against the spreads it reports (``camera.pitch_sigma``, ``camera.roll_sigma``,
``floor.height_sigma``: :func:`holoscene.reconstruct.camera_sigmas`), on the synthetic scenes of
``benchmarks/scene_fit.py`` (detections only, no camera tilt; Stage II off: it does not change
the camera).

    python benchmarks/camera_sigma.py --scenes 30 --first-seed 100 --jobs 2

Prints one row per interaction stratum and one for all: the median absolute error, the median
reported spread and the share of errors within one and two spreads (a calibrated Gaussian
spread: 68 % and 95 %; more means the spread is wider than the errors). Seeds 100-129 are the
held-out range of the scene benchmark (nothing is tuned on them); 0-29 the training range.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _one(seed: int) -> dict:
    import torch

    from holoscene.body.anny_model import get_anny_body
    from holoscene.fit_body import fit_people
    from holoscene.reconstruct import ReconstructConfig, camera_sigmas, reconstruct
    from holoscene.synth.scene import make_scene

    torch.set_num_threads(1)
    model = get_anny_body()
    config = replace(ReconstructConfig(), stage2=False)
    scene = make_scene(seed, model)
    rec = reconstruct(scene.detections, model, config, body_result=fit_people(scene.detections, model, config.body))
    sp, sr, sh = camera_sigmas(rec)
    init = rec.scene_init
    return {"seed": seed, "stratum": scene.interaction, "pitch": (init.pitch - scene.pitch, sp),
            "roll": (init.roll - scene.roll, sr), "height": (scene.floor_y - init.floor_y, sh)}


def _row(name: str, rows: list[dict]) -> str:
    cells = [f"{name:16s}{len(rows):4d}"]
    for key, scale in (("pitch", 180 / math.pi), ("roll", 180 / math.pi), ("height", 100.0)):
        pairs = [r[key] for r in rows if r[key][1] is not None]
        if not pairs:
            cells.append(f"{'-':>34s}")
            continue
        err, sig = np.abs([p[0] for p in pairs]), np.array([p[1] for p in pairs])
        cells.append(f"{scale * np.median(err):8.2f}{scale * np.median(sig):8.2f}{100 * np.mean(err < sig):9.0f}"
                     f"{100 * np.mean(err < 2 * sig):9.0f}")
    return "".join(cells)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=30)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=1, help="scenes run side by side in worker processes")
    args = ap.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.scenes)
    if args.jobs > 1:
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            rows = pool.map(_one, seeds)
    else:
        rows = [_one(s) for s in seeds]
    print(f"seeds {seeds.start}-{seeds.stop - 1}; per quantity: median |error|, median spread, % within 1 and 2 spreads")
    print(f"{'stratum':16s}{'n':>4s}" + "".join(f"{q:>34s}" for q in ("pitch (deg)", "roll (deg)", "height (cm)")))
    for stratum in sorted({r["stratum"] for r in rows}):
        print(_row(stratum, [r for r in rows if r["stratum"] == stratum]))
    print(_row("all", rows))


if __name__ == "__main__":
    main()
