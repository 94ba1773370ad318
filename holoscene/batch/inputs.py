"""Which inputs a batch has: folders and JSON-lines manifests -> :class:`BatchInput` records.

A **folder** gives every image (``.jpg .jpeg .png .webp .bmp .tif .tiff .gif``, any case) and
every detections file (``.json``) directly in it (not in sub-folders, hidden files left out); an
image and a detections file with the same stem are one input, whose id is that stem.

A **manifest** (any other file) has one JSON object per line::

    {"id": "frame_0001", "image": "rgb/0001.jpg", "detections": "det/0001.json",
     "options": {"stage2": false}}

with paths relative to the manifest's folder; ``id`` defaults to the stem of ``detections`` (else
of ``image``); ``options`` are :class:`holoscene.pipeline.ReconstructOptions` keys and override
the command's. Blank lines and lines starting with ``#`` are skipped. A line that cannot be read
(bad JSON, unknown key, no path, a bad id) is not the end of the run: it becomes an input whose
``problem`` is recorded as its failure, with the id ``<manifest stem>-line<N>`` when the line
names none usable.

An id is a folder name under the output folder: 1-200 characters, no ``/`` or ``\\``, not
starting with ``.``. Two inputs with the same id are an error of the whole run
(:class:`~holoscene.batch.errors.BatchError`): their results would overwrite each other.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from holoscene.batch.errors import BatchError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp", ".bmp", ".tif", ".tiff", ".gif")
DETECTIONS_SUFFIX = ".json"
MANIFEST_KEYS = ("id", "image", "detections", "options")
MAX_ID_LENGTH = 200


@dataclass(frozen=True)
class BatchInput:
    """One input of a batch.

    Attributes:
        id: its name (the folder ``DIR/<id>/`` and the ``id`` of its summary line).
        detections: the detections JSON file, or None (the built-in detectors run on the image).
        image: the photo, or None (a blank overlay canvas).
        options: per-input reconstruction options (a manifest's ``options``), over the command's.
        problem: ``(field, message)`` when the input could not even be described (a manifest line
            that cannot be read); it is then recorded as failed without running.
        source: where it came from (``folder/`` or ``manifest:line``), for messages.
    """

    id: str
    detections: Path | None
    image: Path | None
    options: dict = field(default_factory=dict)
    problem: tuple[str, str] | None = None
    source: str = ""


def id_problem(name: object) -> str | None:
    """Why ``name`` cannot be an input id (None when it can)."""
    if not isinstance(name, str):
        return f"expected a string, got {type(name).__name__}"
    if not name or len(name) > MAX_ID_LENGTH:
        return f"expected 1 to {MAX_ID_LENGTH} characters, got {len(name)}"
    if "/" in name or "\\" in name or "\0" in name or name.startswith("."):
        return f"{name!r} is not a folder name (no '/', '\\', or leading '.')"
    return None


def folder_inputs(folder: Path) -> list[BatchInput]:
    """The inputs of one folder, sorted by id (see the module docstring)."""
    images: dict[str, Path] = {}
    detections: dict[str, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.name.startswith(".") or not path.is_file():
            continue
        suffix = path.suffix.lower()
        if suffix == DETECTIONS_SUFFIX:
            detections[path.stem] = path
        elif suffix in IMAGE_SUFFIXES:
            if path.stem in images:
                raise BatchError(f"{folder}: two images with the stem {path.stem!r} "
                                 f"({images[path.stem].name}, {path.name}): use a manifest")
            images[path.stem] = path
    out = []
    for stem in sorted(set(images) | set(detections)):
        problem = id_problem(stem)
        out.append(BatchInput(stem, detections.get(stem), images.get(stem), {},
                              None if problem is None else ("id", problem), f"{folder}/"))
    return out


def _manifest_line(raw: str, base: Path, fallback_id: str, source: str) -> BatchInput:
    """One manifest line as an input; what is wrong with it goes into ``problem``."""
    try:
        doc = json.loads(raw)
    except json.JSONDecodeError as exc:
        return BatchInput(fallback_id, None, None, {}, ("manifest", f"{source}: not valid JSON: {exc}"), source)
    if not isinstance(doc, dict):
        return BatchInput(fallback_id, None, None, {},
                          ("manifest", f"{source}: expected a JSON object, got {type(doc).__name__}"), source)
    unknown = sorted(set(doc) - set(MANIFEST_KEYS))
    paths: dict[str, Path | None] = {}
    for key in ("detections", "image"):
        value = doc.get(key)
        if value is not None and not isinstance(value, str):
            return BatchInput(fallback_id, None, None, {},
                              (key, f"{source}: expected a path string, got {type(value).__name__}"), source)
        paths[key] = None if value is None else base / value
    named = paths["detections"] or paths["image"]
    given_id = doc.get("id", named.stem if named is not None else None)
    ident = given_id if given_id is not None and id_problem(given_id) is None else fallback_id
    options = doc.get("options") or {}
    problem = None
    if unknown:
        problem = (f"manifest.{unknown[0]}", f"{source}: unknown key; known keys: {list(MANIFEST_KEYS)}")
    elif named is None:
        problem = ("detections", f"{source}: give detections, image, or both")
    elif id_problem(given_id) is not None:
        problem = ("id", f"{source}: {id_problem(given_id)}")
    elif not isinstance(options, dict):
        problem = ("options", f"{source}: expected a JSON object, got {type(options).__name__}")
    return BatchInput(ident, paths["detections"], paths["image"], options if problem is None else {}, problem, source)


def manifest_inputs(manifest: Path) -> list[BatchInput]:
    """The inputs of a JSON-lines manifest, in file order (see the module docstring)."""
    try:
        text = manifest.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise BatchError(f"cannot read the manifest {manifest}: {exc}") from None
    base = manifest.parent
    out = []
    for number, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        out.append(_manifest_line(raw, base, f"{manifest.stem}-line{number}", f"{manifest}:{number}"))
    return out


def discover_inputs(sources: list[str | Path]) -> list[BatchInput]:
    """Every input of the given folders and manifests, in the order given.

    Raises:
        BatchError: a source does not exist, there is no input at all, or two inputs share an id.
    """
    found: list[BatchInput] = []
    for source in sources:
        path = Path(source)
        if path.is_dir():
            found += folder_inputs(path)
        elif path.is_file():
            found += manifest_inputs(path)
        else:
            raise BatchError(f"{source}: no such folder or manifest")
    if not found:
        raise BatchError(f"no inputs in {', '.join(str(s) for s in sources)} (images, detections "
                         "JSON, or manifest lines)")
    seen: dict[str, BatchInput] = {}
    for item in found:
        if item.id in seen:
            raise BatchError(f"two inputs with the id {item.id!r} ({seen[item.id].source or 'here'} and "
                             f"{item.source}): their results would overwrite each other; give ids in a manifest")
        seen[item.id] = item
    return found
