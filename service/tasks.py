"""What the worker processes run: thin adapters from a job's input directory to the libraries.

A job's inputs are stored as files in ``<job>/input/`` (written by the server, read by the
worker), so a queued job survives a restart. The file names are fixed here; no name a client
sent is ever used.

The settings name these functions (``reconstruct_task``, ``validate_task``,
``plausibility_task``, ``warm_task``); tests may name others with the same signatures.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

Progress = Callable[[str, float], None]
log = logging.getLogger(__name__)

IMAGE_FILE = "image"
DETECTIONS_FILE = "detections.json"
OPTIONS_FILE = "options.json"
SCENE_FILE = "scene.glb"
PLAUSIBILITY_FILE = "plausibility.json"  # roles, floor and config of a plausibility request


@dataclass(frozen=True)
class ReconstructionInputs:
    """A reconstruction request as the worker sees it (same fields as ``JobRequest``)."""

    detections: dict[str, Any] | None
    image: bytes | None
    options: dict[str, Any]


def write_reconstruction_inputs(input_dir: Path, inputs: ReconstructionInputs) -> None:
    input_dir.mkdir(parents=True, exist_ok=True)
    if inputs.image is not None:
        (input_dir / IMAGE_FILE).write_bytes(inputs.image)
    if inputs.detections is not None:
        (input_dir / DETECTIONS_FILE).write_text(json.dumps(inputs.detections))
    (input_dir / OPTIONS_FILE).write_text(json.dumps(inputs.options))


def read_reconstruction_inputs(input_dir: Path) -> ReconstructionInputs:
    image = input_dir / IMAGE_FILE
    detections = input_dir / DETECTIONS_FILE
    return ReconstructionInputs(
        detections=json.loads(detections.read_text()) if detections.exists() else None,
        image=image.read_bytes() if image.exists() else None,
        options=json.loads((input_dir / OPTIONS_FILE).read_text()),
    )


def _job_request(inputs: ReconstructionInputs):
    from holoscene.pipeline import JobRequest

    return JobRequest(detections=inputs.detections, image=inputs.image, options=inputs.options)


def validate(inputs: ReconstructionInputs) -> None:
    """The pipeline's fast checks (raises InputError / ModelUnavailableError)."""
    from holoscene.pipeline import validate_request

    validate_request(_job_request(inputs))


def reconstruct(input_dir: Path, out_dir: Path, progress: Progress) -> dict:
    """Run the whole pipeline on one stored request; writes result.json, scene.glb, ..."""
    from holoscene.pipeline import run_job

    return run_job(_job_request(read_reconstruction_inputs(input_dir)), out_dir, progress)


def warm() -> None:
    """Load the body model and templates once per worker (``holoscene.pipeline.warm``), and the
    built-in detectors when they are installed (optional: without them, image-only requests
    get a 422 that says how to install them, and the service is still ready)."""
    from holoscene import pipeline
    from holoscene.errors import ModelUnavailableError

    warm_fn = getattr(pipeline, "warm", None)
    if warm_fn is not None:
        warm_fn()
    try:
        from holoscene import detect

        detect.preload()
    except (ImportError, ModelUnavailableError) as exc:
        log.warning("built-in detectors not loaded: %s", exc)


def mesh_file_name(index: int) -> str:
    """Stored name of the ``index``-th OBJ of a plausibility request."""
    return f"mesh-{int(index):03d}.obj"


def read_plausibility_inputs(input_dir: Path) -> tuple[bytes | None, list[bytes], dict]:
    """(GLB bytes or None, OBJ bytes in request order, {"roles", "floor_y", "config"})."""
    meta = json.loads((input_dir / PLAUSIBILITY_FILE).read_text())
    scene = input_dir / SCENE_FILE
    objs = [(input_dir / mesh_file_name(i)).read_bytes() for i in range(len(meta["roles"]))]
    return (scene.read_bytes() if scene.exists() else None), objs, meta


#: CheckConfig fields a client may set: scalars only (never ``cache_dir``: no client string
#: reaches a path; never the coacd settings or ``max_faces``: they bound the server's work).
_CLIENT_CONFIG_FIELDS = (
    "contact_tolerance_mm", "penetration_eps_mm", "max_penetration_mm", "support_normal_min",
    "object_density", "body_density", "object_sim_s", "body_sim_s", "max_tilt_deg", "max_drop_mm",
    "max_body_drop_mm", "body_max_tilt_deg", "timestep", "friction", "simulate",
    "intersection_volumes", "object_decomposition", "body_decomposition",
)
_CHOICES = {"object_decomposition": ("coacd", "hull", "shell_hulls"),
            "body_decomposition": ("auto", "part_hulls", "coacd", "hull")}
_MAX_SIM_S = 10.0


def _config_value(key: str, value: Any, default: Any) -> Any:
    from holoscene.errors import InputError

    where = f"config.{key}"
    if key in _CHOICES:
        if value not in _CHOICES[key]:
            raise InputError(where, f"must be one of {list(_CHOICES[key])}, got {value!r}")
        return value
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(where, f"expected true or false, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(where, f"expected a finite number, got {value!r}")
    if value < 0 or (key == "timestep" and value <= 0):
        raise InputError(where, f"must be positive, got {value!r}")
    if key.endswith("_sim_s") and value > _MAX_SIM_S:
        raise InputError(where, f"at most {_MAX_SIM_S:g} s of simulation, got {value!r}")
    if key == "timestep" and value < 1e-4:
        raise InputError(where, f"at least 1e-4 s, got {value!r}")
    return float(value)


def check_config(raw: dict[str, Any]):
    """A ``physics_check.CheckConfig`` from a request's ``config`` JSON (InputError naming
    ``config.<key>`` for anything unknown, out of range or not a client setting)."""
    from holoscene.errors import InputError
    from physics_check import CheckConfig

    default = CheckConfig()
    values = {}
    for key, value in raw.items():
        if key not in _CLIENT_CONFIG_FIELDS:
            raise InputError(f"config.{key}", "unknown or not settable by a client; settable: "
                             + ", ".join(_CLIENT_CONFIG_FIELDS))
        values[key] = _config_value(key, value, getattr(default, key))
    return CheckConfig(**values)


def obj_mesh_names(roles: list[str]) -> list[str]:
    """Scene names of OBJ meshes from their roles: ``body`` (or ``body:<i>`` when several),
    ``object:<i>``; ``i`` is the mesh's position in the request."""
    bodies = roles.count("body")
    return ["body" if role == "body" and bodies == 1 else f"{role}:{i}"
            for i, role in enumerate(roles)]


def plausibility(input_dir: Path, out_dir: Path, progress: Progress) -> dict:
    """Run the physics check on a stored scene (GLB or OBJ meshes); writes ``report.json``."""
    import physics_check

    glb, objs, meta = read_plausibility_inputs(input_dir)
    progress("load", 0.0)
    config = check_config(meta["config"])
    if glb is not None:
        scene = physics_check.scene_from_glb_bytes(glb, meta["floor_y"])
    else:
        roles = meta["roles"]
        scene = physics_check.scene_from_obj_meshes(
            list(zip(obj_mesh_names(roles), roles, objs)), meta["floor_y"])
    progress("check", 0.1)
    report = physics_check.check_scene(scene, config)
    (out_dir / "report.json").write_text(report.model_dump_json(indent=2))
    progress("done", 1.0)
    return {"timings": dict(report.timings_s), "plausible": report.plausible}
