"""One call from detections to the whole scene: Stage I body and scene, Stage II, the result.

``reconstruct(detections, model, config)`` runs:

1. Stage I body (:func:`holoscene.fit_body.fit_people`) for every person;
2. the geometric scene initialisation (:mod:`holoscene.scene.init`) from the object boxes, the
   size priors and the first fitted body (its soles and up direction; every further person's
   feet join the floor fit, ``others_on_floor``);
3. Stage I scene refinement (:func:`holoscene.fit_scene.fit_scene_stage1`);
4. Stage II (:func:`holoscene.fit_joint.fit_joint`) with the first fitted body, the scene and
   the body together; then each further person's body alone in that scene (``stage2_others``:
   physics terms, settle, lean; the scene held);
5. the result: :class:`Reconstruction`, serialised by :func:`result_json`; the GLB and the
   overlay picture by :func:`write_outputs`.

Frames: world +y up with the camera at the origin (:mod:`holoscene.camera`).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import torch

from holoscene.body.keypoints import NAMES as KEYPOINT_NAMES
from holoscene.body.model import BodyModel, BodyParams, root_up
from holoscene.camera import Intrinsics, floor_in_camera, world_from_cam
from holoscene.fit_body import BodyFitConfig, BodyFitResult, PersonFit, fit_people
from holoscene.fit_joint import (
    BodyTerms,
    JointFitConfig,
    fit_joint,
    seated_alternative,
    standing_alternative,
)
from holoscene.fit_scene import SceneFitConfig, SceneState, fit_scene_stage1
from holoscene.io import Detections
from holoscene.losses.scene import projected_boxes
from holoscene.scene.boxes import box_corners_world, world_to_cam
from holoscene.scene.categories import GENERIC, resolve_category
from holoscene.scene.floor_solve import CameraPrior
from holoscene.scene.inferred import INFERRED_SEAT, SeatConfig, infer_seat
from holoscene.scene.init import SceneInit, SceneInitConfig, initialise_scene, layout_around
from holoscene.scene.overlap import TemplateSolids
from holoscene.scene.sdf import load_or_build, stack_grids
from holoscene.scene.templates import (
    Template,
    load_library,
    stack_outlines,
    stack_surface_samples,
    templates_for,
)

logger = logging.getLogger(__name__)
Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class ReconstructConfig:
    """Everything that sets a reconstruction (saved beside every result)."""

    body: BodyFitConfig = field(default_factory=BodyFitConfig)
    init: SceneInitConfig = field(default_factory=SceneInitConfig)
    stage1: SceneFitConfig = field(default_factory=SceneFitConfig)
    joint: JointFitConfig = field(default_factory=JointFitConfig)
    #: a box under a sitting body that no detection puts anything under (holoscene.scene.inferred)
    seat: SeatConfig = field(default_factory=SeatConfig)
    stage2: bool = True
    #: every further person gets Stage II's body side too (its physics terms, the settle, the
    #: lean), in the scene as the first person's Stage II leaves it, the scene held fixed; False:
    #: they keep their Stage I fit (before 2026-12-25: floating or sunk in the check)
    stage2_others: bool = True
    #: every further person's feet join the initialiser's floor fit beside the first's (one
    #: foot point each, :func:`holoscene.scene.init.initialise_scene`); False: the first's alone
    others_on_floor: bool = True
    mesh_library: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


#: Boxes (world), camera and floor at one point of the fit: the same record as the initial scene
#: (centre, size: (O, 3); yaw (O,); pitch, roll, floor_y; layout_centre, layout_size).
SceneSnapshot = SceneInit


@dataclass(frozen=True)
class BodySnapshot:
    """A body at one point of the fit: params, (V, 3) vertices and (23, 3) keypoints (camera)."""

    params: BodyParams
    vertices: np.ndarray
    keypoints: np.ndarray


@dataclass(frozen=True)
class Reconstruction:
    """The result. ``bodies_stage1`` / ``bodies`` hold one entry per fitted person; the first is
    the one Stage II optimised jointly with the scene."""

    intrinsics: Intrinsics
    categories: tuple[str, ...]
    input_categories: tuple[str, ...]
    templates: tuple[Template, ...]
    scene_init: SceneSnapshot
    scene_stage1: SceneSnapshot
    scene: SceneSnapshot
    bodies_stage1: tuple[BodySnapshot, ...]
    bodies: tuple[BodySnapshot, ...]
    body_faces: np.ndarray | None
    skipped_people: tuple[tuple[int, str], ...]
    timings: dict
    config: ReconstructConfig
    people_index: tuple[int, ...] = ()  # detection index of each entry of ``bodies``
    detected_keypoints: tuple[np.ndarray, ...] = ()  # (23, 3) detections of each entry of ``bodies``
    #: Stage II's log (:func:`holoscene.fit_joint.fit_joint`): body evaluations, the body's depth
    #: rescale, ``body_steps_skipped`` (diverged body steps kept at the last body); {} without Stage II
    stage2_log: dict = field(default_factory=dict)
    #: where pitch and roll came from (:func:`camera_source`) and the intrinsics ("given",
    #: "lines", "exif" or "default", :attr:`holoscene.io.Detections.intrinsics_source`)
    camera_source: str = "scene"
    intrinsics_source: str = "default"
    #: per entry of ``bodies``: which detectors found the person and their scores
    #: (:attr:`holoscene.io.PersonDetection.sources`), or None when the detections do not say
    detectors: tuple[dict | None, ...] = ()
    #: per object: "detection" (``detections.objects[i]``, in order) or "inferred_seat" (a box
    #: added under a sitting body, after the detected ones: holoscene.scene.inferred)
    object_sources: tuple[str, ...] = ()
    #: the spreads (radians) of the tilt prior pitch and roll were fitted with (a measured or
    #: a lines tilt); None when the scene alone set them
    tilt_sigma: tuple[float, float] | None = None
    #: (3, 3) covariance of (pitch, roll, log camera height) from the initialiser's joint floor
    #: solve (:attr:`holoscene.scene.init.SceneInit.camera_cov`), or None
    camera_cov: np.ndarray | None = None
    #: per detected object: ``{"name", "label", "score"}`` of the detector that gave it, or None
    #: when the detections do not say (:attr:`holoscene.io.ObjectDetection.detector`)
    object_detectors: tuple[dict | None, ...] = ()


def _snapshot(state: SceneState) -> SceneSnapshot:
    d = state.detached_copy()
    return SceneSnapshot(d["centre"].astype(np.float64), np.exp(d["log_size"]).astype(np.float64),
                         d["yaw"].astype(np.float64), float(d["pitch"]), float(d["roll"]),
                         float(d["floor_y"]), d["layout_centre"].astype(np.float64),
                         d["layout_size"].astype(np.float64))


def _body_snapshot(model: BodyModel, params: BodyParams) -> BodySnapshot:
    with torch.no_grad():
        out = model(params)
    return BodySnapshot(params.detach(), out.vertices[0].double().numpy(), out.keypoints[0].double().numpy())


def _tilt_prior(detections: Detections) -> CameraPrior | None:
    """The detections' measured camera tilt as a camera prior of the initialisation, or None."""
    t = detections.camera_tilt
    return None if t is None else CameraPrior(t.pitch, t.roll, t.sigma, t.sigma if t.roll_sigma is None else t.roll_sigma)


def camera_source(detections: Detections) -> str:
    """Where the camera's pitch and roll came from: "tilt" (the caller's measured tilt, fused
    with the scene), "lines" (the image's lines, fused with the scene) or "scene" (the boxes
    and bodies alone)."""
    return "scene" if detections.camera_tilt is None else detections.camera_tilt.source


def _solids(templates: list[Template], resolution: int) -> TemplateSolids | None:
    """The templates' surface samples and distance grids for the initialiser's overlap test."""
    if len(templates) < 2:
        return None
    grids, half = stack_grids([load_or_build(t, resolution) for t in templates])
    return TemplateSolids(torch.tensor(stack_surface_samples(templates), dtype=torch.float32), grids, half)


def _with_inferred_seat(init: SceneInit, fit: PersonFit, model: BodyModel, config: SeatConfig,
                        intr) -> tuple[SceneInit, np.ndarray, np.ndarray] | None:
    """``init`` with a box under a sitting body that nothing detected carries
    (:func:`holoscene.scene.inferred.infer_seat`), its 2D box (4,) and its prior size (3,); None
    when the body does not sit or something is under it."""
    if not config.enabled or not fit.mode.startswith("sitting"):
        return None
    rot = world_from_cam(init.pitch, init.roll).numpy()
    world = fit.vertices @ rot.T
    seat = world[model.region_vertex_ids("seat").numpy()]
    soles = world[model.region_vertex_ids("soles").numpy()]
    box = infer_seat(seat, soles, init.floor_y, init.centre, init.size, init.yaw, config)
    if box is None:
        return None
    centre, size, yaw = box
    corners = world_to_cam(box_corners_world(torch.tensor(centre[None]), torch.tensor(size[None]),
                                             torch.tensor([yaw], dtype=torch.float64)), init.pitch, init.roll)
    box_2d = projected_boxes(corners, intr).numpy()[0]
    logger.info("a seat inferred under the sitting body: %.2f x %.2f x %.2f m at (%.2f, %.2f, %.2f)",
                *size, *centre)
    grown = replace(init, centre=np.vstack([init.centre, centre]), size=np.vstack([init.size, size]),
                    yaw=np.append(init.yaw, yaw))
    return grown, box_2d, size


def fit_noise(fit: PersonFit) -> float | None:
    """A body fit's RMS 2D keypoint error over the diagonal of its fitted keypoints' image box
    (dimensionless; None without keypoints): how far its image evidence can be trusted."""
    err = np.asarray(fit.keypoint_error_px, dtype=np.float64)
    seen = np.isfinite(err)
    uv = np.asarray(fit.keypoints2d, dtype=np.float64)[seen]
    if len(uv) < 2:
        return None
    extent = float(np.hypot(*(uv.max(axis=0) - uv.min(axis=0))))
    return float(np.sqrt(np.mean(err[seen] ** 2)) / extent) if extent > 0 else None


def _scene_state(detections: Detections, fit: PersonFit | None, model: BodyModel | None,
                 config: ReconstructConfig, others: tuple[PersonFit, ...]) -> tuple[SceneState, list[str],
                                                                                    list[Template], list[str]]:
    """The scene's state after the initialiser, its objects' category names, templates and
    sources ("detection", or :data:`~holoscene.scene.inferred.INFERRED_SEAT` for a seat added
    under a sitting body). ``others``: the further people, whose feet join the floor fit."""
    cats = [resolve_category(o.category) for o in detections.objects]
    library = load_library(config.mesh_library) if config.mesh_library else None
    templates = [templates_for(c.name, library)[0] for c in cats]
    boxes = np.array([o.bbox for o in detections.objects], dtype=np.float64).reshape(-1, 4)
    sizes = np.array([c.size_prior for c in cats], dtype=np.float64).reshape(-1, 3)
    sole_ids = None if model is None else model.region_vertex_ids("soles").numpy()
    soles = None if fit is None or sole_ids is None else fit.vertices[sole_ids]
    init = initialise_scene(boxes, sizes, detections.intrinsics, None if fit is None else fit.vertices,
                            None if fit is None else fit.keypoints3d, soles, config.init, stack_outlines(templates),
                            None if fit is None or model is None else root_up(model, fit.params),
                            _tilt_prior(detections), _solids(templates, config.stage1.sdf_resolution),
                            None if fit is None or not config.init.body_noise_gain else fit_noise(fit),
                            () if sole_ids is None else tuple(o.vertices[sole_ids] for o in others))
    sources = ["detection"] * len(cats)
    grown = None if fit is None or model is None else _with_inferred_seat(init, fit, model, config.seat,
                                                                          detections.intrinsics)
    if grown is not None:
        init, box_2d, size = grown
        cats.append(resolve_category(GENERIC))
        templates.append(templates_for(GENERIC, None)[0])  # a plain box, whatever the library holds
        boxes, sizes = np.vstack([boxes, box_2d]), np.vstack([sizes, size])
        sources.append(INFERRED_SEAT)
    state = SceneState(init, sizes, templates, boxes, config.stage1.sdf_resolution,
                       config.stage1.penetration_cells, config.stage1.overlap_samples)
    return state, [c.name for c in cats], templates, sources


def _refresh_layout(state: SceneState, bodies: list[BodySnapshot], config: SceneInitConfig) -> None:
    """Re-enclose the body and the objects after Stage II moved them (floor = the fitted floor)."""
    pts = [box_corners_world(state.centre, state.size(), state.yaw).detach().double().numpy().reshape(-1, 3)]
    rot = world_from_cam(float(state.pitch), float(state.roll)).numpy()
    pts += [b.vertices @ rot.T for b in bodies]
    c, s = layout_around(np.concatenate(pts), float(state.floor_y), config)
    state.layout_centre, state.layout_size = torch.tensor(c, dtype=torch.float32), torch.tensor(s, dtype=torch.float32)


def _stage2_others(state: SceneState, detections: Detections, model: BodyModel, fits: list[PersonFit],
                   bodies: list[BodySnapshot], config: ReconstructConfig, report: Progress) -> list[dict]:
    """Stage II's body side for every person after the first (``bodies[1:]`` replaced in place):
    :func:`holoscene.fit_joint.fit_joint` with the scene held (no scene steps, no objects moved
    out of the body at the end), so the first person's joint fit stays as it is. Returns each
    one's log (support, lean, rescales)."""
    held = replace(config.joint, optimise_scene=False, clear_iterations=0)
    logs = []
    for k in range(1, len(fits)):
        report(f"stage2: person {fits[k].index}", 0.6 + 0.3 * k / len(fits))
        person = detections.people[fits[k].index]
        body = (model, fits[k], BodyTerms(model, person, fits[k], detections.intrinsics, config.body))
        params, log = fit_joint(state, detections.intrinsics, body, held)
        if params is not None:
            bodies[k] = _body_snapshot(model, params)
        logs.append({"index": fits[k].index, **{key: log[key] for key in ("support", "lean_deg", "body_rescale",
                                                                           "settle_rescale", "physics")}})
    return logs


def reconstruct(detections: Detections, model: BodyModel, config: ReconstructConfig = ReconstructConfig(),
                progress: Progress | None = None, body_result: BodyFitResult | None = None) -> Reconstruction:
    """Body, objects, floor, camera pitch/roll and layout from one image's detections.

    Args:
        body_result: a Stage I body fit of these detections to reuse (benchmarks run several
            scene variants on one body fit); None fits the bodies here.
    """
    report = progress or (lambda stage, fraction: None)
    timings: dict[str, float] = {}
    t = t_start = time.perf_counter()
    reused = body_result is not None
    if body_result is None and detections.people:
        body_result = fit_people(detections, model, config.body,
                                 lambda stage, f: report(f"stage1_body: {stage}", 0.4 * f))
    timings["stage1_body"] = time.perf_counter() - t if body_result is None else body_result.seconds
    fits = [p for p in (body_result.people if body_result else ()) if isinstance(p, PersonFit)]
    skipped = tuple((p.index, p.reason) for p in (body_result.people if body_result else ())
                    if not isinstance(p, PersonFit))
    report("stage1_body", 0.4)
    t = time.perf_counter()
    first = fits[0] if fits else None
    others = tuple(fits[1:]) if config.others_on_floor else ()
    state, categories, templates, sources = _scene_state(detections, first, model, config, others)
    switched = None  # another start: sitting on a seat, or standing for a sitter on a table
    if first is not None and config.stage2:
        detected = torch.tensor([src == "detection" for src in sources], dtype=torch.bool)
        switched = (seated_alternative(first, model, state, config.joint)
                    or standing_alternative(first, model, state, config.joint, detected))
    if switched is not None:  # the scene starts again from it
        first = fits[0] = switched
        state, categories, templates, sources = _scene_state(detections, first, model, config, others)
    scene_init = _snapshot(state)
    timings["scene_init"] = time.perf_counter() - t
    t = time.perf_counter()
    fit_scene_stage1(state, detections.intrinsics, config.stage1)
    timings["stage1_scene"] = time.perf_counter() - t
    scene_stage1 = _snapshot(state)
    bodies_stage1 = tuple(_body_snapshot(model, f.params) for f in fits)
    report("stage1_scene", 0.6)
    bodies = list(bodies_stage1)
    t = time.perf_counter()
    stage2_log: dict = {}
    if config.stage2 and (first is not None or state.num_objects):
        body = None
        if first is not None:
            person = detections.people[first.index]
            body = (model, first, BodyTerms(model, person, first, detections.intrinsics, config.body))
        params, log = fit_joint(state, detections.intrinsics, body, config.joint)
        if params is not None:
            bodies[0] = _body_snapshot(model, params)
        timings.update({f"stage2_{k}": v for k, v in log.items() if k.endswith("seconds")})
        stage2_log = {k: v for k, v in log.items() if not k.endswith("seconds")}
        stage2_log["pose_from_scene"] = None if switched is None else switched.mode
        if config.stage2_others and len(fits) > 1:
            stage2_log["others"] = _stage2_others(state, detections, model, fits, bodies, config, report)
    timings["stage2"] = time.perf_counter() - t
    _refresh_layout(state, bodies, config.init)
    # a reused body fit took its time elsewhere: count it once
    timings["total"] = time.perf_counter() - t_start + (body_result.seconds if reused else 0.0)
    report("done", 1.0)
    return Reconstruction(detections.intrinsics, tuple(categories), tuple(o.category for o in detections.objects),
                          tuple(templates), scene_init, scene_stage1, _snapshot(state), bodies_stage1,
                          tuple(bodies), None if not fits else model.faces.numpy().astype(np.int64), skipped,
                          timings, config, tuple(f.index for f in fits),
                          tuple(detections.people[f.index].keypoints for f in fits), stage2_log,
                          camera_source(detections), detections.intrinsics_source,
                          tuple(_detector(detections.people[f.index]) for f in fits), tuple(sources),
                          _tilt_sigma(detections), state.camera_cov,
                          object_detectors=tuple(_object_detector(o) for o in detections.objects))


def camera_sigmas(rec: Reconstruction) -> tuple[float | None, float | None, float | None]:
    """The spreads of the camera's pitch and roll (radians) and of its height above the floor
    (metres) that the evidence supports: from the joint floor solve's covariance (the Laplace
    approximation with the boxes marginalised out,
    :func:`holoscene.scene.floor_solve.camera_covariance`: the boxes, the body's up direction and
    feet, and the tilt prior when one is given), which Stage I and II do not update. Without it
    (no object, or the solve off): the given tilt's spreads and no height spread; None where
    nothing estimates one."""
    cov = rec.camera_cov
    if cov is not None:
        height = -float(rec.scene_init.floor_y)
        return math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1]), height * math.sqrt(cov[2, 2])
    if rec.tilt_sigma is not None:
        return rec.tilt_sigma[0], rec.tilt_sigma[1], None
    return None, None, None


def _tilt_sigma(detections: Detections) -> tuple[float, float] | None:
    """(pitch, roll) spreads of the detections' camera tilt, or None without one."""
    tilt = detections.camera_tilt
    if tilt is None:
        return None
    return float(tilt.sigma), float(tilt.sigma if tilt.roll_sigma is None else tilt.roll_sigma)


def _detector(person) -> dict | None:
    """``people[k].detector`` of result.json: ``{"sources": [...], "scores": {name: score}}``."""
    if not person.sources and not person.scores:
        return None
    return {"sources": list(person.sources), "scores": {k: round(v, 4) for k, v in person.scores}}


def _object_detector(obj) -> dict | None:
    """``objects[i].detector`` of result.json: ``{"name", "label", "score"}``, None when the
    detections do not say which detector gave the box."""
    return None if obj.detector is None else {"name": obj.detector, "label": obj.label, "score": obj.score}


def _cam_corners(snap: SceneSnapshot) -> np.ndarray:
    """(O, 8, 3) box corners in the camera frame."""
    world = box_corners_world(torch.tensor(snap.centre), torch.tensor(snap.size), torch.tensor(snap.yaw)).numpy()
    return world @ world_from_cam(snap.pitch, snap.roll).numpy()


def _person_json(rec: Reconstruction, k: int) -> dict:
    """``people[k]``: the same contract as ``holoscene fit-body``'s result (see holoscene.export)."""
    body = rec.bodies[k]
    intr = rec.intrinsics
    z = np.maximum(body.keypoints[:, 2], 1e-3)
    uv = np.stack([intr.fx * body.keypoints[:, 0] / z + intr.cx, intr.fy * body.keypoints[:, 1] / z + intr.cy], 1)
    record = {"index": rec.people_index[k] if k < len(rec.people_index) else k, "status": "fitted",
              "joint_stage2": k == 0 and rec.config.stage2,
              "keypoints3d": {"names": list(KEYPOINT_NAMES), "xyz": np.round(body.keypoints, 5).tolist()},
              "keypoints2d": {"names": list(KEYPOINT_NAMES), "uv": np.round(uv, 2).tolist()},
              "params": body.params.to_dict(), "num_vertices": len(body.vertices),
              "detector": rec.detectors[k] if k < len(rec.detectors) else None}
    if k < len(rec.detected_keypoints):
        det = rec.detected_keypoints[k]
        err = np.linalg.norm(uv - det[:, :2], axis=1)
        err[det[:, 2] <= 0] = np.nan
        record["keypoint_error_px"] = {n: (None if not np.isfinite(e) else round(float(e), 3))
                                       for n, e in zip(KEYPOINT_NAMES, err)}
        record["mean_keypoint_error_px"] = float(np.nanmean(err))
    return record


def result_json(rec: Reconstruction) -> dict:
    """The JSON document of ``result.json`` (field names read by external evaluators).

    ``objects[i]`` follow the detections' object order: ``detection_index``, ``source``
    ("detection"; "inferred_seat" for a box added under a sitting body that no detection
    carries, after the detected ones, with ``detection_index`` and ``input_category`` null),
    ``category`` (the canonical one; ``input_category`` as detected), ``detector`` (``{"name",
    "label", "score"}`` when the detections say which detector gave the box, else null),
    ``template``, ``center`` (camera frame),
    ``center_world``, ``size`` (full extents x, y = up, z), ``yaw`` (radians about world up),
    ``corners`` (8 x 3, camera frame). ``camera``: intrinsics and pitch/roll (radians), ``source``
    of pitch/roll ("tilt", "lines" or "scene", :func:`camera_source`), ``pitch_sigma`` and
    ``roll_sigma`` (radians: what the evidence supports, :func:`camera_sigmas`) and
    ``intrinsics_source`` ("given", "lines", "exif" or "default").
    ``floor``: ``normal`` (unit, pointing up, camera frame) and ``offset`` (metres) with
    normal . x + offset = 0 on the floor; ``floor_y`` is the floor's world height and
    ``height_sigma`` its spread (metres: the camera's height above it; null when not estimated).
    ``stage2``:
    the joint fit's counters (``body_steps_skipped``: diverged body steps, kept at the last body;
    ``lean_deg``: how far the body was leant about its feet after the settle). ``people[k]``:
    :func:`_person_json`, with ``detector`` ``{"sources", "scores"}`` when the detections say
    which detectors found the person (the built-in ones do), else null.
    """
    snap, intr = rec.scene, rec.intrinsics
    sigmas = camera_sigmas(rec)
    rot = world_from_cam(snap.pitch, snap.roll).numpy()
    corners = _cam_corners(snap)
    objects = []
    for i, (cat, tmpl) in enumerate(zip(rec.categories, rec.templates)):
        source = rec.object_sources[i] if i < len(rec.object_sources) else "detection"
        detected = source == "detection"
        raw = rec.input_categories[i] if detected else None
        det = rec.object_detectors[i] if detected and i < len(rec.object_detectors) else None
        objects.append({"detection_index": i if detected else None, "source": source, "category": cat,
                        "input_category": raw, "detector": det, "template": tmpl.name,
                        "center": (rot.T @ snap.centre[i]).tolist(), "center_world": snap.centre[i].tolist(),
                        "size": snap.size[i].tolist(), "yaw": float(snap.yaw[i]), "corners": corners[i].tolist()})
    normal, offset = floor_in_camera(snap.pitch, snap.roll, snap.floor_y)
    people = [_person_json(rec, k) for k in range(len(rec.bodies))]
    return {
        "frames": {"camera": "OpenCV: x right, y down, z forward; metres",
                   "world": "glTF: +y up, metres, origin at the camera centre",
                   "world_from_camera": rot.tolist()},
        "camera": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy, "width": intr.width,
                   "height": intr.height, "pitch": snap.pitch, "roll": snap.roll, "source": rec.camera_source,
                   "pitch_sigma": sigmas[0], "roll_sigma": sigmas[1],
                   "intrinsics_source": rec.intrinsics_source},
        "floor": {"normal": normal.tolist(), "offset": offset, "floor_y": snap.floor_y,
                  "height_sigma": sigmas[2]},
        "layout": {"center_world": snap.layout_centre.tolist(), "size": snap.layout_size.tolist(), "yaw": 0.0},
        "objects": objects,
        "people": people,
        "skipped_people": [{"index": i, "reason": r} for i, r in rec.skipped_people],
        "timings_s": rec.timings,
        "stage2": rec.stage2_log,
        "config": rec.config.to_dict(),
    }
