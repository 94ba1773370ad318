"""Scene benchmark: the paper's tables on synthetic scenes with ground truth.

    python benchmarks/scene_fit.py [--scenes 30] [--first-seed 0] [--ablations] [--threads 1] [--jobs 1]
                                   [--draws 1] [--tilt-noise DEG ...] [--no-check]
    python benchmarks/scene_fit.py --stratified [--first-seed 1000] [--scenes 60] [--jobs 1]

Seeds: defaults are tuned on seeds 0-29; seeds 100-159 are held out (report them, never tune on them).

Rows: "initialisation" (our geometric scene initialiser, with the Stage I body), "Stage I
only", "full" (Stage I + II); with --ablations one row per loss switched off (Stage I and II
losses), and rows undoing our deviations one at a time: without the object-in-body side of the
penetration term, the paper's lambda6, the floor held fixed in Stage II, the paper's Stage II
schedule, the initialiser without its joint camera + floor solve.

Columns: mean 3D IoU and 2D IoU (%), camera height error (cm: mean, median, share of scenes
within 10 cm), pitch / roll error (deg), PJE (mean, median) and V2V (mm, camera frame), max
body-object penetration (cm, median over scenes, exact mesh geometry both ways: body vertices
in objects and object surface in the body), share of scenes under 2 cm, non-collision score,
contact score; the physics check (``physics_check.check_scene``, default ``CheckConfig``) of
every row's scene as a reconstruction writes it: share of scenes that pass (check_pass, %), share
free of hard failures (hard_free, %: penetration over the limit of body-floor, body-object or
object-object, a floating body, an unstable object), the check's median seconds, and a table of
failure classes per row; a "ground truth" row checks the true scene (true body, true boxes as
templates, true floor). Then the same for the scenes whose Stage I body is sane (PJE < 300 mm),
the time per stage (median seconds) and a machine reference (one full Anny forward + backward). The Stage I body fit is computed once
per scene and shared by every row.

``--tilt-noise 1.0 2.0`` adds, per value s, the rows "initialisation, tilt +-s deg", "Stage I
only, tilt +-s deg" and "full, tilt +-s deg": the same scenes with a measured camera tilt in the
detections (``camera_tilt``: the true pitch and roll plus Gaussian noise of s degrees, seeded by
the scene, given with ``sigma`` = s), as a phone's gravity sensor would give it.

``--stratified`` (issue 17): the scenes of :func:`holoscene.synth.scene.sample_stratified_scene`
instead, drawn over wide capture conditions (camera 0.6-2.2 m high, pitch -5 to 35 and roll +-8
degrees, horizontal field of view 40-90 degrees, the camera given in the detections or not,
640 x 480 to 1920 x 1080 images, 0 / 4 / 8 px keypoint noise, dining rooms, living rooms, offices
and bedrooms with 1-5 pieces; standing, a hand on a table, sitting). Seeds 1000 on are held out:
no setting is tuned on them (tune on 0-999). After the usual tables, one table per stratum
dimension (a row per stratum, then all) and issue 17's scene targets, met or not.

Stage II is sensitive to float-level changes (a non-convex alternation whose active sets switch
at thresholds), so one table is one draw. ``--draws N`` runs every row N times, draw k with
Stage II's ``lr_centre`` scaled by (1 + 1e-5 k) (a change far below any setting's meaning), and
prints, after the first draw's tables, each row's lowest and highest 30-scene mean over the draws.
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import sys
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import physics_check
from holoscene.body.anny_model import get_anny_body
from holoscene.camera import project, world_from_cam
from holoscene.fit_body import fit_people
from holoscene.fit_joint import PHYSICS_TERMS, without
from holoscene.glb import box_matrix
from holoscene.io import CameraTilt
from holoscene.losses.scene import projected_boxes
from holoscene.metrics import (
    angle_error_deg,
    body_object_penetration,
    contact_score,
    iou_2d,
    iou_3d,
)
from holoscene.outputs import body_part_labels
from holoscene.reconstruct import ReconstructConfig, reconstruct
from holoscene.scene.boxes import box_corners_world, world_to_cam
from holoscene.scene.templates import all_builtin_templates
from holoscene.synth.scene import (
    StratifiedSceneConfig,
    make_scene,
    placed_mesh,
    sample_stratified_scene,
)

ABLATIONS = ("reprojection", "object_penetration", "object_overlap", "object_ground", "body_ground", "contact", "body_penetration")


def scene_metrics(scene, snap, body, templates, body_faces=None) -> dict:
    """Metrics of one scene snapshot (SceneSnapshot) and body (BodySnapshot or None); with
    ``body_faces`` the penetration depth counts object surface inside the body too."""
    ious3, ious2 = [], []
    for k, gi in enumerate(scene.detection_object):
        g = scene.objects[gi]
        ious3.append(iou_3d((snap.centre[k], snap.size[k], snap.yaw[k]), (g.centre, g.size, g.yaw)))
        corners = world_to_cam(box_corners_world(torch.tensor(snap.centre[k:k + 1]), torch.tensor(snap.size[k:k + 1]),
                                                 torch.tensor(snap.yaw[k:k + 1])), snap.pitch, snap.roll)
        ious2.append(iou_2d(projected_boxes(corners, scene.detections.intrinsics)[0].numpy(), g.bbox))
    out = {"iou3d": 100 * np.mean(ious3) if ious3 else np.nan, "iou2d": 100 * np.mean(ious2) if ious2 else np.nan,
           "height_cm": 100 * abs(snap.floor_y - scene.floor_y),
           "pitch_deg": angle_error_deg(snap.pitch, scene.pitch), "roll_deg": angle_error_deg(snap.roll, scene.roll)}
    if body is not None:
        out["pje_mm"] = 1000 * float(np.linalg.norm(body.keypoints - scene.body_keypoints_cam, axis=1).mean())
        out["v2v_mm"] = 1000 * float(np.linalg.norm(body.vertices - scene.body_vertices_cam, axis=1).mean())
        out["kp_px"] = keypoint_error_px(body.keypoints, scene.detections.people[0].keypoints,
                                         scene.detections.intrinsics)
        rot = world_from_cam(snap.pitch, snap.roll).numpy()
        meshes = [placed_mesh(t.name, snap.centre[k], snap.size[k], snap.yaw[k]) for k, t in enumerate(templates)]
        depth, noncol = body_object_penetration(body.vertices @ rot.T, meshes, body_faces)
        out["pen_cm"], out["noncol"] = 100 * depth, noncol
        out["contact"] = contact_score(body.vertices @ rot.T, meshes)
    return out


def keypoint_error_px(keypoints_cam: np.ndarray, detected: np.ndarray, intr) -> float:
    """Mean pixel distance between the (K, 3) camera-frame keypoints' projections and the
    (K, 3) detections (u, v, confidence) they were fitted to, over the detected ones."""
    uv = project(torch.as_tensor(keypoints_cam, dtype=torch.float32), intr).numpy()
    seen = np.asarray(detected)[:, 2] > 0
    return float(np.linalg.norm(uv[seen] - np.asarray(detected)[seen, :2], axis=1).mean())


#: the stratified benchmark's held-out seeds start here (tune on 0-999 only)
STRATIFIED_HELD_OUT = 1000

#: failure classes of the physics check; "hard" ones no pose choice excuses (issue 16's list)
HARD_FAILURES = ("body-floor penetration", "body-object penetration", "object-object penetration",
                 "body floating", "object unstable")
SOFT_FAILURES = ("body unbalanced", "body falls", "simulation warning")


def body_check_mesh(name: str, vertices_world: np.ndarray, faces: np.ndarray) -> physics_check.SceneMesh:
    """A body for the physics check: (V, 3) world-frame vertices with the part labels that its
    part hulls need."""
    labels, names = body_part_labels(len(vertices_world))
    return physics_check.SceneMesh(name, "body", vertices_world, faces, part_labels=labels, part_names=names)


def physics_scene(snap, body_vertices_cam, templates, body_faces,
                  other_bodies_cam: tuple[np.ndarray, ...] = ()) -> physics_check.Scene:
    """The physics check's scene of one snapshot, as a reconstruction writes it (objects: unit
    templates under their box transform; the body in the world frame with its part labels, and
    every further person's body, ``other_bodies_cam`` (V, 3) camera-frame vertices each, beside it)."""
    meshes = [physics_check.SceneMesh(f"object:{k}_{t.category}", "object", t.vertices, t.faces,
                                      box_matrix(snap.centre[k], snap.size[k], float(snap.yaw[k])),
                                      template=t.name)
              for k, t in enumerate(templates)]
    bodies = ([] if body_vertices_cam is None else [body_vertices_cam]) + list(other_bodies_cam)
    rot = world_from_cam(snap.pitch, snap.roll).numpy()
    for k, vertices in enumerate(bodies):
        meshes.append(body_check_mesh("body" if k == 0 else f"body:{k}", vertices @ rot.T, body_faces))
    return physics_check.Scene(tuple(meshes), float(snap.floor_y))


def failure_classes(report, config: physics_check.CheckConfig) -> list[str]:
    """The classes (HARD_FAILURES, SOFT_FAILURES) of every reason a report gives."""
    out = []
    for p in report.pairs:
        if p.max_depth_mm > config.max_penetration_mm:
            kinds = sorted("floor" if n == "floor" else n.split(":")[0] for n in (p.a, p.b))
            out.append({("body", "floor"): "body-floor penetration", ("body", "object"): "body-object penetration",
                        ("floor", "object"): "object-floor penetration"}.get(tuple(kinds), "object-object penetration"))
    for sup in report.support:
        if not sup.supported:
            out.append("body floating" if sup.support_points == 0 else
                       "body unbalanced" if not sup.com_inside_support_polygon else "body falls")
    out += ["object unstable" for o in report.objects if not o.stable]
    out += ["simulation warning" for _ in report.sim_warnings]
    return out


def check_metrics(scene: physics_check.Scene, config: physics_check.CheckConfig) -> dict:
    """Pass (100 / 0), free of hard failures (100 / 0), the check's seconds and failure classes."""
    t = time.perf_counter()
    report = physics_check.check_scene(scene, config)
    classes = failure_classes(report, config)
    return {"check_pass": 100.0 * report.plausible,
            "hard_free": 100.0 * (not any(c in HARD_FAILURES or c == "object-floor penetration" for c in classes)),
            "check_s": time.perf_counter() - t, "failures": classes}


def gt_snapshot(scene):
    """The ground truth as a scene snapshot (true boxes, floor, camera) and its templates."""
    from holoscene.reconstruct import SceneSnapshot

    by_name = {t.name: t for t in all_builtin_templates()}
    objs = scene.objects
    snap = SceneSnapshot(np.array([o.centre for o in objs]), np.array([o.size for o in objs]),
                         np.array([o.yaw for o in objs]), scene.pitch, scene.roll, scene.floor_y,
                         np.zeros(3), np.zeros(3))
    return snap, [by_name[o.template] for o in objs]


def anny_reference_ms(model, repeats: int = 20) -> float:
    """Median milliseconds of one full Anny forward and backward (batch 1): a machine reference
    printed beside the times, since machines differ by 2-3x."""
    params = model.zero_params(1)
    params.body_pose = model.modes["standing"][None].clone().requires_grad_(True)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = model(params)
        out.vertices.sum().backward()
        times.append(time.perf_counter() - t)
    return 1000 * float(np.median(times))


def summarise(rows: list[dict]) -> dict:
    keys = [k for k in rows[0] if k not in ("failures", "stratum", "strata")]
    s = {k: float(np.nanmean([r[k] for r in rows])) for k in keys}
    if "check_s" in keys:
        s["check_s"] = float(np.median([r["check_s"] for r in rows]))
    if "height_cm" in keys:  # (the ground-truth row has only the check's columns)
        s["height_med"] = float(np.median([r["height_cm"] for r in rows]))
        s["height<=10"] = float(100 * np.mean([r["height_cm"] <= 10 for r in rows]))
    if "pje_mm" in keys:
        s["pje_med"] = float(np.nanmedian([r["pje_mm"] for r in rows]))
    if "pen_cm" in keys:
        pen = np.array([r["pen_cm"] for r in rows])
        s["pen_cm"] = float(np.median(pen))
        s["pen<2cm"] = float(100 * np.mean(pen < 2.0))
    return s


def print_table(results: dict[str, dict]) -> None:
    cols = ("iou3d", "iou2d", "height_cm", "height_med", "height<=10", "pitch_deg", "roll_deg", "pje_mm",
            "pje_med", "v2v_mm", "kp_px", "pen_cm", "pen<2cm", "noncol", "contact", "check_pass", "hard_free", "check_s")
    width = max([24] + [len(name) + 1 for name in results])
    print(f"{'row':{width}s}" + "".join(f"{c:>11s}" for c in cols))
    for name, s in results.items():
        print(f"{name:{width}s}" + "".join(f"{s.get(c, np.nan):11.2f}" for c in cols))


def variants_for(base: ReconstructConfig, ablations: bool) -> dict[str, ReconstructConfig]:
    """The rows to run: "full" and, with ``ablations``, one per loss switched off plus the
    paper's own Stage II settings and our deviations undone one at a time."""
    variants = {"full": base}
    if not ablations:
        return variants
    for term in ABLATIONS:
        joint = without(base.joint, term)
        stage1 = base.stage1
        if term in ("reprojection", "object_penetration", "object_overlap"):
            stage1 = replace(stage1, **{term: 0.0})
        variants[f"w/o {term}"] = replace(base, joint=joint, stage1=stage1)
    for term in PHYSICS_TERMS:
        variants[f"w/o {term}"] = replace(base, joint=without(base.joint, term))
    variants["w/o physics terms, settle"] = replace(base, joint=replace(
        base.joint, settle=False, **{t: 0.0 for t in PHYSICS_TERMS}))
    variants["w/o settle"] = replace(base, joint=replace(base.joint, settle=False))
    every = base.joint.outer_iterations
    variants["paper lambda6 = 1e2, every round"] = replace(base, joint=replace(
        base.joint, body_penetration=1e2, scene_penetration=1e2, scene_penetration_rounds=every))
    variants["lambda6 = 1e3 both, every round"] = replace(base, joint=replace(
        base.joint, body_penetration=1e3, scene_penetration=1e3, scene_penetration_rounds=every))
    variants["penetration never moves objects"] = replace(base, joint=replace(base.joint, scene_penetration_rounds=0))
    variants["w/o object-in-body"] = replace(base, joint=replace(base.joint, object_in_body=False))
    variants["w/o body on floor"] = replace(base, joint=replace(base.joint, body_on_floor=False))
    variants["scene fixed in Stage II"] = replace(base, joint=replace(base.joint, optimise_scene=False))
    variants["objects off the floor in Stage II"] = replace(base, joint=replace(base.joint, objects_on_floor=False))
    variants["floor fixed in Stage II"] = replace(base, joint=replace(base.joint, lr_floor=0.0))
    variants["body-ground moves the floor"] = replace(base, joint=replace(base.joint, body_ground_moves_floor=True))
    variants["5 long rounds 5x(12,40)"] = replace(base, joint=replace(
        base.joint, outer_iterations=5, body_iterations=12, scene_iterations=40))
    for factor in (10.0, 0.1):
        variants[f"object_overlap x{factor:g}"] = replace(
            base, stage1=replace(base.stage1, object_overlap=factor * base.stage1.object_overlap),
            joint=replace(base.joint, object_overlap=factor * base.joint.object_overlap))
    for factor in (10.0, 100.0):
        variants[f"balance x{factor:g}"] = replace(base, joint=replace(base.joint, balance=factor * base.joint.balance))
    variants["soles: one region each, drawn to objects"] = replace(base, joint=replace(
        base.joint, sole_parts=False, contact_regions=("soles",) + base.joint.contact_regions))
    variants["lean along the ray before the settle"] = replace(base, joint=replace(
        base.joint, lean_before_settle=True, lean_after_settle=False))
    variants["w/o lean after the settle"] = replace(base, joint=replace(base.joint, lean_after_settle=False))
    variants["lean after the settle to the pivot"] = replace(base, joint=replace(base.joint, lean_margin_m=None))
    variants["physics in the last 5 rounds"] = replace(base, joint=replace(base.joint, physics_rounds=5))
    variants["init: yaws each on its own"] = replace(base, init=replace(base.init, overlap=None))
    variants["init w/o floor solve"] = replace(base, init=replace(base.init, floor_solve=False))
    return variants


def perturbed(config: ReconstructConfig, draw: int) -> ReconstructConfig:
    """Draw ``draw`` of a config: Stage II's ``lr_centre`` scaled by (1 + 1e-5 draw); draw 0 is
    the config itself."""
    if draw == 0:
        return config
    return replace(config, joint=replace(config.joint, lr_centre=config.joint.lr_centre * (1.0 + 1e-5 * draw)))


def tilt_rows(noise_deg: float) -> tuple[str, str, str]:
    """The names of the three rows of a ``--tilt-noise`` value."""
    return tuple(f"{stage}, tilt +-{noise_deg:g} deg" for stage in ("initialisation", "Stage I only", "full"))


def measured_tilt(scene, noise_deg: float) -> CameraTilt:
    """The scene's true pitch and roll plus Gaussian noise of ``noise_deg`` degrees (seeded by the
    scene's seed and the noise), with that spread as its sigma."""
    rng = np.random.default_rng([scene.seed, round(noise_deg * 1000)])
    noise = np.radians(noise_deg) * rng.standard_normal(2)
    return CameraTilt(float(scene.pitch + noise[0]), float(scene.roll + noise[1]),
                      max(float(np.radians(noise_deg)), 1e-4))


def print_strata(results: dict[str, list[dict]]) -> None:
    """Per row: the check's pass rate (%) in each interaction stratum and overall."""
    rows = {k: v for k, v in results.items() if v and "check_pass" in v[0] and "stratum" in v[0]}
    if not rows:
        return
    strata = sorted({r["stratum"] for v in rows.values() for r in v})
    width = max([24] + [len(name) + 1 for name in rows])
    print("\nphysics check pass rate (%) per stratum (scenes)")
    counts = {st: sum(r["stratum"] == st for r in next(iter(rows.values()))) for st in strata}
    print(f"{'row':{width}s}" + "".join(f"{f'{st} ({counts[st]})':>20s}" for st in strata) + f"{'all':>10s}")
    for name, v in rows.items():
        cells = [np.mean([r["check_pass"] for r in v if r["stratum"] == st]) for st in strata]
        print(f"{name:{width}s}" + "".join(f"{c:20.1f}" for c in cells) + f"{np.mean([r['check_pass'] for r in v]):10.1f}")


def print_failures(results: dict[str, list[dict]]) -> None:
    """Per row: how many scenes fail for each class of reason (a scene may fail for several)."""
    classes = [*HARD_FAILURES, "object-floor penetration", *SOFT_FAILURES]
    rows = {k: v for k, v in results.items() if v and "failures" in v[0]}
    if not rows:
        return
    width = max([24] + [len(name) + 1 for name in rows])
    print(f"\nphysics check failures (scenes per class; hard: {', '.join(HARD_FAILURES)})")
    print(f"{'row':{width}s}" + "".join(f"{c.replace(' penetration', ' pen'):>19s}" for c in classes))
    for name, v in rows.items():
        counts = [sum(c in r["failures"] for r in v) for c in classes]
        print(f"{name:{width}s}" + "".join(f"{n:19d}" for n in counts))


def _strat_cells(rows: dict[str, list[dict]], idx: list[int]) -> str:
    s1 = [rows["Stage I only"][i] for i in idx]
    full = [rows["full"][i] for i in idx]
    gt = [rows["ground truth"][i] for i in idx] if rows.get("ground truth") else []

    def mean(rs, key):
        return float(np.nanmean([r.get(key, np.nan) for r in rs]))

    cells = [len(idx), mean(s1, "iou3d"), mean(full, "iou3d"), mean(full, "height_cm"),
             float(np.median([r["height_cm"] for r in full])), mean(full, "pitch_deg"), mean(full, "roll_deg"),
             mean(s1, "pje_mm"), mean(full, "pje_mm"), mean(full, "kp_px"), mean(full, "check_pass"),
             mean(full, "hard_free"), mean(gt, "check_pass") if gt else np.nan]
    return f"{cells[0]:4d}" + "".join(f"{c:9.1f}" for c in cells[1:])


def print_stratified(rows: dict[str, list[dict]]) -> dict[str, dict[str, float]]:
    """One table per stratum dimension (``StratifiedSceneConfig.stratum_labels``, in its order;
    then all): Stage I's and the full row's 3D IoU, the full row's camera height error (cm, mean and
    median), pitch and roll error (deg), PJE of Stage I and full (mm), 2D keypoint error (px),
    physics check pass and hard-failure-free shares (%) and the ground truth's pass share.
    Returns {(dimension, label): (full camera height error, Stage I 3D IoU, full 3D IoU)} of
    every stratum with scenes, for :func:`print_targets`."""
    full = rows["full"]
    header = (f"{'stratum':<16}{'n':>4}{'IoU I':>9}{'IoU II':>9}{'h cm':>9}{'h med':>9}{'pitch':>9}{'roll':>9}"
              f"{'PJE I':>9}{'PJE II':>9}{'2D px':>9}{'pass%':>9}{'hardf%':>9}{'GT ok%':>9}")
    per_stratum: dict[tuple[str, str], tuple[float, float, float]] = {}
    for dim, labels in StratifiedSceneConfig().stratum_labels().items():
        print(f"\nby {dim}\n{header}")
        for label in labels:
            idx = [i for i, r in enumerate(full) if r["strata"][dim] == label]
            if not idx:
                continue
            print(f"{label:<16}" + _strat_cells(rows, idx))
            per_stratum[dim, label] = tuple(float(np.mean([rows[row][i][key] for i in idx]))
                                            for row, key in (("full", "height_cm"), ("Stage I only", "iou3d"),
                                                             ("full", "iou3d")))
        print(f"{'all':<16}" + _strat_cells(rows, list(range(len(full)))))
    return per_stratum


def print_targets(rows: dict[str, list[dict]], per_stratum: dict[tuple[str, str], tuple[float, float, float]]) -> None:
    """Issue 17's targets for scenes (held-out seeds, detections without a tilt), met or not;
    ``per_stratum`` as :func:`print_stratified` returns it."""
    full = rows["full"]
    h = float(np.mean([r["height_cm"] for r in full]))
    (worst_dim, worst_label), (worst, _, _) = max(per_stratum.items(), key=lambda kv: kv[1][0])
    pitch = float(np.mean([r["pitch_deg"] for r in full]))
    roll = float(np.mean([r["roll_deg"] for r in full]))
    iou = float(np.mean([r["iou3d"] for r in full]))
    behind = [f"{dim} {label}" for (dim, label), (_, iou1, iou2) in per_stratum.items() if iou2 < iou1]

    def met(ok: bool) -> str:
        return "met" if ok else "NOT met"

    print(f"\ntargets: camera height error {h:.1f} cm mean (<= 10: {met(h <= 10)}), worst stratum {worst:.1f} cm "
          f"({worst_dim} {worst_label}; every stratum <= 15: {met(worst <= 15)}); pitch {pitch:.2f} deg mean "
          f"(<= 2: {met(pitch <= 2)}); roll {roll:.2f} deg (<= 1: {met(roll <= 1)}); 3D IoU {iou:.1f} % "
          f"(>= 40: {met(iou >= 40)}); Stage II at least Stage I's 3D IoU in every stratum: {met(not behind)}"
          + (f" (behind in: {', '.join(behind)})" if behind else ""))


def run_scene(seed: int, variants: dict[str, ReconstructConfig], threads: int,
              draws: int = 1, tilt_noise: tuple[float, ...] = (), check: bool = True,
              stratified: bool = False) -> tuple[list[dict], dict, str]:
    """One scene through every variant, ``draws`` times (:func:`perturbed`; the Stage I body fit
    shared): per draw its metric rows, the first draw's "full" timings and a progress line.
    ``tilt_noise``: the ``--tilt-noise`` values (degrees), run on the first draw only.
    ``stratified``: the scene of :func:`sample_stratified_scene`, its strata in every row."""
    torch.set_num_threads(threads)
    model = get_anny_body()
    base = variants["full"]
    strata = None
    if stratified:
        drawn = sample_stratified_scene(seed, model, StratifiedSceneConfig())
        scene, strata = drawn.scene, drawn.strata
    else:
        scene = make_scene(seed, model)
    check_config = physics_check.CheckConfig()

    def with_check(row: dict, snap, body, templates) -> dict:
        row["stratum"] = scene.interaction
        if strata is not None:
            row["strata"] = strata
        if check:
            verts = None if body is None else body.vertices
            row.update(check_metrics(physics_scene(snap, verts, templates, model.faces.numpy()), check_config))
        return row

    cpu = time.process_time()
    body_fit = fit_people(scene.detections, model, base.body)
    body_cpu = time.process_time() - cpu
    per_draw: list[dict[str, dict]] = []
    times: dict[str, float] = {}
    for draw in range(draws):
        rows: dict[str, dict] = {}
        for name, cfg in variants.items():
            t, cpu = time.perf_counter(), time.process_time()
            rec = reconstruct(scene.detections, model, perturbed(cfg, draw), body_result=body_fit)
            total = time.perf_counter() - t + body_fit.seconds
            total_cpu = time.process_time() - cpu + body_cpu
            body = rec.bodies[0] if rec.bodies else None
            rows[name] = with_check(scene_metrics(scene, rec.scene, body, rec.templates, rec.body_faces),
                                    rec.scene, body, rec.templates)
            if name == "full":
                body1 = rec.bodies_stage1[0] if rec.bodies_stage1 else None
                rows["initialisation"] = with_check(scene_metrics(scene, rec.scene_init, body1, rec.templates,
                                                                  rec.body_faces), rec.scene_init, body1, rec.templates)
                rows["Stage I only"] = with_check(scene_metrics(scene, rec.scene_stage1, body1, rec.templates,
                                                                rec.body_faces), rec.scene_stage1, body1, rec.templates)
                if draw == 0 and check:
                    gt, gt_templates = gt_snapshot(scene)
                    rows["ground truth"] = check_metrics(physics_scene(gt, scene.body_vertices_cam, gt_templates,
                                                                       model.faces.numpy()), check_config)
                    rows["ground truth"]["stratum"] = scene.interaction
                    if strata is not None:
                        rows["ground truth"]["strata"] = strata
                if draw == 0:
                    # CPU seconds beside wall seconds: on a shared host the wall clock also counts
                    # the neighbours (one thread: CPU time is the work itself)
                    times = {**rec.timings, "total": total, "total_cpu": total_cpu}
        per_draw.append(rows)
    for noise in tilt_noise:
        detections = replace(scene.detections, camera_tilt=measured_tilt(scene, noise))
        rec = reconstruct(detections, model, base, body_result=body_fit)
        body1 = rec.bodies_stage1[0] if rec.bodies_stage1 else None
        init_row, stage1_row, full_row = tilt_rows(noise)
        per_draw[0][init_row] = scene_metrics(scene, rec.scene_init, body1, rec.templates, rec.body_faces)
        per_draw[0][stage1_row] = scene_metrics(scene, rec.scene_stage1, body1, rec.templates, rec.body_faces)
        per_draw[0][full_row] = scene_metrics(scene, rec.scene, rec.bodies[0] if rec.bodies else None,
                                              rec.templates, rec.body_faces)
    rows = per_draw[0]
    f, s1 = rows["full"], rows["Stage I only"]
    line = (f"seed {seed:4d} {scene.interaction:14s} iou3d {s1['iou3d']:5.1f} -> {f['iou3d']:5.1f}  "
            f"height {s1['height_cm']:5.1f} -> {f['height_cm']:5.1f} cm  PJE {s1.get('pje_mm', np.nan):6.1f} -> "
            f"{f.get('pje_mm', np.nan):6.1f} mm  pen {s1.get('pen_cm', np.nan):5.1f} -> {f.get('pen_cm', np.nan):5.1f} cm")
    if check:
        line += "  check: " + "; ".join(f"{k} {'pass' if rows[k]['check_pass'] else ', '.join(rows[k]['failures'])}"
                                        for k in ("ground truth", "Stage I only", "full"))
    return per_draw, times, line


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=None, help="default 30 (--stratified: 60)")
    ap.add_argument("--first-seed", type=int, default=None,
                    help="default 0 (--stratified: 1000, the held-out range)")
    ap.add_argument("--stratified", action="store_true",
                    help="the stratified scenes (issue 17; see the docstring): rows ground truth, initialisation, "
                         "Stage I only and full, then one table per stratum dimension and the targets")
    ap.add_argument("--ablations", action="store_true")
    ap.add_argument("--threads", type=int, default=1, help="torch threads per scene (1 is fastest on a shared 2-core box)")
    ap.add_argument("--jobs", type=int, default=1, help="scenes run side by side in worker processes (times are per scene)")
    ap.add_argument("--body-ground", type=float, default=None, help="override lambda4 (default: the paper's 20)")
    ap.add_argument("--draws", type=int, default=1,
                    help="run every row this many times with a 1e-5 change of Stage II's lr_centre and print the spread")
    ap.add_argument("--tilt-noise", type=float, nargs="+", default=[], metavar="DEG",
                    help="also run every scene with a measured camera tilt (truth + this much Gaussian noise, degrees)")
    ap.add_argument("--rows", nargs="+", default=[], metavar="ROW",
                    help="run only these ablation rows beside 'full' (names as printed with --ablations)")
    ap.add_argument("--no-check", action="store_true",
                    help="skip the physics check columns (pass, hard-failure free, check time) and the ground-truth row")
    ap.add_argument("--json", type=Path, default=None, metavar="FILE",
                    help="also write every scene's metrics per row (first draw) to FILE as JSON")
    args = ap.parse_args()
    if args.scenes is None:
        args.scenes = 60 if args.stratified else 30
    if args.first_seed is None:
        args.first_seed = STRATIFIED_HELD_OUT if args.stratified else 0
    if args.stratified and (args.ablations or args.rows or args.tilt_noise or args.draws > 1 or args.no_check):
        ap.error("--stratified runs the default rows only (no --ablations, --rows, --tilt-noise, --draws, --no-check)")
    if args.draws < 1 or args.scenes < 1:
        ap.error("--draws and --scenes must be at least 1")
    if any(not 0.0 <= n <= 20.0 for n in args.tilt_noise):
        ap.error("--tilt-noise values must be in [0, 20] degrees")
    torch.set_num_threads(args.threads)
    logging.basicConfig(level=logging.WARNING)
    get_anny_body()  # build (or load) the model once before any worker needs it
    base = ReconstructConfig()
    if args.body_ground is not None:
        base = replace(base, joint=replace(base.joint, body_ground=args.body_ground))
    variants = variants_for(base, args.ablations or bool(args.rows))
    if args.rows:
        unknown = sorted(set(args.rows) - set(variants))
        if unknown:
            ap.error(f"unknown --rows {unknown}; known: {sorted(variants)}")
        variants = {k: v for k, v in variants.items() if k == "full" or k in args.rows}
    seeds = list(range(args.first_seed, args.first_seed + args.scenes))
    check = not args.no_check
    names = (["ground truth"] if check else []) + ["initialisation", "Stage I only", *variants]
    if check:
        from holoscene.pipeline import warm_physics_check

        warm_physics_check()  # the templates' convex parts, once (cached on disk)
    reference_ms = anny_reference_ms(get_anny_body())
    tilt_names = [name for n in args.tilt_noise for name in tilt_rows(n)]
    draws: list[dict[str, list[dict]]] = [{k: [] for k in names} for _ in range(args.draws)]
    draws[0].update({k: [] for k in tilt_names})
    times: dict[str, list[float]] = {}
    if args.jobs > 1:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(args.jobs) as pool:
            for result in pool.imap(partial(run_scene, variants=variants, threads=args.threads,
                                            draws=args.draws, tilt_noise=tuple(args.tilt_noise), check=check,
                                            stratified=args.stratified), seeds):
                _collect(result, draws, times)
    else:
        for seed in seeds:
            _collect(run_scene(seed, variants, args.threads, args.draws, tuple(args.tilt_noise), check,
                               args.stratified), draws, times)
    rows = draws[0]
    if args.json is not None:
        per_scene = {name: [{"seed": seed, **{k: v for k, v in r.items()}} for seed, r in zip(seeds, recs)]
                     for name, recs in rows.items() if recs}
        args.json.write_text(json.dumps(per_scene, indent=1, default=float))
    kind = ""
    if args.stratified:
        held = seeds[0] >= STRATIFIED_HELD_OUT
        kind = f"stratified ({'HELD OUT' if held else 'tuning'}) "
    print(f"\n{args.scenes} {kind}scenes (seeds {seeds[0]}..{seeds[-1]}), torch threads {args.threads}, "
          f"jobs {args.jobs}\n")
    print_table({k: summarise(v) for k, v in rows.items() if v})
    print_failures(rows)
    print_strata(rows)
    sane = [i for i, r in enumerate(rows["Stage I only"]) if r.get("pje_mm", np.inf) < 300]
    if sane:
        print(f"\nscenes whose Stage I body has PJE < 300 mm ({len(sane)} of {args.scenes}):")
        print_table({k: summarise([v[i] for i in sane]) for k, v in rows.items() if k in ("Stage I only", "full")})
    if args.stratified:
        print_targets(rows, print_stratified(rows))
    print("\ntime per stage (median s): " + ", ".join(f"{k} {np.median(v):.2f}" for k, v in times.items()))
    print(f"machine reference: one full Anny forward + backward {reference_ms:.1f} ms (median of 20); "
          f"median reconstruction {np.median(times['total']):.2f} s = {1000 * np.median(times['total']) / reference_ms:.0f} "
          "references")
    if args.draws > 1:
        print(f"\nspread over {args.draws} draws (lowest .. highest mean; Stage II lr_centre x (1 + 1e-5 k)):")
        cols = ("iou3d", "iou2d", "height_cm", "pje_mm", "pje_med", "pen<2cm")
        print(f"{'row':34s}" + "".join(f"{c:>16s}" for c in cols))
        for name in names:
            stats = [summarise(d[name]) for d in draws]
            cells = "".join(f"{min(x[c] for x in stats):7.2f}..{max(x[c] for x in stats):7.2f}"
                            if c in stats[0] else f"{'':>16s}" for c in cols)
            print(f"{name:34s}{cells}")
    return 0


def _collect(result: tuple[list[dict], dict, str], draws: list[dict[str, list[dict]]],
             times: dict[str, list[float]]) -> None:
    per_draw, scene_times, line = result
    for rows, scene_rows in zip(draws, per_draw):
        for k, r in scene_rows.items():
            rows[k].append(r)
    for k, v in scene_times.items():
        times.setdefault(k, []).append(v)
    print(line, flush=True)


if __name__ == "__main__":
    sys.exit(main())
