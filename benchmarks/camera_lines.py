"""Camera pitch and roll from the image's lines, against the scene initialiser's camera.

    python benchmarks/camera_lines.py tests/data/rendered out/rendered_heldout \\
        [--lu-python out/luvp-venv/bin/python] [--warp] [--json out/camera_lines.json]

Each DIR is a set of rendered scenes (``<id>/{image.jpg|png, gt.json, detections_gt.json}``,
made by ``benchmarks/render_scenes.py``); the first ``--tuning-sets`` (default 1) are named
tuning sets (the thresholds were chosen on them), the others held out. Rows per set:

- ``lines, K given``: :func:`holoscene.detect.vanishing.camera_from_image` with the true
  intrinsics, the people's true keypoint boxes left out;
- ``lines, image alone``: the same without intrinsics (focal length searched, else the default);
- ``photo path``: what ``holoscene reconstruct --image`` gets: the built-in detectors and the
  lines (:func:`holoscene.detect.detections_from_image`: its people's boxes left out, the focal
  length searched); its time is the whole detection;
- ``scene, true boxes``: the current camera, :func:`holoscene.scene.init.initialise_scene` on
  the true visible boxes and intrinsics (no body: a second's solve per scene);
- ``scene + lines``: the same with the lines' tilt as its measured-tilt prior (what a photo
  gets now, here with true boxes);
- ``lu-vp-detect, K given`` (with ``--lu-python``): PyPI ``lu-vp-detect`` 1.0.4 (Lu et al.,
  WACV 2017; OpenCV's LSD), run by that interpreter (a separate virtualenv, so that OpenCV stays
  out of holoscene's environment), its vertical vanishing point turned into pitch and roll.

Columns: scenes answered, median / mean |error| of pitch and roll (degrees) over the answered
scenes, share of all scenes within 1 / 2 / 5 degrees (a scene given up counts as a miss), how
often the method gave up, median CPU seconds per image (``time.process_time``: the machine these
ran on was shared, so wall time measured the other jobs; single-threaded code takes about its CPU
time on an idle core).

``--warp``: the homography test: real photos shipped with scikit-image and matplotlib (and
Debian darknet's, when scripts/setup.sh copied them) and the first set's images, each turned by
4 known camera rotations (``K R K^-1``); the estimated change of pitch and roll against the
rotation's.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

#: run by the lu-vp-detect interpreter (numpy + OpenCV, no holoscene): JSON lines in and out
_LU_WORKER = r"""
import json, sys, time
import numpy as np
from lu_vp_detect import VPDetection
for line in sys.stdin:
    job = json.loads(line)
    t = time.process_time()
    det = VPDetection(length_thresh=30, principal_point=tuple(job["pp"]), focal_length=job["focal"], seed=0)
    try:
        vps = det.find_vps(job["image"]).tolist()
        err = None
    except Exception as exc:
        vps, err = None, repr(exc)
    print(json.dumps({"vps": vps, "error": err, "seconds": time.process_time() - t}), flush=True)
"""

ROTATIONS_DEG = ((4.0, 0.0), (-4.0, 0.0), (0.0, 3.0), (3.0, -3.0))  # (d pitch, d roll)


def _scenes(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if (p / "gt.json").exists() and (p / "detections_gt.json").exists())


def _image_path(scene: Path) -> Path:
    return next(p for p in (scene / "image.png", scene / "image.jpg") if p.exists())


def _load(scene: Path):
    import numpy as np
    from PIL import Image

    rgb = np.asarray(Image.open(_image_path(scene)).convert("RGB"))
    return rgb, json.loads((scene / "gt.json").read_text()), json.loads((scene / "detections_gt.json").read_text())


def _lines(rgb, doc: dict, intr) -> tuple[tuple[float, float] | None, float, object]:
    """(pitch, roll) or None, seconds, the LinesCamera."""
    from holoscene.detect import person_boxes
    from holoscene.detect.vanishing import camera_from_image

    t = time.process_time()
    cam = camera_from_image(rgb, intr, exclude=person_boxes(doc.get("people", [])))
    return (None if cam is None else (cam.pitch, cam.roll)), time.process_time() - t, cam


def _scene_init(doc: dict, tilt) -> tuple[tuple[float, float] | None, float]:
    """The initialiser's camera from the true visible boxes (no body), with an optional prior."""
    import numpy as np

    from holoscene.io import parse_detections
    from holoscene.scene.categories import resolve_category
    from holoscene.scene.floor_solve import CameraPrior
    from holoscene.scene.init import SceneInitConfig, initialise_scene

    if not doc["objects"]:
        return None, 0.0
    t = time.process_time()
    dets = parse_detections({**doc, "people": []})
    boxes = np.array([o.bbox for o in dets.objects])
    sizes = np.array([resolve_category(o.category).size_prior for o in dets.objects])
    prior = None if tilt is None else CameraPrior(tilt.pitch, tilt.roll, tilt.pitch_sigma, tilt.roll_sigma)
    init = initialise_scene(boxes, sizes, dets.intrinsics, None, None, None, SceneInitConfig(), None, None, prior)
    return (init.pitch, init.roll), time.process_time() - t


def _lu_tilt(vps: list | None, focal: float) -> tuple[float, float] | None:
    """Pitch and roll from lu-vp-detect's three vanishing directions (rows; camera frame x right,
    y down, z forward): the one nearest the image's vertical is up or down."""
    import numpy as np

    from holoscene.camera import pitch_roll_from_up

    if not vps:
        return None
    v = np.asarray(vps, dtype=np.float64)
    v = v[np.argmax(np.abs(v[:, 1]) / np.linalg.norm(v, axis=1))]
    up = -v if v[1] > 0 else v
    return pitch_roll_from_up(up)


def _summary(errors: list[tuple[float, float] | None], seconds: list[float]) -> dict:
    import numpy as np

    answered = [e for e in errors if e is not None]
    n = len(errors)
    row = {"scenes": n, "answered": len(answered), "gave_up": n - len(answered),
           "seconds_median": float(np.median(seconds)) if seconds else float("nan")}
    for k, name in enumerate(("pitch", "roll")):
        vals = np.array([e[k] for e in answered])
        row[f"{name}_median"] = float(np.median(vals)) if len(vals) else float("nan")
        row[f"{name}_mean"] = float(np.mean(vals)) if len(vals) else float("nan")
        for lim in (1, 2, 5):
            row[f"{name}_within_{lim}"] = float((vals <= lim).sum() / n) if n else float("nan")
    return row


def _err(est: tuple[float, float] | None, gt: dict) -> tuple[float, float] | None:
    from holoscene.metrics import angle_error_deg

    if est is None:
        return None
    return angle_error_deg(est[0], gt["pitch"]), angle_error_deg(est[1], gt["roll"])


METHODS = ("lines, K given", "lines, image alone", "photo path", "scene, true boxes", "scene + lines",
           "lu-vp-detect, K given")


def _photo_path(rgb) -> tuple[tuple[float, float] | None, float, dict]:
    """The product's photo path: the built-in detectors and the lines (``detections_from_image``)."""
    from holoscene.detect import detections_from_image

    t = time.process_time()
    doc = detections_from_image(rgb)
    tilt = doc.get("camera_tilt")
    return (None if tilt is None else (tilt["pitch"], tilt["roll"])), time.process_time() - t, doc


def _estimate_scene(scene: Path, lu: subprocess.Popen | None, methods: list[str]) -> tuple[dict, dict, dict]:
    """(estimates, seconds, record) of the chosen methods on one scene."""
    from holoscene.camera import Intrinsics

    rgb, gt, doc = _load(scene)
    cam = gt["camera"]
    h, w = rgb.shape[:2]
    intr = Intrinsics(cam["fx"], cam["fy"], cam["cx"], cam["cy"], w, h)
    est: dict[str, tuple | None] = {}
    times: dict[str, float] = {}
    rec = {"scene": scene.name, "truth_deg": [math.degrees(cam["pitch"]), math.degrees(cam["roll"])],
           "focal_true": cam["fx"], "focal_default": Intrinsics.default_for_image(w, h).fx}
    lines_cam = None
    if "lines, K given" in methods or "scene + lines" in methods:
        est["lines, K given"], times["lines, K given"], lines_cam = _lines(rgb, doc, intr)
    if "lines, image alone" in methods:
        est["lines, image alone"], times["lines, image alone"], alone = _lines(rgb, doc, None)
        rec["focal_found"] = None if alone is None or not alone.focal_found else alone.focal_px
    if "photo path" in methods:
        est["photo path"], times["photo path"], found = _photo_path(rgb)
        rec["photo_focal"] = found.get("camera", {}).get("fx")
    if "scene, true boxes" in methods:
        est["scene, true boxes"], times["scene, true boxes"] = _scene_init(doc, None)
    if "scene + lines" in methods:
        est["scene + lines"], t_f = _scene_init(doc, lines_cam)
        times["scene + lines"] = t_f + times["lines, K given"]
    if "lu-vp-detect, K given" in methods:
        lu.stdin.write(json.dumps({"image": str(_image_path(scene)), "focal": cam["fx"],
                                   "pp": [cam["cx"], cam["cy"]]}) + "\n")
        lu.stdin.flush()
        out = json.loads(lu.stdout.readline())
        est["lu-vp-detect, K given"] = _lu_tilt(out["vps"], cam["fx"])
        times["lu-vp-detect, K given"] = out["seconds"]
    return est, times, rec


def run_set(folder: Path, lu: subprocess.Popen | None, methods: list[str]) -> tuple[dict, list[dict]]:
    """The chosen methods on every scene of one set: (rows by method, per-scene records)."""
    errors: dict[str, list] = {m: [] for m in methods}
    seconds: dict[str, list] = {m: [] for m in methods}
    records = []
    for scene in _scenes(folder):
        est, times, rec = _estimate_scene(scene, lu, methods)
        truth = json.loads((scene / "gt.json").read_text())["camera"]
        for m in methods:
            errors[m].append(_err(est[m], truth))
            if est[m] is not None or m.startswith("lines") or m == "photo path":
                seconds[m].append(times[m])
            rec[m] = None if est[m] is None else [math.degrees(v) for v in est[m]]
        records.append(rec)
        print(f"  {folder.name}/{scene.name}: " + ", ".join(
            f"{m}: " + ("gave up" if errors[m][-1] is None else f"{errors[m][-1][0]:.2f}/{errors[m][-1][1]:.2f}")
            for m in methods), file=sys.stderr)
    return {m: _summary(errors[m], seconds[m]) for m in methods}, records


def _photos(first_set: Path | None) -> list[tuple[str, object]]:
    """(name, (H, W, 3) uint8) real photos that ship in packages, then the first set's images."""
    import numpy as np
    from PIL import Image

    out = []
    try:
        from skimage import data

        for name in ("astronaut", "coffee", "chelsea", "rocket", "camera", "brick", "text", "coins"):
            img = getattr(data, name)()
            out.append((name, np.repeat(img[..., None], 3, axis=2) if img.ndim == 2 else img[..., :3]))
        out.append(("stereo_motorcycle", data.stereo_motorcycle()[0]))
    except ImportError:
        print("scikit-image missing: its photos are skipped", file=sys.stderr)
    try:
        import matplotlib.cbook

        with matplotlib.cbook.get_sample_data("grace_hopper.jpg") as f:
            out.append(("grace_hopper", np.asarray(Image.open(f).convert("RGB"))))
    except (ImportError, OSError):
        print("matplotlib's grace_hopper.jpg missing: skipped", file=sys.stderr)
    from holoscene.detect.models import models_dir

    for name in ("person.jpg", "dog.jpg"):
        path = models_dir() / "test-photos" / name
        if path.exists():
            out.append((name, np.asarray(Image.open(path).convert("RGB"))))
    if first_set is not None:
        out += [(f"rendered {s.name}", _load(s)[0]) for s in _scenes(first_set)]
    return out


def run_warp(first_set: Path | None) -> dict:
    """The homography test: |estimated - true change| of pitch and roll (degrees) per rotation."""
    import numpy as np

    from holoscene.camera import Intrinsics
    from holoscene.detect.lines import detect_segments_multiscale
    from holoscene.detect.vanishing import camera_from_segments
    from holoscene.synth.rotated_photo import (
        rotate_photo,
        rotated_tilt,
        segments_inside,
        tilt_rotation,
    )

    rows = {"real": [], "rendered": []}
    gave_up = {"real": 0, "rendered": 0}
    photos = _photos(first_set)
    for name, rgb in photos:
        kind = "rendered" if name.startswith("rendered") else "real"
        h, w = rgb.shape[:2]
        intr = Intrinsics.default_for_image(w, h)
        before = camera_from_segments(detect_segments_multiscale(rgb), intr, True)
        for dp, dr in ROTATIONS_DEG:
            rot = tilt_rotation(math.radians(dp), math.radians(dr))
            if before is None:
                gave_up[kind] += 1
                continue
            turned, valid = rotate_photo(rgb, intr, rot)
            after = camera_from_segments(segments_inside(detect_segments_multiscale(turned), valid), intr, True)
            if after is None:
                gave_up[kind] += 1
                continue
            want = rotated_tilt(before.pitch, before.roll, rot)
            rows[kind].append((abs(math.degrees(after.pitch - want[0])), abs(math.degrees(after.roll - want[1]))))
            print(f"  warp {name} d pitch {dp:+.0f} d roll {dr:+.0f}: error {rows[kind][-1][0]:.2f} / "
                  f"{rows[kind][-1][1]:.2f} deg", file=sys.stderr)
        print(f"  warp {name}: " + ("gave up on the original" if before is None else "done"), file=sys.stderr)
    out = {}
    for kind, found in rows.items():
        vals = np.array(found).reshape(-1, 2)
        total = len(vals) + gave_up[kind]
        out[kind] = {"photos": sum(1 for n, _ in photos if (n.startswith("rendered")) == (kind == "rendered")),
                     "pairs": total, "gave_up": gave_up[kind],
                     "pitch_median": float(np.median(vals[:, 0])) if len(vals) else float("nan"),
                     "roll_median": float(np.median(vals[:, 1])) if len(vals) else float("nan"),
                     "within_1_5": float(((vals[:, 0] <= 1.5) & (vals[:, 1] <= 1.5)).sum() / max(total, 1)),
                     "within_1_5_answered": float(((vals[:, 0] <= 1.5) & (vals[:, 1] <= 1.5)).mean()) if len(vals)
                     else float("nan")}
    return out


def _print_table(results: dict) -> None:
    print("| set | method | answered | pitch median / mean | roll median / mean | pitch within 1 / 2 / 5 | "
          "roll within 1 / 2 / 5 | gave up | CPU s / image |")
    print("|---|---|---|---|---|---|---|---|---|")
    for set_name, rows in results.items():
        for method, r in rows.items():
            print(f"| {set_name} | {method} | {r['answered']}/{r['scenes']} | {r['pitch_median']:.2f} / {r['pitch_mean']:.2f} "
                  f"| {r['roll_median']:.2f} / {r['roll_mean']:.2f} | "
                  + " / ".join(f"{100 * r[f'pitch_within_{k}']:.0f}" for k in (1, 2, 5)) + " % | "
                  + " / ".join(f"{100 * r[f'roll_within_{k}']:.0f}" for k in (1, 2, 5)) + " % | "
                  f"{100 * r['gave_up'] / max(r['scenes'], 1):.0f} % | {r['seconds_median']:.3f} |")


def _print_focal_table(records: dict) -> None:
    """The focal length each row without a known one hands on (the lines' when reported, else
    the default 0.6 x the diagonal) against the truth: |f / f_true - 1|, over every scene."""
    import numpy as np

    print("\n| set | focal length from | scenes | reported by the lines | median error | within 10 / 20 % "
          "| beyond 40 % |")
    print("|---|---|---|---|---|---|---|")
    for set_name, recs in records.items():
        for key, label in (("focal_found", "lines, image alone"), ("photo_focal", "photo path"), (None, "default")):
            if key is not None and not any(key in r for r in recs):
                continue
            used = [(r.get(key) if key else None) or r["focal_default"] for r in recs]
            err = np.array([abs(f / r["focal_true"] - 1.0) for f, r in zip(used, recs)])
            reported = sum(1 for r in recs if key and r.get(key))
            print(f"| {set_name} | {label} | {len(recs)} | {reported} | {100 * np.median(err):.1f} % | "
                  f"{100 * np.mean(err <= 0.1):.0f} / {100 * np.mean(err <= 0.2):.0f} % | {100 * np.mean(err > 0.4):.0f} % |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dirs", nargs="*", type=Path, help="rendered scene sets; the first is the tuning set")
    parser.add_argument("--tuning-sets", type=int, default=1,
                        help="how many of the leading DIRs are tuning sets (0: all held out)")
    parser.add_argument("--lu-python", help="an interpreter with lu-vp-detect installed (compared side by side)")
    parser.add_argument("--methods", default=";".join(m for m in METHODS if not m.startswith("lu")),
                        help=f"rows separated by ';' among {list(METHODS)} (lu-vp-detect needs --lu-python)")
    parser.add_argument("--warp", action="store_true", help="also the homography test on real photos")
    parser.add_argument("--json", type=Path, help="write the rows and per-scene records here")
    args = parser.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(";") if m.strip()]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        parser.error(f"--methods: unknown {unknown}; known: {list(METHODS)}")
    if args.lu_python and "lu-vp-detect, K given" not in methods:
        methods.append("lu-vp-detect, K given")
    lu = None
    if args.lu_python:
        lu = subprocess.Popen([args.lu_python, "-c", _LU_WORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    results, records = {}, {}
    try:
        for k, folder in enumerate(args.dirs):
            name = f"{folder} ({'tuning' if k < args.tuning_sets else 'held out'}, {len(_scenes(folder))} scenes)"
            results[name], records[name] = run_set(folder, lu, methods)
    finally:
        if lu is not None:
            lu.stdin.close()
            lu.wait(timeout=30)
    _print_table(results)
    _print_focal_table(records)
    warp = None
    if args.warp:
        warp = run_warp(args.dirs[0] if args.dirs else None)
        print("\n| homography test | photos | pairs | gave up | |d pitch| error median | |d roll| error median "
              "| both within 1.5 deg (of all / of answered) |")
        print("|---|---|---|---|---|---|---|")
        for kind, r in warp.items():
            print(f"| {kind} | {r['photos']} | {r['pairs']} | {r['gave_up']} | {r['pitch_median']:.2f} | "
                  f"{r['roll_median']:.2f} | {100 * r['within_1_5']:.0f} / {100 * r['within_1_5_answered']:.0f} % |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"rows": results, "scenes": records, "warp": warp}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
