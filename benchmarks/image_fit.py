"""The photo path end to end on rendered scenes with exact ground truth (benchmarks/render_scenes.py).

    python benchmarks/image_fit.py DIR [--jobs 1] [--threads 1] [--rows photo gt gt_default_camera truth]
                                   [--no-check] [--limit N] [--scenes ID ...] [--save FILE]
    python benchmarks/image_fit.py --load FILE [FILE ...]     # the tables of saved runs, merged

Rows (each a full reconstruction of every scene, Stage I + II, as ``holoscene reconstruct``):

- ``photo``: the built-in detectors on the image (``holoscene.detect.detections_from_image``),
  the default camera (f = 0.6 x the image diagonal, unless the lines find it), then the fit:
  what a user's photo gets;
- ``gt``: ``detections_gt.json``: the true visible boxes, the true keypoints and the true
  intrinsics (the geometry alone);
- ``gt_default_camera``: the same without the intrinsics (the default focal, as a photo gets);
- ``truth``: no reconstruction: the ground truth itself through the physics check (the true
  bodies from their parameters, the true furniture meshes of the catalogue under their true
  boxes): a reconstruction can pass the check only where the truth does (the check's columns
  and failure classes; the detection columns count the truth as found). Not among the default
  rows: it reads the renderer's furniture catalogues (``bash scripts/setup_benchmarks.sh``).

Columns: people (ground truth at least 10 % visible), person recall (%) and false people per
image, 2D IoU >= 0.5 of *keypoint boxes* (the box of a person's keypoints inside the image,
COCO-17, big toes and heels, confidence >= 0.3 for detections, against the same box of the
true keypoints: a detector gives keypoints, not a silhouette); furniture recall and precision
(%, 2D IoU >= 0.5 with the visible box, same category; per category in a second table);
fitted: scenes with a reconstruction; mean |pitch| and |roll| error (degrees) and camera
height error (cm) over fitted scenes; 3D IoU (%) of the matched objects (world boxes, as
benchmarks/scene_fit.py); PJE and p-PJE (mm, camera frame) of the matched people; physics
check pass rate (%, ``physics_check.check_scene`` on the scene as a reconstruction writes it)
and share free of hard failures (hard_free, %: the classes of ``benchmarks/scene_fit.py``), with
a count of the fitted scenes per failure class; median seconds per stage. The same columns per stratum (how many people of the ground truth are
countable: 0, 1 or 2), and person recall, PJE and p-PJE per interaction of the true person
(stand, sit, hand_on_table, crouch).
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import sys
import time
import traceback
from collections import Counter
from functools import partial
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from machine_info import machine_line

from holoscene.body.keypoints import INDEX
from holoscene.io import Detections, parse_detections
from holoscene.metrics import angle_error_deg, iou_2d, iou_3d, p_pje_mm, pje_mm
from holoscene.scene.categories import resolve_category

ROWS = ("photo", "gt", "gt_default_camera", "truth")
DEFAULT_ROWS = ROWS[:3]  # the truth row reads the renderer's catalogues, which a copy of a set may lack
MIN_VISIBLE, MIN_VISIBLE_PX = 0.1, 200  # as render_scenes.countable
#: keypoints of the person boxes used for matching (MediaPipe has no small toes)
BOX_KEYPOINTS = np.array([i for n, i in INDEX.items() if "small_toe" not in n])


def countable(entry: dict) -> bool:
    return entry["bbox"] is not None and entry["visible_fraction"] >= MIN_VISIBLE and \
        entry["visible_pixels"] >= MIN_VISIBLE_PX


def keypoint_box(keypoints: np.ndarray, width: int, height: int, min_conf: float = 0.3) -> np.ndarray | None:
    """(4,) box of the (23, 3) keypoints inside the image with confidence >= ``min_conf``."""
    k = np.asarray(keypoints)[BOX_KEYPOINTS]
    ok = (k[:, 2] >= min_conf) & (k[:, 0] >= 0) & (k[:, 0] <= width) & (k[:, 1] >= 0) & (k[:, 1] <= height)
    if ok.sum() < 2:
        return None
    return np.array([k[ok, 0].min(), k[ok, 1].min(), k[ok, 0].max(), k[ok, 1].max()])


def greedy_match(pred: list, truth: list, threshold: float = 0.5) -> dict[int, int]:
    """{prediction index: truth index}: pairs by decreasing 2D IoU, each used once, IoU >= threshold.
    ``pred`` / ``truth``: (4,) boxes or None."""
    pairs = sorted(((iou_2d(p, t), i, j) for i, p in enumerate(pred) for j, t in enumerate(truth)
                    if p is not None and t is not None), reverse=True)
    out: dict[int, int] = {}
    used: set[int] = set()
    for iou, i, j in pairs:
        if iou < threshold:
            break
        if i not in out and j not in used:
            out[i] = j
            used.add(j)
    return out


def image_path(folder: Path) -> Path:
    for name in ("image.png", "image.jpg"):
        if (folder / name).exists():
            return folder / name
    raise FileNotFoundError(f"no image.png or image.jpg in {folder}")


def row_detections(folder: Path, row: str) -> tuple[Detections | None, float]:
    """The row's detections (None: nothing detected) and the detectors' seconds."""
    if row == "photo":
        from holoscene import detect

        t = time.perf_counter()
        doc = detect.detections_from_image(detect.load_image(image_path(folder).read_bytes()))
        seconds = time.perf_counter() - t
        if not doc["people"] and not doc["objects"]:
            return None, seconds
        return parse_detections(doc), seconds
    doc = json.loads((folder / "detections_gt.json").read_text())
    if row == "gt_default_camera":
        doc.pop("camera", None)
    if not doc["people"] and not doc["objects"]:
        return None, 0.0
    return parse_detections(doc), 0.0


def score_detections(dets: Detections | None, gt: dict) -> dict:
    """Matching of the detected people and objects to the countable ground truth."""
    w, h = gt["image_size"]
    true_people = [p for p in gt["people"] if countable(p)]
    true_objects = [o for o in gt["objects"] if countable(o)]
    people = [] if dets is None else list(dets.people)
    objects = [] if dets is None else list(dets.objects)
    gt_boxes = [keypoint_box(np.c_[np.array(p["keypoints2d"]["uv"]), np.ones(23)], w, h) for p in true_people]
    person_match = greedy_match([keypoint_box(p.keypoints, w, h) for p in people], gt_boxes)
    object_match: dict[int, int] = {}
    cats = [resolve_category(o.category).name for o in objects]
    for category in {o["category"] for o in true_objects} | set(cats):
        pi = [i for i, c in enumerate(cats) if c == category]
        ti = [j for j, o in enumerate(true_objects) if o["category"] == category]
        m = greedy_match([objects[i].bbox for i in pi], [true_objects[j]["bbox"] for j in ti])
        object_match.update({pi[a]: ti[b] for a, b in m.items()})
    return {"true_people": true_people, "true_objects": true_objects, "person_match": person_match,
            "object_match": object_match, "pred_people": len(people), "pred_categories": cats}


def run_scene(folder: Path, rows: tuple[str, ...], threads: int, check: bool) -> dict[str, dict]:
    """Every row on one scene: its scores, errors and timings."""
    from holoscene.body.anny_model import get_anny_body
    from holoscene.reconstruct import ReconstructConfig, reconstruct

    torch.set_num_threads(threads)
    model = get_anny_body()
    gt = json.loads((folder / "gt.json").read_text())
    out = {}
    for row in rows:
        if row == "truth":
            out[row] = truth_row(folder, gt, model, check)
            continue
        dets, detect_s = row_detections(folder, row)
        rec_row = {"scene": folder.name, "detect": detect_s, **score_detections(dets, gt)}
        if dets is not None:
            try:
                rec = reconstruct(dets, model, ReconstructConfig())
            except Exception as exc:  # noqa: BLE001 - a crash is a result: counted as "failed"
                logging.getLogger("image_fit").warning("%s %s: reconstruct failed: %r", folder.name, row, exc)
                rec_row["error"] = repr(exc)
                rec_row["traceback"] = traceback.format_exc()  # saved with --save, for the report
            else:
                rec_row.update(reconstruction_errors(rec, gt, rec_row, model, check))
        out[row] = rec_row
    return out


def truth_row(folder: Path, gt: dict, model, check: bool) -> dict:
    """The ``truth`` row of one scene: the physics check on its ground truth (true bodies, the
    rendered furniture meshes under their true boxes, as shells:
    :func:`render_scenes.catalogue_check_config`; needs the catalogues the renderer read)."""
    from render_scenes import Placed, catalogue_check_config, check_mesh, load_catalogue
    from scene_fit import body_check_mesh, check_metrics

    import physics_check
    from holoscene.body.model import BodyParams
    from holoscene.camera import world_from_cam

    scores = score_detections(None, gt)
    row = {"scene": folder.name, "detect": 0.0, **scores, "pred_people": len(scores["true_people"]),
           "person_match": {j: j for j in range(len(scores["true_people"]))},
           "object_match": {j: j for j in range(len(scores["true_objects"]))},
           "pred_categories": [o["category"] for o in scores["true_objects"]]}
    if not check:
        return row
    catalogue = {m.key: m for m in load_catalogue()}
    rot = world_from_cam(gt["camera"]["pitch"], gt["camera"]["roll"]).numpy()
    meshes = []
    for k, o in enumerate(gt["objects"]):
        piece = Placed(catalogue[o["model"]["key"]], np.array(o["center_world"]), np.array(o["size"]), float(o["yaw"]))
        meshes.append(check_mesh(piece, f"object:{k}_{piece.model.category}"))
    for k, person in enumerate(gt["people"]):
        params = BodyParams(*(torch.tensor(person["params"][n], dtype=torch.float32)
                              for n in ("global_orient", "transl", "body_pose", "shape")))
        with torch.no_grad():
            verts = model(params).vertices[0].double().numpy() @ rot.T
        meshes.append(body_check_mesh("body" if k == 0 else f"body:{k}", verts, model.faces.numpy()))
    t = time.perf_counter()
    result = check_metrics(physics_check.Scene(tuple(meshes), float(gt["floor_y"])), catalogue_check_config())
    row.update(check_pass=result["check_pass"], hard_free=result["hard_free"], failures=result["failures"],
               t_check=time.perf_counter() - t)
    return row


def reconstruction_errors(rec, gt: dict, scores: dict, model, check: bool) -> dict:
    cam = gt["camera"]
    snap = rec.scene
    row = {"fitted": True, "pitch_deg": angle_error_deg(snap.pitch, cam["pitch"]),
           "roll_deg": angle_error_deg(snap.roll, cam["roll"]),
           "height_cm": 100 * abs(snap.floor_y - gt["floor_y"]),
           **{f"t_{k}": v for k, v in rec.timings.items()}}
    row["iou3d"] = [iou_3d((snap.centre[i], snap.size[i], snap.yaw[i]),
                           (np.array(scores["true_objects"][j]["center_world"]),
                            np.array(scores["true_objects"][j]["size"]), scores["true_objects"][j]["yaw"]))
                    for i, j in scores["object_match"].items()]
    pje, ppje, truth_index = [], [], []
    for body, det_index in zip(rec.bodies, rec.people_index):
        j = scores["person_match"].get(det_index)
        if j is not None:
            truth = np.array(scores["true_people"][j]["keypoints3d"]["xyz"])
            pje.append(pje_mm(body.keypoints, truth))
            ppje.append(p_pje_mm(body.keypoints, truth))
            truth_index.append(j)
    row["pje"], row["ppje"], row["pje_truth"] = pje, ppje, truth_index
    if check:
        from scene_fit import check_metrics, physics_scene

        import physics_check

        t = time.perf_counter()
        verts = rec.bodies[0].vertices if rec.bodies else None
        faces = model.faces.numpy() if rec.bodies else None
        try:
            others = tuple(b.vertices for b in rec.bodies[1:])  # every person, as the product writes the scene
            result = check_metrics(physics_scene(snap, verts, rec.templates, faces, others), physics_check.CheckConfig())
        except physics_check.SceneInputError as exc:  # the check refuses the scene (a flat box): it fails
            logging.getLogger("image_fit").warning("%s: the physics check refused the scene: %s", scores["scene"], exc)
            row["check_error"] = f"{exc} (box sizes {np.round(np.asarray(snap.size), 4).tolist()})"
            result = {"check_pass": 0.0, "hard_free": 0.0, "failures": ["check refused"]}
        row["check_pass"] = result["check_pass"]
        row["hard_free"] = result["hard_free"]
        row["failures"] = result["failures"]
        row["t_check"] = time.perf_counter() - t
    return row


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else float("nan")


def summarise(rows: list[dict]) -> dict:
    n_people = sum(len(r["true_people"]) for r in rows)
    matched = sum(len(r["person_match"]) for r in rows)
    false_people = sum(r["pred_people"] - len(r["person_match"]) for r in rows)
    n_obj = sum(len(r["true_objects"]) for r in rows)
    n_pred = sum(len(r["pred_categories"]) for r in rows)
    obj_matched = sum(len(r["object_match"]) for r in rows)
    fitted = [r for r in rows if r.get("fitted")]
    return {
        "scenes": len(rows), "people": n_people,
        "person_recall": 100 * matched / n_people if n_people else float("nan"),
        "false_people": false_people / len(rows),
        "objects": n_obj, "furn_recall": 100 * obj_matched / n_obj if n_obj else float("nan"),
        "furn_precision": 100 * obj_matched / n_pred if n_pred else float("nan"),
        "fitted": len(fitted), "failed": sum("error" in r for r in rows),
        "pitch_deg": _mean([r["pitch_deg"] for r in fitted]), "roll_deg": _mean([r["roll_deg"] for r in fitted]),
        "height_cm": _mean([r["height_cm"] for r in fitted]),
        "iou3d": 100 * _mean([v for r in fitted for v in r["iou3d"]]),
        "pje_mm": _mean([v for r in fitted for v in r["pje"]]), "ppje_mm": _mean([v for r in fitted for v in r["ppje"]]),
        "check_pass": _mean([r["check_pass"] for r in rows if "check_pass" in r]),  # fitted ones (and the truth)
        "hard_free": _mean([r["hard_free"] for r in rows if "hard_free" in r]),
        "check_refused": sum("check_error" in r for r in fitted),
    }


def per_category(rows: list[dict]) -> dict[str, tuple[int, int, int]]:
    """{category: (ground truth, predictions, matches)}."""
    out: dict[str, list[int]] = {}
    for r in rows:
        for o in r["true_objects"]:
            out.setdefault(o["category"], [0, 0, 0])[0] += 1
        for c in r["pred_categories"]:
            out.setdefault(c, [0, 0, 0])[1] += 1
        for j in r["object_match"].values():
            out[r["true_objects"][j]["category"]][2] += 1
    return {k: tuple(v) for k, v in sorted(out.items())}


def people_stratum(row: dict) -> str:
    """A scene's stratum: how many people of the ground truth are countable (0, 1 or 2)."""
    n = len(row["true_people"])
    return f"{n} {'person' if n == 1 else 'people'}"


def per_interaction(rows: list[dict]) -> dict[str, dict]:
    """{interaction of the true person: people, person recall %, PJE and p-PJE (mm) of the
    matched people in fitted scenes}. Rows saved before ``pje_truth`` existed give no PJE."""
    out: dict[str, dict] = {}
    for r in rows:
        matched = set(r["person_match"].values())
        for j, person in enumerate(r["true_people"]):
            cell = out.setdefault(person["interaction"], {"people": 0, "found": 0, "pje": [], "ppje": []})
            cell["people"] += 1
            cell["found"] += j in matched
        if r.get("fitted"):
            for j, pje, ppje in zip(r.get("pje_truth", []), r["pje"], r["ppje"]):
                cell = out[r["true_people"][j]["interaction"]]
                cell["pje"].append(pje)
                cell["ppje"].append(ppje)
    return {k: {"people": v["people"], "person_recall": 100 * v["found"] / v["people"], "pje_n": len(v["pje"]),
                "pje_mm": _mean(v["pje"]), "ppje_mm": _mean(v["ppje"])} for k, v in sorted(out.items())}


SUMMARY_COLUMNS = ("scenes", "people", "person_recall", "false_people", "objects", "furn_recall", "furn_precision",
                   "fitted", "failed", "pitch_deg", "roll_deg", "height_cm", "iou3d", "pje_mm", "ppje_mm", "check_pass",
                   "hard_free", "check_refused")


def _summary_line(name: str, s: dict, cols: tuple[str, ...] = SUMMARY_COLUMNS) -> str:
    return f"{name:28s}" + "".join(f"{s[c]:15.2f}" if isinstance(s[c], float) else f"{s[c]:15d}" for c in cols)


def print_tables(results: dict[str, list[dict]]) -> None:
    cols = SUMMARY_COLUMNS
    print(f"{'row':28s}" + "".join(f"{c:>15s}" for c in cols))
    for name, rows in results.items():
        print(_summary_line(name, summarise(rows)))
    print("\nby stratum: countable people in the scene's ground truth")
    for name, rows in results.items():
        for stratum in sorted({people_stratum(r) for r in rows}):
            print(_summary_line(f"{name} / {stratum}", summarise([r for r in rows if people_stratum(r) == stratum])))
    print("\nper person by interaction: people, recall %, PJE and p-PJE mm of the matched (n)")
    for name, rows in results.items():
        cells = [f"{k} {v['people']}, {v['person_recall']:.0f} %, {v['pje_mm']:.0f} / {v['ppje_mm']:.0f} "
                 f"({v['pje_n']})" for k, v in per_interaction(rows).items()]
        print(f"  {name}: " + "; ".join(cells))
    from scene_fit import HARD_FAILURES

    print("\nphysics check failures (fitted scenes per class; hard: " + ", ".join(HARD_FAILURES) + ")")
    for name, rows in results.items():
        counts = Counter(c for r in rows for c in set(r.get("failures", [])))
        print(f"  {name}: " + ("; ".join(f"{c} {n}" for c, n in counts.most_common()) or "none recorded"))
    print("\nfurniture per category: ground truth / predictions / matched -> recall %, precision %")
    cats = sorted({c for rows in results.values() for c in per_category(rows)})
    print(f"{'row':20s}" + "".join(f"{c:>26s}" for c in cats))
    for name, rows in results.items():
        pc = per_category(rows)
        cells = []
        for c in cats:
            n, p, m = pc.get(c, (0, 0, 0))
            rec = f"{100 * m / n:.0f}" if n else "-"
            prec = f"{100 * m / p:.0f}" if p else "-"
            cells.append(f"{n}/{p}/{m} -> {rec}, {prec}")
        print(f"{name:20s}" + "".join(f"{c:>26s}" for c in cells))
    print("\ntime per stage (median s over fitted scenes):")
    for name, rows in results.items():
        keys = ["detect"] + sorted({k for r in rows for k in r if k.startswith("t_")})
        parts = []
        for k in keys:
            values = [r[k] for r in rows if k in r and (k == "detect" or r.get("fitted"))]
            if values and (k != "detect" or name == "photo"):
                parts.append(f"{k.removeprefix('t_')} {np.median(values):.2f}")
        print(f"  {name}: " + ", ".join(parts))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dir", type=Path, nargs="?", help="a folder of rendered scenes (<id>/gt.json, image, "
                    "detections_gt.json)")
    ap.add_argument("--rows", nargs="+", default=list(DEFAULT_ROWS), choices=ROWS,
                    help=f"default {' '.join(DEFAULT_ROWS)}; truth needs the furniture catalogues "
                    "(bash scripts/setup_benchmarks.sh)")
    ap.add_argument("--jobs", type=int, default=1, help="scenes run side by side in worker processes")
    ap.add_argument("--threads", type=int, default=1, help="torch threads per scene")
    ap.add_argument("--no-check", action="store_true", help="skip the physics check")
    ap.add_argument("--limit", type=int, default=None, help="the first N scenes only")
    ap.add_argument("--scenes", nargs="+", default=None, metavar="ID", help="only these scene folders")
    ap.add_argument("--save", type=Path, default=None, help="also write every scene's rows to this JSON file")
    ap.add_argument("--load", type=Path, nargs="+", default=None, metavar="FILE",
                    help="print the tables of runs saved with --save (merged) instead of running")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    if args.load:
        saved = [json.loads(f.read_text()) for f in args.load]
        results = {r: [_restore(x) for doc in saved for x in doc["rows"].get(r, [])] for r in args.rows}
        results = {k: v for k, v in results.items() if v}
        print(f"{max(len(v) for v in results.values())} scenes from {', '.join(str(f) for f in args.load)}; "
              + "; ".join(doc["header"] for doc in saved))
        print_tables(results)
        return 0
    if args.dir is None:
        ap.error("give DIR (or --load FILE)")
    if "truth" in args.rows and not args.no_check:
        from render_scenes import load_catalogue

        try:
            load_catalogue()
        except FileNotFoundError as exc:
            ap.error(f"--rows truth: {exc}")
    folders = sorted(p.parent for p in args.dir.glob("*/gt.json"))
    if args.scenes:
        folders = [f for f in folders if f.name in set(args.scenes)]
    folders = folders[: args.limit]
    if not folders:
        ap.error(f"no scenes (*/gt.json) under {args.dir}")
    from holoscene.body.anny_model import get_anny_body

    get_anny_body()
    if not args.no_check:
        from holoscene.pipeline import warm_physics_check

        warm_physics_check()
    job = partial(run_scene, rows=tuple(args.rows), threads=args.threads, check=not args.no_check)
    results: dict[str, list[dict]] = {r: [] for r in args.rows}
    t0 = time.perf_counter()
    if args.jobs > 1:
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            scenes = pool.imap(job, folders)
            for folder, scene in zip(folders, scenes):
                _collect(folder, scene, results, args.save)
    else:
        for folder in folders:
            _collect(folder, job(folder), results, args.save)
    header = (f"{len(folders)} scenes from {args.dir}, torch threads {args.threads}, jobs {args.jobs}, "
              f"{time.perf_counter() - t0:.0f} s; {machine_line()}")
    print("\n" + header)
    print_tables(results)
    if args.save:
        args.save.write_text(json.dumps({"header": header, "rows": results}, default=float))
    return 0


def _restore(row: dict) -> dict:
    """A saved row with its match tables' keys as integers again (JSON made them strings)."""
    return {**row, "person_match": {int(k): v for k, v in row["person_match"].items()},
            "object_match": {int(k): v for k, v in row["object_match"].items()}}


def _collect(folder: Path, scene: dict[str, dict], results: dict[str, list[dict]], save: Path | None) -> None:
    for row, r in scene.items():
        results[row].append(r)
    if save:  # after every scene: a long run interrupted keeps what it measured
        save.write_text(json.dumps({"header": f"{len(results[next(iter(results))])} scenes so far",
                                    "rows": results}, default=float))
    line = "; ".join(f"{row}: people {len(r['person_match'])}/{len(r['true_people'])}, objects "
                     f"{len(r['object_match'])}/{len(r['true_objects'])}"
                     + (f", pitch err {r['pitch_deg']:.1f} deg" if r.get("fitted") else
                        ", failed" if "error" in r else ", not fitted")
                     for row, r in scene.items())
    print(f"{folder.name}: {line}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
