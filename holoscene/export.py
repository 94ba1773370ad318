"""Result export: ``result.json`` fields for fitted bodies, and OBJ / GLB meshes.

``result.json`` contract (external evaluators read these names; fields are added, never
renamed): ``people[i].keypoints3d = {"names": [...], "xyz": [[x, y, z], ...]}`` in the camera
frame (metres) with the COCO names first; ``people[i].keypoints2d = {"names", "uv"}`` reprojected,
in pixels. GLB files are in glTF's frame (world: +y up, metres): camera-frame points are mapped by
``world_from_cam(pitch, roll)`` (pitch = roll = 0 when the camera pose is unknown).
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

import numpy as np
import trimesh

from holoscene.body.keypoints import NAMES
from holoscene.camera import world_from_cam
from holoscene.fit_body import BodyFitResult, PersonFit, SkippedPerson


def _finite_or_none(values: np.ndarray) -> list:
    return [None if not np.isfinite(v) else round(float(v), 3) for v in values]


def person_to_dict(fit: PersonFit | SkippedPerson, include_mesh: bool = False) -> dict:
    """The JSON record of one person (see the module docstring for the fixed field names)."""
    if isinstance(fit, SkippedPerson):
        return {"index": fit.index, "status": "skipped", "reason": fit.reason}
    record = {
        "index": fit.index,
        "status": "fitted",
        "keypoints3d": {"names": list(NAMES), "xyz": np.round(fit.keypoints3d, 5).tolist()},
        "keypoints2d": {"names": list(NAMES), "uv": np.round(fit.keypoints2d, 2).tolist()},
        "keypoint_error_px": dict(zip(NAMES, _finite_or_none(fit.keypoint_error_px))),
        "mean_keypoint_error_px": float(np.nanmean(fit.keypoint_error_px)),
        "params": fit.params.to_dict(),
        "shape": fit.shape_summary,
        "mode": fit.mode,
        "flipped": fit.flipped,
        "start_losses": fit.start_losses,
        "stage_losses": fit.stage_losses,
        "stage_seconds": fit.stage_seconds,
        "evaluations": fit.evaluations,
    }
    if include_mesh:
        record["vertices"] = np.round(fit.vertices, 5).tolist()
        record["faces"] = fit.faces.tolist()
    return record


def body_result_to_dict(result: BodyFitResult, model_name: str) -> dict:
    """The whole ``result.json`` of ``holoscene fit-body``."""
    return {
        "frames": {"keypoints3d": "camera (OpenCV: x right, y down, z forward), metres",
                   "keypoints2d": "pixels (u right, v down)"},
        "body_model": model_name,
        "people": [person_to_dict(p) for p in result.people],
        "seconds": result.seconds,
        "config": result.config.to_dict(),
    }


def write_json_atomic(path: str | Path, data: dict) -> None:
    """Write JSON to ``path`` atomically (temporary file in the same directory, then rename).

    The file gets the mode any new file gets (0666 less the umask, 0644 usually), as
    ``Path.write_text`` gives it; ``tempfile.mkstemp`` would make it 0600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=1, allow_nan=False)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def cam_to_world_points(points_cam: np.ndarray, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """(N, 3) camera-frame points -> (N, 3) world (glTF, +y up) points."""
    rot = world_from_cam(float(pitch), float(roll)).numpy()
    return np.asarray(points_cam, dtype=np.float64) @ rot.T


def body_mesh_world(fit: PersonFit, pitch: float = 0.0, roll: float = 0.0) -> trimesh.Trimesh:
    """The fitted body as a trimesh in the world frame."""
    return trimesh.Trimesh(cam_to_world_points(fit.vertices, pitch, roll), fit.faces, process=False)


def write_body_meshes(result: BodyFitResult, out_dir: str | Path, fmt: str = "glb") -> list[Path]:
    """Write the fitted bodies as one GLB (nodes ``body`` / ``body:<i>``) or one OBJ per person.

    Returns the written paths.
    """
    if fmt not in ("glb", "obj"):
        raise ValueError(f"mesh format must be 'glb' or 'obj', got {fmt!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fits = [p for p in result.people if isinstance(p, PersonFit)]
    if fmt == "obj":
        paths = []
        for fit in fits:
            path = out_dir / f"body_{fit.index}.obj"
            body_mesh_world(fit).export(path)
            paths.append(path)
        return paths
    scene = trimesh.Scene()
    for n, fit in enumerate(fits):
        scene.add_geometry(body_mesh_world(fit), node_name="body" if n == 0 else f"body:{fit.index}",
                           geom_name=f"body_{fit.index}")
    path = out_dir / "bodies.glb"
    scene.export(path)
    return [path]
