"""Input formats: the project's detections file, OpenPose JSON, COCO-17 and MediaPipe-33.

The detections format (one for the whole project)::

    {"image_size": [w, h],
     "camera": {"fx": ..., "fy": ..., "cx": ..., "cy": ...},          # optional
     "camera_tilt": {"pitch": ..., "roll": ..., "sigma": ...},       # optional, radians
     "people": [{"format": "coco17" | "body25" | "mediapipe33",
                 "keypoints": [[x, y, c], ...]}],
     "objects": [{"category": "chair", "bbox": [x1, y1, x2, y2], "score": 0.9}]}

``camera_tilt`` is a measured camera pitch and roll (radians, the sign conventions of
``result.json``'s ``camera``: pitch > 0 looks down) with its spread ``sigma`` (radians, default
1 degree), e.g. from a phone's gravity sensor or a levelled tripod. The scene fit then takes it
as a prior on the camera, weighed against what the boxes and the body say. Optional keys of
``camera_tilt``: ``roll_sigma`` (radians, the roll's own spread; default ``sigma``) and
``source``, where the tilt came from: ``"tilt"`` (measured, the default) or ``"lines"`` (read
from the image's lines by :mod:`holoscene.detect.vanishing`); ``camera`` may carry ``source``
too: ``"given"`` (the default), ``"lines"`` (a focal length read from the image's lines) or ``"exif"``
(a photo's EXIF 35 mm equivalent focal length).
``result.json`` reports both (``camera.source``, ``camera.intrinsics_source``).

OpenPose's own ``{"people": [{"pose_keypoints_2d": [x, y, c, ...]}]}`` is accepted too (it
then needs ``image_size`` beside it, or the caller passes one). A keypoint with confidence 0 is
missing. Every error is an :class:`~holoscene.errors.InputError` naming the JSON field.

All keypoints are converted to one internal order, :data:`holoscene.body.keypoints.NAMES`
(COCO-17, then big toe, small toe and heel per foot: 23 points).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from holoscene.body.keypoints import FORMATS, to_internal
from holoscene.camera import Intrinsics
from holoscene.errors import InputError

#: How far outside the image a keypoint may lie before it is rejected, as a fraction of the
#: image's larger side (detectors do extrapolate a little past the border).
MAX_OUTSIDE_FRACTION = 0.5
MAX_PEOPLE = 20
MAX_OBJECTS = 50
MAX_IMAGE_SIDE = 20000


@dataclass(frozen=True)
class PersonDetection:
    """One person's 2D keypoints in the internal order.

    Attributes:
        keypoints: (K, 3) float64 array of (u, v, confidence) in pixels, K = 23; confidence 0
            marks a missing keypoint.
        source_format: the format the keypoints came in.
        sources: the detectors that found the person (e.g. ``("blazepose", "movenet")``, as
            :func:`holoscene.detect.detections_from_image` writes them), empty when not said.
        scores: each source's score in [0, 1].
    """

    keypoints: np.ndarray
    source_format: str
    sources: tuple[str, ...] = ()
    scores: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class ObjectDetection:
    """One object's 2D box. ``bbox`` is (x1, y1, x2, y2) in pixels; ``detector`` and ``label``:
    the detector that gave it and its own label (the document's optional ``source`` and
    ``label``, e.g. "nanodet-coco" and "couch"), None when not said."""

    category: str
    bbox: tuple[float, float, float, float]
    score: float = 1.0
    detector: str | None = None
    label: str | None = None


#: default spread of a measured camera tilt (radians): a phone's gravity sensor is good to well
#: under a degree when the phone is still, a hand-held shot less
DEFAULT_TILT_SIGMA = math.radians(1.0)
MAX_TILT = math.radians(80.0)
#: ``camera_tilt.source``: measured by the caller (a gravity sensor, a levelled tripod) or read
#: from the image's lines
TILT_SOURCES = ("tilt", "lines")
#: ``camera.source``: the caller's camera, or a focal length read from the image's lines
CAMERA_SOURCES = ("given", "lines", "exif")


@dataclass(frozen=True)
class CameraTilt:
    """A measured camera orientation relative to gravity: ``pitch`` and ``roll`` (radians, the
    conventions of :func:`holoscene.camera.world_from_cam`) and their spread ``sigma`` (radians)."""

    pitch: float
    roll: float
    sigma: float = DEFAULT_TILT_SIGMA
    #: the roll's own spread (radians); None: ``sigma``
    roll_sigma: float | None = None
    #: where it came from: one of :data:`TILT_SOURCES`
    source: str = "tilt"


@dataclass(frozen=True)
class Detections:
    """Everything the fit starts from: image size, intrinsics, people and objects."""

    intrinsics: Intrinsics
    people: tuple[PersonDetection, ...]
    objects: tuple[ObjectDetection, ...] = field(default_factory=tuple)
    camera_given: bool = False
    camera_tilt: CameraTilt | None = None
    #: where the intrinsics came from: "given", "lines", "exif" (:data:`CAMERA_SOURCES`) or "default"
    intrinsics_source: str = "default"


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(where, f"expected a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(where, f"must be finite, got {value!r}")
    return v


def _image_size(raw: Any) -> tuple[int, int]:
    if not isinstance(raw, (list, tuple)) or len(raw) != 2:
        raise InputError("image_size", f"expected [width, height], got {raw!r}")
    w = _number(raw[0], "image_size[0]")
    h = _number(raw[1], "image_size[1]")
    if w < 1 or h < 1 or w > MAX_IMAGE_SIDE or h > MAX_IMAGE_SIDE or w != int(w) or h != int(h):
        raise InputError("image_size", f"expected two integers in [1, {MAX_IMAGE_SIDE}], got {raw!r}")
    return int(w), int(h)


def _camera(raw: Any, width: int, height: int) -> Intrinsics:
    if not isinstance(raw, dict):
        raise InputError("camera", f"expected an object with fx, fy, cx, cy, got {type(raw).__name__}")
    values = {}
    for key in ("fx", "fy", "cx", "cy"):
        if key not in raw:
            raise InputError(f"camera.{key}", "is required when camera is given")
        values[key] = _number(raw[key], f"camera.{key}")
    _source(raw, "camera", CAMERA_SOURCES)
    return Intrinsics(width=width, height=height, **values)


def _source(raw: dict, where: str, allowed: tuple[str, ...]) -> str:
    """``raw["source"]`` checked against ``allowed`` (default: the first)."""
    source = raw.get("source", allowed[0])
    if source not in allowed:
        raise InputError(f"{where}.source", f"expected one of {list(allowed)}, got {source!r}")
    return source


def parse_camera_tilt(raw: Any, where: str = "camera_tilt") -> CameraTilt:
    """Validate ``{"pitch": rad, "roll": rad, "sigma": rad}`` (sigma optional); ``where`` is the
    JSON path named in errors."""
    if not isinstance(raw, dict):
        raise InputError(where, f"expected an object with pitch, roll (and sigma), got {type(raw).__name__}")
    unknown = sorted(set(raw) - {"pitch", "roll", "sigma", "roll_sigma", "source"})
    if unknown:
        raise InputError(f"{where}.{unknown[0]}", "unknown key; expected pitch, roll, sigma, roll_sigma "
                                                  "(radians), source")
    values = {}
    for key in ("pitch", "roll"):
        if key not in raw:
            raise InputError(f"{where}.{key}", f"is required when {where} is given (radians)")
        values[key] = _number(raw[key], f"{where}.{key}")
        if abs(values[key]) > MAX_TILT:
            raise InputError(f"{where}.{key}", f"must be within +-{MAX_TILT:.3f} rad (80 degrees), "
                                               f"got {values[key]!r}: degrees given as radians?")
    spreads = {}
    for key in ("sigma", "roll_sigma"):
        value = raw.get(key, DEFAULT_TILT_SIGMA if key == "sigma" else None)
        if value is None:
            continue
        spreads[key] = _number(value, f"{where}.{key}")
        if not 1e-4 <= spreads[key] <= 0.5:
            raise InputError(f"{where}.{key}", f"must be in [0.0001, 0.5] rad, got {spreads[key]!r}")
    return CameraTilt(values["pitch"], values["roll"], spreads["sigma"], spreads.get("roll_sigma"),
                      _source(raw, where, TILT_SOURCES))


def _person_sources(person: dict, where: str) -> tuple[tuple[str, ...], tuple[tuple[str, float], ...]]:
    """A person's optional ``sources`` (list of detector names) and ``scores`` ({name: score in
    [0, 1]}), validated."""
    sources = person.get("sources", [])
    if not isinstance(sources, list) or not all(isinstance(x, str) and 0 < len(x) <= 64 for x in sources):
        raise InputError(f"{where}.sources", f"expected a list of detector names, got {sources!r:.80}")
    scores = person.get("scores", {})
    if not isinstance(scores, dict):
        raise InputError(f"{where}.scores", f"expected an object {{detector: score}}, got {type(scores).__name__}")
    out = []
    for name, value in scores.items():
        score = _number(value, f"{where}.scores.{name}")
        if not 0.0 <= score <= 1.0:
            raise InputError(f"{where}.scores.{name}", f"must be in [0, 1], got {score!r}")
        out.append((str(name), score))
    return tuple(sources), tuple(out)


def parse_keypoints(raw: Any, fmt: str, where: str, width: int, height: int) -> np.ndarray:
    """Validate a keypoint list and convert it to the internal order.

    Args:
        raw: ``[[x, y, c], ...]`` (or a flat ``[x, y, c, ...]`` list) in the format ``fmt``.
        fmt: one of :data:`holoscene.body.keypoints.FORMATS`.
        where: the JSON path used in error messages.
        width, height: image size (px) for the outside-the-image check.

    Returns:
        (23, 3) float64 array (u, v, confidence), internal order.
    """
    if fmt not in FORMATS:
        raise InputError(f"{where}.format", f"unknown format {fmt!r}; expected one of {sorted(FORMATS)}")
    n = FORMATS[fmt]
    if not isinstance(raw, (list, tuple)):
        raise InputError(f"{where}.keypoints", f"expected a list, got {type(raw).__name__}")
    if raw and not isinstance(raw[0], (list, tuple)):
        if len(raw) % 3:
            raise InputError(f"{where}.keypoints", f"a flat list needs 3 numbers per keypoint, got {len(raw)}")
        raw = [raw[i:i + 3] for i in range(0, len(raw), 3)]
    if len(raw) != n:
        raise InputError(f"{where}.keypoints", f"format {fmt} needs {n} keypoints, got {len(raw)}")
    arr = np.zeros((n, 3))
    for i, row in enumerate(raw):
        if not isinstance(row, (list, tuple)) or len(row) not in (2, 3, 4):
            raise InputError(f"{where}.keypoints[{i}]", f"expected [x, y, confidence], got {row!r}")
        arr[i, 0] = _number(row[0], f"{where}.keypoints[{i}][0]")
        arr[i, 1] = _number(row[1], f"{where}.keypoints[{i}][1]")
        arr[i, 2] = _number(row[2], f"{where}.keypoints[{i}][2]") if len(row) >= 3 else 1.0
    if np.any(arr[:, 2] < 0) or np.any(arr[:, 2] > 1.0 + 1e-6):
        bad = int(np.argmax((arr[:, 2] < 0) | (arr[:, 2] > 1.0 + 1e-6)))
        raise InputError(f"{where}.keypoints[{bad}][2]", f"confidence must be in [0, 1], got {arr[bad, 2]}")
    margin = MAX_OUTSIDE_FRACTION * max(width, height)
    visible = arr[:, 2] > 0
    outside = visible & ((arr[:, 0] < -margin) | (arr[:, 0] > width + margin)
                         | (arr[:, 1] < -margin) | (arr[:, 1] > height + margin))
    if np.any(outside):
        bad = int(np.argmax(outside))
        raise InputError(f"{where}.keypoints[{bad}]",
                         f"({arr[bad, 0]:.1f}, {arr[bad, 1]:.1f}) lies far outside the {width}x{height} image")
    if not np.any(visible):
        raise InputError(f"{where}.keypoints", "all keypoints are missing (confidence 0)")
    return to_internal(arr, fmt)


def _object(raw: Any, where: str, width: int, height: int) -> ObjectDetection:
    if not isinstance(raw, dict):
        raise InputError(where, f"expected an object, got {type(raw).__name__}")
    category = raw.get("category", raw.get("class"))
    if not isinstance(category, str) or not category.strip():
        raise InputError(f"{where}.category", "is required (a non-empty string)")
    box = raw.get("bbox")
    if not isinstance(box, (list, tuple)) or len(box) != 4:
        raise InputError(f"{where}.bbox", f"expected [x1, y1, x2, y2], got {box!r}")
    x1, y1, x2, y2 = (_number(v, f"{where}.bbox[{i}]") for i, v in enumerate(box))
    if x2 <= x1 or y2 <= y1:
        raise InputError(f"{where}.bbox", f"has zero or negative area: {list(box)}")
    margin = MAX_OUTSIDE_FRACTION * max(width, height)
    if x2 < 0 or y2 < 0 or x1 > width or y1 > height:
        raise InputError(f"{where}.bbox", f"{list(box)} lies entirely outside the {width}x{height} image")
    if x1 < -margin or y1 < -margin or x2 > width + margin or y2 > height + margin:
        raise InputError(f"{where}.bbox", f"{list(box)} reaches far outside the {width}x{height} image")
    score = _number(raw.get("score", 1.0), f"{where}.score")
    named = {}
    for key in ("source", "label"):
        value = raw.get(key)
        if value is not None and not (isinstance(value, str) and 0 < len(value) <= 64):
            raise InputError(f"{where}.{key}", f"expected a name of 1-64 characters, got {value!r:.80}")
        named[key] = value
    return ObjectDetection(category=category.strip(), bbox=(x1, y1, x2, y2), score=score,
                           detector=named["source"], label=named["label"])


def parse_detections(raw: Any, image_size: tuple[int, int] | None = None) -> Detections:
    """Validate a detections document (the project's format or OpenPose JSON).

    Args:
        raw: the decoded JSON document.
        image_size: (w, h) used when the document has no ``image_size`` (OpenPose files).

    Raises:
        InputError: naming the first invalid field.
    """
    if not isinstance(raw, dict):
        raise InputError("$", f"expected a JSON object, got {type(raw).__name__}")
    if "image_size" in raw:
        width, height = _image_size(raw["image_size"])
    elif image_size is not None:
        width, height = _image_size(list(image_size))
    else:
        raise InputError("image_size", "is required: [width, height] in pixels")
    camera_given = raw.get("camera") is not None
    intr = _camera(raw["camera"], width, height) if camera_given else Intrinsics.default_for_image(width, height)
    tilt = parse_camera_tilt(raw["camera_tilt"]) if raw.get("camera_tilt") is not None else None
    people_raw = raw.get("people")
    if people_raw is None:
        people_raw = []
    if not isinstance(people_raw, list):
        raise InputError("people", f"expected a list, got {type(people_raw).__name__}")
    if len(people_raw) > MAX_PEOPLE:
        raise InputError("people", f"at most {MAX_PEOPLE} people per image, got {len(people_raw)}")
    people = []
    for i, person in enumerate(people_raw):
        where = f"people[{i}]"
        if not isinstance(person, dict):
            raise InputError(where, f"expected an object, got {type(person).__name__}")
        if "pose_keypoints_2d" in person:  # OpenPose JSON
            fmt, kps = "body25", person["pose_keypoints_2d"]
        else:
            fmt = person.get("format")
            if fmt is None:
                raise InputError(f"{where}.format", f"is required; one of {sorted(FORMATS)}")
            if "keypoints" not in person:
                raise InputError(f"{where}.keypoints", "is required")
            kps = person["keypoints"]
        sources, scores = _person_sources(person, where)
        people.append(PersonDetection(parse_keypoints(kps, fmt, where, width, height), fmt, sources, scores))
    objects_raw = raw.get("objects") or []
    if not isinstance(objects_raw, list):
        raise InputError("objects", f"expected a list, got {type(objects_raw).__name__}")
    if len(objects_raw) > MAX_OBJECTS:
        raise InputError("objects", f"at most {MAX_OBJECTS} objects per image, got {len(objects_raw)}")
    objects = tuple(_object(o, f"objects[{i}]", width, height) for i, o in enumerate(objects_raw))
    if not people and not objects:
        raise InputError("people", "no person and no object in the detections: nothing to fit")
    intrinsics_source = _source(raw["camera"], "camera", CAMERA_SOURCES) if camera_given else "default"
    return Detections(intrinsics=intr, people=tuple(people), objects=objects, camera_given=camera_given,
                      camera_tilt=tilt, intrinsics_source=intrinsics_source)


def load_detections(path: str | Path, image_size: tuple[int, int] | None = None) -> Detections:
    """Read and validate a detections JSON file (see :func:`parse_detections`)."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError("detections", f"file not found: {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError("detections", f"{path} is not valid JSON: {exc}") from None
    return parse_detections(raw, image_size=image_size)
