"""One call from a request to result files: used by the CLI and by the service's workers.

``run_job`` is the only entry point the service needs: it validates the request, runs the
detectors when no detections are given, fits, exports and (when available) runs the independent
physics check, writing into one output directory:

- ``result.json``: the reconstruction (:func:`holoscene.reconstruct.result_json`),
- ``scene.glb``: glTF scene, world frame (+y up, metres), nodes ``body``, ``object:<name>``,
  ``floor`` (the physics check's contract),
- ``overlay.png``: the meshes drawn over the input image (or a blank canvas of its size),
- ``report.json`` and ``check.png``: the physics check (unless ``options.check`` is false).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from holoscene.camera import Intrinsics
from holoscene.errors import InputError, ModelUnavailableError
from holoscene.io import Detections, parse_camera_tilt, parse_detections

if TYPE_CHECKING:
    from holoscene.body.model import BodyModel

logger = logging.getLogger(__name__)

Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class JobRequest:
    """What a caller sends: detections (decoded JSON) and/or an image (encoded bytes), options."""

    detections: dict | None
    image: bytes | None
    options: dict


@dataclass(frozen=True)
class ReconstructOptions:
    """Options a request may set (``options`` JSON). Unknown keys are an error.

    Attributes:
        check: run the physics check (``physics_check``) and write ``report.json``.
        stage2: run the joint Stage II after Stage I (False: the paper's "w/o joint" row).
        camera_tilt: a measured camera tilt ``{"pitch", "roll"[, "sigma"]}`` (radians, see
            :mod:`holoscene.io`) for a request whose detections do not carry one (a photo alone).
        camera_from_lines: with an image beside detections that carry no ``camera_tilt`` (and
            no ``camera_tilt`` option), read pitch and roll from the image's lines
            (:mod:`holoscene.detect.vanishing`; and the focal length, when the detections carry no
            camera); as the photo path always does. False: the scene alone sets the camera.
    """

    check: bool = True
    stage2: bool = True
    camera_tilt: dict | None = None
    camera_from_lines: bool = True

    @classmethod
    def from_dict(cls, raw: Any) -> ReconstructOptions:
        if raw is None:
            return cls()
        if not isinstance(raw, dict):
            raise InputError("options", f"expected a JSON object, got {type(raw).__name__}")
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(raw) - known)
        if unknown:
            raise InputError(f"options.{unknown[0]}", f"unknown option; known options: {sorted(known)}")
        values = {}
        for name in ("check", "stage2", "camera_from_lines"):
            value = raw.get(name, getattr(cls, name))
            if not isinstance(value, bool):
                raise InputError(f"options.{name}", f"expected true or false, got {value!r}")
            values[name] = value
        tilt = raw.get("camera_tilt")
        if tilt is not None:
            parse_camera_tilt(tilt, "options.camera_tilt")
        return cls(**values, camera_tilt=tilt)


def warm() -> None:
    """Load what every job needs (the body model) so that the first job does not pay for it."""
    from holoscene.body.anny_model import get_anny_body

    get_anny_body()


def _image_size_from_bytes(image: bytes) -> tuple[int, int]:
    """Upright (width, height) from the header (EXIF quarter turns swap them); InputError("image")."""
    from holoscene.detect.image import image_size

    return image_size(image)


def _with_tilt(doc: dict, options: ReconstructOptions) -> dict:
    """The detections document with ``options.camera_tilt`` put in (it may be given once)."""
    if options.camera_tilt is None:
        return doc
    if doc.get("camera_tilt") is not None:
        raise InputError("options.camera_tilt", "the detections carry a camera_tilt already")
    return {**doc, "camera_tilt": options.camera_tilt}


def with_lines_camera(doc: dict, image: bytes, image_size: tuple[int, int]) -> dict:
    """``doc`` (detections, validated here) with ``camera_tilt`` (source "lines") and, when it
    has no ``camera``, ``camera`` from the photo's EXIF focal length (source "exif") or, without
    one, when the lines give the focal length, read from the image's lines
    (:func:`holoscene.detect.vanishing.camera_from_image`, the people's keypoint boxes left out);
    ``doc`` itself when the lines are weak or the detectors' package is not importable. A focal
    length found on an image of another size than the detections' is scaled to theirs."""
    parsed = parse_detections(doc, image_size=image_size)
    try:
        from holoscene.detect import exif_intrinsics, load_image, person_boxes
        from holoscene.detect.vanishing import camera_from_image, detections_entries
    except ImportError:  # the detectors are an optional part
        return doc
    rgb = load_image(image)
    h, w = rgb.shape[:2]
    width, height = parsed.intrinsics.width, parsed.intrinsics.height
    k = w / width
    exclude = person_boxes([{"keypoints": p.keypoints.tolist()} for p in parsed.people]) * k
    given = None
    if doc.get("camera") is not None:
        i = parsed.intrinsics
        given = Intrinsics(width=w, height=h, fx=i.fx * k, fy=i.fy * (h / height), cx=i.cx * k, cy=i.cy * (h / height))
    else:  # the photo's EXIF focal length, when it has one, is the camera the detections lack
        given = exif_intrinsics(image, w, h)
        if given is not None:
            f = given.fx / k
            doc = {**doc, "camera": {"fx": f, "fy": f, "cx": width / 2.0, "cy": height / 2.0, "source": "exif"}}
    found = camera_from_image(rgb, given, exclude)
    if found is None:
        logger.info("the image's lines are too weak for the camera: the scene sets it")
        return doc
    entries = detections_entries(found, w, h)
    out = {**doc, "camera_tilt": entries["camera_tilt"]}
    if doc.get("camera") is None and "camera" in entries:
        f = entries["camera"]["fx"] / k
        out["camera"] = {"fx": f, "fy": f, "cx": width / 2.0, "cy": height / 2.0, "source": "lines"}
    return out


def resolve_detections(req: JobRequest) -> Detections:
    """Parse the request's detections, or run the built-in detectors on its image."""
    if req.detections is None and req.image is None:
        raise InputError("detections", "send detections, an image, or both")
    options = ReconstructOptions.from_dict(req.options)
    if req.detections is not None:
        size = _image_size_from_bytes(req.image) if req.image is not None else None
        doc = _with_tilt(req.detections, options)
        if (req.image is not None and options.camera_from_lines and isinstance(doc, dict)
                and doc.get("camera_tilt") is None):
            doc = with_lines_camera(doc, req.image, size)
        return parse_detections(doc, image_size=size)
    try:
        from holoscene import detect
    except ImportError as exc:  # the detectors are an optional part
        raise ModelUnavailableError(
            "no detections were given and the built-in detectors are not installed") from exc
    found = detect.detections_from_image(req.image)  # the encoded photo: its EXIF may give the focal length
    if options.camera_tilt is not None:  # the caller's measured tilt replaces the lines' one
        found.pop("camera_tilt", None)
    if not found.get("people") and not found.get("objects"):
        raise InputError("image", "the built-in detectors found no person and no furniture in the image; "
                                  "send detections instead")
    return parse_detections(_with_tilt(found, options))


def validate_request(req: JobRequest) -> None:
    """Fast checks done before a job is queued (raises InputError / ModelUnavailableError)."""
    options = ReconstructOptions.from_dict(req.options)
    if req.detections is None and req.image is None:
        raise InputError("detections", "send detections, an image, or both")
    if req.detections is not None:
        size = _image_size_from_bytes(req.image) if req.image is not None else None
        parse_detections(_with_tilt(req.detections, options), image_size=size)
    else:
        _image_size_from_bytes(req.image)
        try:
            from holoscene import detect
        except ImportError as exc:
            raise ModelUnavailableError("no detections were given and the built-in detectors are "
                                        "not installed") from exc
        if hasattr(detect, "models_available") and not detect.models_available():
            raise ModelUnavailableError("no detections were given and the detector models are not "
                                        "installed: run `bash scripts/setup.sh`")


def run_job(req: JobRequest, out_dir: Path, progress: Progress | None = None,
            mesh_library: str | None = None, body_model: BodyModel | None = None) -> dict:
    """Run a whole request; writes the files listed in the module docstring into ``out_dir``.

    Args:
        req: the request (validated again here).
        out_dir: where the files go (created).
        progress: ``progress(stage, fraction)`` along the way.
        mesh_library: a trusted folder of user meshes replacing the templates (CLI only: a
            request never names a path).
        body_model: the body model (CLI only, e.g. the user's SMPL-X); None: the default Anny.

    Returns:
        ``{"files": [...], "timings": {stage: seconds}, "people": n, "objects": n, "plausible"}``.
    """
    from holoscene.body.anny_model import get_anny_body
    from holoscene.fit_body import torch_threads
    from holoscene.outputs import write_outputs
    from holoscene.reconstruct import ReconstructConfig, reconstruct

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    options = ReconstructOptions.from_dict(req.options)
    report = progress or (lambda stage, fraction: None)
    t0 = time.perf_counter()
    report("detections", 0.0)
    detections = resolve_detections(req)
    timings = {"detections": time.perf_counter() - t0}
    config = ReconstructConfig(stage2=options.stage2, mesh_library=mesh_library)
    with torch_threads(config.body.torch_threads):  # small tensors: one thread is fastest
        rec = reconstruct(detections, body_model or get_anny_body(), config,
                          lambda stage, f: report("reconstructed" if stage == "done" else stage, 0.02 + 0.88 * f))
    timings.update(rec.timings)  # stage1_body, scene_init, stage1_scene, stage2, total
    timings["body_fit"] = rec.timings.get("stage1_body", 0.0)
    t0 = time.perf_counter()
    paths = write_outputs(rec, out_dir, _pil_image(req.image))
    timings["export"] = time.perf_counter() - t0
    plausible = None
    if options.check:
        report("physics check", 0.92)
        t0 = time.perf_counter()
        plausible = run_physics_check(paths["glb"], out_dir)
        timings["physics_check"] = time.perf_counter() - t0
    report("done", 1.0)
    files = sorted(p.name for p in out_dir.iterdir() if not p.name.startswith("."))
    return {"files": files, "timings": timings, "people": len(rec.bodies), "objects": len(rec.categories),
            "skipped_people": [list(s) for s in rec.skipped_people], "plausible": plausible,
            "options": options.__dict__}


def _pil_image(image: bytes | None):
    """The request's image as an upright RGB PIL image (None without one)."""
    if image is None:
        return None
    from PIL import Image

    from holoscene.detect.image import load_image

    return Image.fromarray(load_image(image))


def run_physics_check(glb_path: Path, out_dir: Path) -> bool | None:
    """The independent check of the written ``scene.glb``: ``report.json`` and ``check.png``.

    Returns the verdict, or None when the check could not run (the reason is logged and written
    to ``report_error.txt``; the reconstruction itself stands).
    """
    import physics_check

    try:
        scene = physics_check.load_glb(glb_path)
        result = physics_check.check_scene(scene, None, picture_path=out_dir / "check.png")
    except physics_check.PhysicsCheckError as exc:
        logger.warning("physics check failed: %s", exc)
        (out_dir / "report_error.txt").write_text(f"physics check failed: {exc}\n")
        return None
    tmp = out_dir / ".report.json.tmp"
    tmp.write_text(result.model_dump_json(indent=1))
    tmp.replace(out_dir / "report.json")
    return bool(result.plausible)


def warm_physics_check(templates=None) -> tuple[int, float]:
    """Decompose every built-in template once into the physics check's cache (coacd, minutes on
    a fresh machine), so that no request pays for it: a reconstruction writes each object as its
    unit template under a box transform (:mod:`holoscene.glb`), and the check caches convex parts
    per template mesh. The templates go through a GLB written and read back exactly as a
    reconstruction's, so the cache keys are the ones a request computes.

    Args:
        templates: the templates to decompose (default: every built-in one).

    Returns:
        (number of templates, seconds).
    """
    import tempfile

    import physics_check
    from holoscene.glb import MeshNode, box_matrix, floor_quad, write_glb
    from holoscene.scene.templates import all_builtin_templates
    from physics_check.prepare import prepare_mesh, resolve_cache_dir

    t0 = time.perf_counter()
    templates = all_builtin_templates() if templates is None else templates
    nodes = [MeshNode(f"object:{i}_{t.category}", t.vertices, t.faces, {"role": "object", "template": t.name},
                      matrix=box_matrix([3.0 * i, 0.5, 0.0], [1.0, 1.0, 1.0], 0.0))
             for i, t in enumerate(templates)]
    nodes.append(MeshNode("floor", *floor_quad(0.0, (0.0, 0.0), 4.0), {"role": "floor", "floor_y": 0.0}))
    config = physics_check.CheckConfig()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "templates.glb"
        write_glb(path, nodes, {})
        scene = physics_check.load_glb(path)
    cache = resolve_cache_dir(config)
    for mesh in scene.meshes:
        prepare_mesh(mesh, config, cache)
    return len(templates), time.perf_counter() - t0


def load_json_file(path: str | Path, field: str) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError(field, f"file not found: {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(field, f"{path} is not valid JSON: {exc}") from None
