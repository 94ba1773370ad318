"""Accuracy of the grid signed distance under non-uniform scaling, against
``trimesh.proximity.signed_distance`` on the exactly scaled mesh.

    python benchmarks/sdf_accuracy.py [--resolution 48] [--points 2000]

For a few templates placed in boxes of very different aspect ratios and a yaw, prints the
absolute error (mm: median, 90th percentile, max) for points near the surface (|d| < 5 cm) and
far from it (5-50 cm), and the share of points more than 1 cm from the surface whose sign is
wrong. Uses the on-disk grid cache ($HOLOSCENE_CACHE_DIR).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from machine_info import machine_line

from holoscene.scene.sdf import load_or_build, signed_distance_to_boxes, stack_grids  # noqa: E402
from holoscene.scene.templates import builtin_templates  # noqa: E402

CASES = (("chair", (0.5, 0.9, 0.6)), ("table", (1.6, 0.7, 0.8)), ("sofa", (2.2, 0.85, 0.9)),
         ("bookshelf", (0.9, 1.8, 0.3)), ("bed", (1.6, 0.6, 2.1)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--resolution", type=int, default=48)
    ap.add_argument("--points", type=int, default=2000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    print(machine_line())
    print(f"grid {args.resolution}^3; errors in mm; sign: share wrong among points > 1 cm from the surface")
    print(f"{'template':18s} {'size (m)':>16s} {'near med':>9s} {'p90':>6s} {'max':>6s} {'far med':>8s} {'p90':>6s}"
          f" {'max':>6s} {'sign':>7s} {'build s':>8s}")
    for category, size in CASES:
        template = builtin_templates(category)[0]
        t0 = time.perf_counter()
        grids, h = stack_grids([load_or_build(template, args.resolution)])
        build = time.perf_counter() - t0
        size_a, yaw, centre = np.array(size), 0.7, np.array([0.3, -1.0, -3.0])
        mesh = template.to_trimesh()
        mesh.apply_scale(size_a)
        mesh.apply_transform(trimesh.transformations.rotation_matrix(yaw, [0, 1, 0]))
        mesh.apply_translation(centre)
        near = mesh.sample(args.points, seed=0) + rng.normal(0, 0.02, (args.points, 3))
        far_dir = rng.normal(size=(args.points, 3))
        far = mesh.sample(args.points, seed=1) + far_dir / np.linalg.norm(far_dir, axis=1, keepdims=True) \
            * rng.uniform(0.05, 0.5, (args.points, 1))
        pts = np.concatenate([near, far])
        ref = -trimesh.proximity.signed_distance(mesh, pts)
        d = signed_distance_to_boxes(torch.tensor(pts, dtype=torch.float32), grids, h,
                                     torch.tensor(centre[None], dtype=torch.float32),
                                     torch.tensor(size_a[None], dtype=torch.float32),
                                     torch.tensor([yaw], dtype=torch.float32))[0].numpy()
        err = 1000 * np.abs(d - ref)
        is_near = np.abs(ref) < 0.05
        is_far = (np.abs(ref) >= 0.05) & (np.abs(ref) < 0.5)
        clear = np.abs(ref) > 0.01
        sign = np.mean(np.sign(d[clear]) != np.sign(ref[clear]))
        row = [np.median(err[is_near]), np.percentile(err[is_near], 90), err[is_near].max(),
               np.median(err[is_far]), np.percentile(err[is_far], 90), err[is_far].max()]
        print(f"{template.name:18s} {str(size):>16s} " + " ".join(f"{v:6.1f}" for v in row)
              + f" {100 * sign:6.2f}% {build:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
