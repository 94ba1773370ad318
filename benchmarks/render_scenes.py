"""Photoreal rendered scenes with exact ground truth: rooms, Sweet Home 3D furniture, Anny people.

    python benchmarks/render_scenes.py --first-seed S --count N --out DIR [--samples K] [--size W H]

Per seed this builds a scene in Python (a room with its size, wall and floor materials, a window
and a door; furniture from Debian's ``sweethome3d-furniture`` catalogues scaled to their
catalogue sizes, standing on the floor without overlap; 0-2 posed Anny people with the poses and
interactions of :mod:`holoscene.synth`, a standing or crouching one stood on both soles over its
centre of mass (:func:`holoscene.synth.balance.balance_on_floor`; scenes rendered before
2026-12-25, such as ``tests/data/rendered``, dropped the drawn pose onto the floor by its lowest
vertex and are mostly off balance); a phone- or tripod-like camera), writes it as
``DIR/<id>/scene.json`` with the meshes beside it, renders it with Blender's Cycles on the CPU
(``benchmarks/blender_scene.py``) and writes:

- ``DIR/<id>/image.png``: the photo;
- ``DIR/<id>/gt.json``: ``{"image_size", "camera": {fx, fy, cx, cy, pitch, roll, height},
  "objects": [{category, bbox, center, size, yaw, corners, visible_fraction, ...}],
  "people": [{bbox, keypoints2d: {names, uv}, keypoints3d: {names, xyz}, visible_fraction, ...}]}``
  with ``result.json``'s conventions (radians; camera frame, OpenCV, for ``center``, ``corners``
  and ``keypoints3d``; ``center_world`` in the world frame of :mod:`holoscene.camera`; ``bbox``
  (x1, y1, x2, y2) px of the *visible* part, from the renderer's object-index pass;
  ``visible_fraction`` = visible pixels / pixels of the object's whole silhouette, inside the
  image or not; keypoint names are :data:`holoscene.body.keypoints.NAMES`, COCO-17 then the feet);
- ``DIR/<id>/detections_gt.json``: the true boxes (objects and people at least 10 % visible) and
  keypoints in the project's detections format, with the true intrinsics;
- ``DIR/LICENSES.json``: every furniture model used, with its catalogue, creator and licence.

Deterministic in the seed (the scene description; Cycles is seeded too). Furniture catalogues:
``bash scripts/setup_benchmarks.sh`` installs Blender and ``sweethome3d-furniture``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import re
import resource
import shutil
import subprocess
import sys
import time
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
import trimesh
from PIL import Image, ImageDraw

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from holoscene.body.keypoints import NAMES as KEYPOINT_NAMES
from holoscene.body.keypoints import from_internal
from holoscene.camera import world_from_cam
from holoscene.scene.boxes import box_corners_world
from holoscene.scene.sdf import yaw_matrix

logger = logging.getLogger("render_scenes")

CATALOGUE_DIR = Path(os.environ.get("SH3D_FURNITURE_DIR", "/usr/share/sweethome3d/furniture"))
LIBRARIES = ("BlendSwap-CC-0", "BlendSwap-CC-BY", "KatorLegaz", "Scopia")  # Reallusion: people only
MODEL_CACHE = Path(os.environ.get("HOLOSCENE_SH3D_CACHE", Path.home() / ".cache" / "holoscene" / "sh3d"))
BLENDER_SCRIPT = Path(__file__).resolve().parent / "blender_scene.py"

#: Catalogue names -> the project's categories (whole-name regular expressions, case-insensitive).
#: Children's, bar, deck and wall-hung pieces are left out.
CATEGORY_RULES: tuple[tuple[str, str], ...] = (
    ("night_stand", r"bedside table"),
    ("chair", (r"(oak |osaka |teck |plastic |cafe |folding |winchester )?(arm)?chair( with cushion)?"
               r"|modern armchair|rattan armchair")),
    ("sofa", r"(clear |burlap |rattan |winchester )?sofa( [23] seats)?|couch|futon couch"),
    ("bed", r"bed|iron bed|captain's bed"),
    ("desk", r"desk|wooden desk|desk table"),
    ("table", (r"(oak |round |glass |black |cafe |rattan |wooden |wooden alder |wooden teak |folding )?table"
               r"|coffee table|table with tablecloth")),
    ("cabinet", (r"wardrobe|drawers cabinet|dresser with drawers|chest|cupboard|tv stand|television cabinet"
                 r"|filing cabinet|glass door cabinet")),
    ("bookshelf", r"bookcase|full bookcase|shelves|vertical shelves"),
)
SEATS = ("chair", "sofa", "bed")
TABLES = ("table", "desk")
FURNITURE = ("chair", "sofa", "bed", "table", "desk", "cabinet", "night_stand", "bookshelf")
#: how often each category is drawn beside the people's anchors (rooms hold more chairs and tables)
_WEIGHTS = np.array([3.0, 1.5, 1.0, 2.0, 1.0, 1.0, 0.7, 1.0]) / 11.2
#: the interactions of holoscene.synth.scene plus crouching beside a piece
INTERACTIONS = ("stand", "sit", "hand_on_table", "crouch")
_GLTF_TO_BLENDER = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # (x, y, z) -> (x, -z, y)
_INDEX_PEOPLE = 100  # object-index pass: furniture 1..99, people 100.., room 0


# --------------------------------------------------------------------------------------------
# The furniture catalogues
# --------------------------------------------------------------------------------------------

def parse_properties(text: str) -> dict[str, str]:
    """A Java ``.properties`` document (``key=value``, ``#`` comments, ``\\`` continuations,
    ``\\uXXXX`` escapes) as a dict."""
    out: dict[str, str] = {}
    pending = ""
    for raw in text.splitlines():
        line = raw.lstrip()
        if not pending and (not line or line[0] in "#!"):
            continue
        if line.endswith("\\") and not line.endswith("\\\\"):
            pending += line[:-1]
            continue
        line, pending = pending + line, ""
        match = re.match(r"((?:[^=:\s\\]|\\.)+)\s*[=:\s]\s*(.*)", line)
        if match:
            key, value = match.groups()
            if "\\" in value:
                value = value.encode("latin-1", "backslashreplace").decode("unicode_escape")
            out[key] = value
    return out


@dataclass(frozen=True)
class CatalogueModel:
    """One furniture model of a catalogue: sizes in metres (width x, height y, depth z)."""

    library: str
    index: int
    id: str
    name: str
    category: str
    model_path: str  # inside the .sh3f archive, no leading slash
    size: tuple[float, float, float]
    rotation: tuple[float, ...] | None  # 3 x 3 row-major modelRotation, or None
    creator: str
    licence: str

    @property
    def key(self) -> str:
        return f"{self.library}#{self.index}"


def project_category(name: str) -> str | None:
    """The project's category of a catalogue model's name, or None."""
    for category, pattern in CATEGORY_RULES:
        if re.fullmatch(pattern, name.strip(), flags=re.IGNORECASE):
            return category
    return None


@lru_cache(maxsize=1)
def load_catalogue() -> tuple[CatalogueModel, ...]:
    """Every usable furniture model of the installed catalogues (floor-standing, movable, not a
    door or window), in catalogue order."""
    models = []
    for lib in LIBRARIES:
        path = CATALOGUE_DIR / f"{lib}.sh3f"
        if not path.exists():
            raise FileNotFoundError(f"{path} is missing: run `bash scripts/setup_benchmarks.sh`")
        with zipfile.ZipFile(path) as zf:
            props = parse_properties(zf.read("PluginFurnitureCatalog.properties").decode("latin-1"))
        licence = props.get("license", "").strip()
        ids = sorted(int(k.split("#")[1]) for k in props if k.startswith("id#"))
        for i in ids:
            def get(key: str, default: str = "", i: int = i, props: dict = props) -> str:
                return props.get(f"{key}#{i}", default)

            category = project_category(get("name"))
            if (category is None or get("doorOrWindow") == "true" or get("movable") == "false"
                    or float(get("elevation", "0") or 0) > 0):
                continue
            rot = get("modelRotation")
            models.append(CatalogueModel(
                lib, i, get("id"), get("name"), category, get("model").lstrip("/"),
                (float(get("width")) / 100, float(get("height")) / 100, float(get("depth")) / 100),
                tuple(float(v) for v in rot.split()) if rot else None, get("creator"), licence))
    return tuple(models)


def extract_model(model: CatalogueModel) -> Path:
    """The model's folder (OBJ, MTL, textures) extracted into the cache; returns the OBJ path."""
    folder = str(Path(model.model_path).parent)
    target = MODEL_CACHE / model.library / model.model_path
    if not target.exists():
        with zipfile.ZipFile(CATALOGUE_DIR / f"{model.library}.sh3f") as zf:
            for name in zf.namelist():
                if name.startswith(folder + "/") and not name.endswith("/"):
                    zf.extract(name, MODEL_CACHE / model.library)
    return target


def blender_obj(model: CatalogueModel) -> Path:
    """The OBJ that Blender imports: the extracted one, or, when it has faces of fewer than
    three vertices (KatorLegaz's cafe-chair has 32), a copy beside it without them. Blender's
    importer skips such faces but the mesh it leaves crashes Cycles (a segfault in its object
    sync, seed 16); ``mesh.validate()`` does not repair it. The vertices stay as they are, so
    the model's bounds and the ground truth do not change (trimesh drops those faces too)."""
    path = extract_model(model)
    lines = path.read_text(errors="replace").splitlines(keepends=True)
    kept = [line for line in lines if not (line.startswith("f ") and len(line.split()) < 4)]
    if len(kept) == len(lines):
        return path
    clean = path.with_name(path.stem + ".blender.obj")
    if not clean.exists():
        tmp = clean.with_name(f"{clean.name}.{os.getpid()}")
        tmp.write_text("".join(kept))
        tmp.replace(clean)  # atomic: two renderers may clean the same model
    return clean


@lru_cache(maxsize=64)
def model_mesh(model: CatalogueModel) -> tuple[trimesh.Trimesh, np.ndarray]:
    """The model's mesh in its normalised frame (modelRotation applied: y up, front +z) and the
    4 x 4 map from the OBJ's coordinates to the unit cube [-0.5, 0.5]^3."""
    loaded = trimesh.load(extract_model(model), force="mesh", skip_materials=True, process=False)
    rot = np.eye(3) if model.rotation is None else np.array(model.rotation).reshape(3, 3)
    verts = np.asarray(loaded.vertices) @ rot.T
    lo, hi = verts.min(0), verts.max(0)
    scale = 1.0 / np.maximum(hi - lo, 1e-6)
    to_unit = np.eye(4)
    to_unit[:3, :3] = np.diag(scale) @ rot
    to_unit[:3, 3] = -(lo + hi) / 2 * scale
    unit = trimesh.Trimesh((verts - (lo + hi) / 2) * scale, np.asarray(loaded.faces), process=False)
    return unit, to_unit


# --------------------------------------------------------------------------------------------
# Scene composition (world frame of holoscene.camera: +y up, camera at the origin)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RenderConfig:
    """Ranges of the rendered scenes (metres, radians, pixels)."""

    image_size: tuple[int, int] = (640, 480)
    hfov_range: tuple[float, float] = (math.radians(50), math.radians(80))  #: horizontal field of view
    height_range: tuple[float, float] = (0.8, 1.9)
    pitch_range: tuple[float, float] = (math.radians(-5), math.radians(30))
    roll_range: tuple[float, float] = (math.radians(-5), math.radians(5))
    room_width: tuple[float, float] = (3.6, 6.5)
    room_depth: tuple[float, float] = (4.2, 7.5)
    room_height: tuple[float, float] = (2.4, 3.0)
    room_yaw: float = math.radians(35)  #: the room turned about up by up to this
    objects_range: tuple[int, int] = (2, 5)
    people_weights: tuple[float, float, float] = (0.15, 0.6, 0.25)  #: P(0, 1, 2 people)
    attempts: int = 60


@dataclass
class Placed:
    """One furniture piece placed in the world."""

    model: CatalogueModel
    centre: np.ndarray  # (3,) world
    size: np.ndarray  # (3,)
    yaw: float

    def local_to_world(self) -> np.ndarray:
        """4 x 4: unit-cube coordinates -> world."""
        m = np.eye(4)
        m[:3, :3] = yaw_matrix(torch.tensor(self.yaw, dtype=torch.float64)).numpy() @ np.diag(self.size)
        m[:3, 3] = self.centre
        return m

    def mesh_world(self) -> trimesh.Trimesh:
        unit, _ = model_mesh(self.model)
        return trimesh.Trimesh(trimesh.transform_points(unit.vertices, self.local_to_world()), unit.faces,
                               process=False)

    def footprint(self) -> np.ndarray:
        """(4, 2) floor rectangle (x, z)."""
        rot = yaw_matrix(torch.tensor(self.yaw, dtype=torch.float64)).numpy()
        half = self.size / 2
        local = np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]]) * half
        return (local @ rot.T + self.centre)[:, [0, 2]]


def _rect_overlap(a: np.ndarray, b: np.ndarray, gap: float = 0.0) -> bool:
    """Do two convex (4, 2) polygons come closer than ``gap`` (separating axis test)?"""
    for poly in (a, b):
        for i in range(len(poly)):
            edge = poly[(i + 1) % len(poly)] - poly[i]
            n = np.array([-edge[1], edge[0]]) / (np.linalg.norm(edge) + 1e-12)
            pa, pb = a @ n, b @ n
            if pa.max() + gap < pb.min() or pb.max() + gap < pa.min():
                return False
    return True


@dataclass(frozen=True)
class Room:
    """A box room: the camera at world (0, ., 0); ``yaw`` turns room axes to world axes."""

    yaw: float
    centre_xz: np.ndarray  # (2,) world
    width: float  # along the room's x
    depth: float  # along the room's z
    height: float
    floor_y: float

    def to_room(self, xz: np.ndarray) -> np.ndarray:
        """(..., 2) world (x, z) -> room (x, z) coordinates."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        d = np.asarray(xz) - self.centre_xz
        return np.stack([c * d[..., 0] - s * d[..., 1], s * d[..., 0] + c * d[..., 1]], -1)

    def contains(self, xz: np.ndarray, margin: float = 0.03) -> bool:
        r = self.to_room(xz)
        return bool(np.all(np.abs(r[..., 0]) <= self.width / 2 - margin)
                    and np.all(np.abs(r[..., 1]) <= self.depth / 2 - margin))


def sample_camera(rng: np.random.Generator, cfg: RenderConfig) -> dict:
    w, h = cfg.image_size
    hfov = rng.uniform(*cfg.hfov_range)
    f = w / 2 / math.tan(hfov / 2)
    return {"fx": f, "fy": f, "cx": w / 2, "cy": h / 2, "pitch": float(rng.uniform(*cfg.pitch_range)),
            "roll": float(rng.uniform(*cfg.roll_range)), "height": float(rng.uniform(*cfg.height_range)),
            "hfov": hfov}


def sample_room(rng: np.random.Generator, cfg: RenderConfig, camera_height: float) -> Room:
    """A room around the camera: its back wall ahead, the camera 0.3-1.0 m from the front wall."""
    width, depth = rng.uniform(*cfg.room_width), rng.uniform(*cfg.room_depth)
    height = max(rng.uniform(*cfg.room_height), camera_height + 0.4)
    yaw = rng.uniform(-cfg.room_yaw, cfg.room_yaw)
    cam_room = np.array([rng.uniform(-0.3, 0.3) * width, depth / 2 - rng.uniform(0.3, 1.0)])
    c, s = math.cos(yaw), math.sin(yaw)
    # room -> world is the inverse rotation of to_room: world = R^T room + centre
    offset = np.array([c * cam_room[0] + s * cam_room[1], -s * cam_room[0] + c * cam_room[1]])
    return Room(yaw, -offset, width, depth, height, -camera_height)


def _models_of(category: str) -> list[CatalogueModel]:
    return [m for m in load_catalogue() if m.category == category]


def _facing_yaw(room: Room, xz: np.ndarray, rng: np.random.Generator) -> float:
    """A yaw aligned with the room's walls: the back to the nearest wall when near one, else
    the front toward the camera side (room axes, +-0.25 rad)."""
    r = room.to_room(xz)
    gaps = {"back": r[1] + room.depth / 2, "left": r[0] + room.width / 2, "right": room.width / 2 - r[0]}
    wall = min(gaps, key=gaps.get)
    # yaw in room axes such that the front (+z local) points away from the wall
    base = {"back": 0.0, "left": math.pi / 2, "right": -math.pi / 2}[wall] if gaps[wall] < 1.0 else 0.0
    jitter = 0.0 if gaps[wall] < 1.0 else rng.uniform(-0.6, 0.6)
    # a local frame turned by room.yaw is the room's own frame (yaw_matrix(room.yaw) maps x, z to its axes)
    return float(base + jitter + room.yaw)


def _push_inside(room: Room, piece: Placed) -> Placed | None:
    """Move a piece along the room axes so that its footprint is inside, flush to a wall it
    crossed (None when it does not fit)."""
    c, s = math.cos(room.yaw), math.sin(room.yaw)
    for _ in range(3):
        r = room.to_room(piece.footprint())
        over = np.array([max(0, r[:, 0].max() - room.width / 2 + 0.03) - max(0, -room.width / 2 + 0.03 - r[:, 0].min()),
                         max(0, r[:, 1].max() - room.depth / 2 + 0.03) - max(0, -room.depth / 2 + 0.03 - r[:, 1].min())])
        if not np.any(over):
            return piece
        shift_world = np.array([c * over[0] + s * over[1], -s * over[0] + c * over[1]])
        piece = Placed(piece.model, piece.centre - np.array([shift_world[0], 0.0, shift_world[1]]), piece.size,
                       piece.yaw)
    return piece if room.contains(piece.footprint()) else None


def place_furniture(rng: np.random.Generator, categories: list[str], room: Room, camera: dict,
                    cfg: RenderConfig, required: int, placed: list[Placed] | None = None,
                    people: list[Person] = ()) -> list[Placed] | None:
    """Pieces standing on the floor, apart from each other, the camera and ``people`` (and not
    hiding them), added to ``placed``; the first ``required`` (the people's anchors) with their
    centre in view."""
    placed = [] if placed is None else placed
    half_fov = camera["hfov"] / 2
    for k, category in enumerate(categories):
        options = _models_of(category)
        for _ in range(cfg.attempts):
            model = options[int(rng.integers(len(options)))]
            size = np.array(model.size)
            dist = rng.uniform(1.4, 6.0)
            azimuth = rng.uniform(-1.1, 1.1) * half_fov if k >= required else rng.uniform(-0.6, 0.6) * half_fov
            xz = np.array([dist * math.sin(azimuth), -dist * math.cos(azimuth)])
            if not room.contains(xz, 0.2):
                continue
            piece = Placed(model, np.array([xz[0], room.floor_y + size[1] / 2, xz[1]]), size,
                           _facing_yaw(room, xz, rng))
            piece = _push_inside(room, piece)
            if piece is None or np.min(np.linalg.norm(piece.footprint(), axis=1)) < 0.9:
                continue
            if any(_rect_overlap(piece.footprint(), p.footprint(), 0.15) for p in placed):
                continue
            if k < required and not _in_view(piece.centre, camera):
                continue
            if any(_inside_box(p.vertices_world, piece, 0.05).any() or _hides(piece, p, camera) for p in people):
                continue
            placed.append(piece)
            break
        else:
            if k < required:
                return None
    return placed


def _hides(piece: Placed, person: Person, camera: dict) -> bool:
    """Is the piece nearer than the person and over a third of the person's image box?"""
    corners = box_corners_world(torch.tensor(piece.centre[None]), torch.tensor(piece.size[None]),
                                torch.tensor([piece.yaw], dtype=torch.float64))[0].numpy()
    pc, bc = _to_cam(corners, camera), _to_cam(person.vertices_world, camera)
    if pc[:, 2].min() < 0.1 or np.linalg.norm(piece.centre) > np.linalg.norm(person.vertices_world.mean(0)):
        return False
    a, b = _project(pc, camera), _project(bc, camera)
    ix = max(0.0, min(a[:, 0].max(), b[:, 0].max()) - max(a[:, 0].min(), b[:, 0].min()))
    iy = max(0.0, min(a[:, 1].max(), b[:, 1].max()) - max(a[:, 1].min(), b[:, 1].min()))
    return ix * iy > np.ptp(b[:, 0]) * np.ptp(b[:, 1]) / 3


def _to_cam(points_world: np.ndarray, camera: dict) -> np.ndarray:
    return np.asarray(points_world) @ world_from_cam(camera["pitch"], camera["roll"]).numpy()


def _project(points_cam: np.ndarray, camera: dict) -> np.ndarray:
    z = np.maximum(points_cam[..., 2], 1e-6)
    return np.stack([camera["fx"] * points_cam[..., 0] / z + camera["cx"],
                     camera["fy"] * points_cam[..., 1] / z + camera["cy"]], -1)


def _in_view(point_world: np.ndarray, camera: dict, margin: float = 0.05) -> bool:
    cam = _to_cam(point_world[None], camera)[0]
    if cam[2] < 0.5:
        return False
    u, v = _project(cam, camera)
    w, h = 2 * camera["cx"], 2 * camera["cy"]
    return margin * w <= u <= (1 - margin) * w and margin * h <= v <= (1 - margin) * h


# --------------------------------------------------------------------------------------------
# People
# --------------------------------------------------------------------------------------------

@dataclass
class Person:
    interaction: str
    anchor: int  # index of the furniture piece it interacts with
    params: object  # BodyParams
    vertices_world: np.ndarray  # (V, 3)
    keypoints_world: np.ndarray  # (23, 3)
    clothes: dict


def _seat_height(piece: Placed, xz: np.ndarray) -> float | None:
    mesh = piece.mesh_world()
    top = float(mesh.bounds[1][1]) + 0.5
    hits, _, _ = mesh.ray.intersects_location([[xz[0], top, xz[1]]], [[0.0, -1.0, 0.0]])
    if not len(hits):
        return None
    heights = hits[:, 1][hits[:, 1] < piece.centre[1] + 0.5 * piece.size[1] - 0.02]  # below a back's top
    return float(heights.max()) if len(heights) else float(hits[:, 1].max())


def _sit(poser, piece: Placed, floor_y: float, rng: np.random.Generator):
    """Seat a body on the piece's seat surface (ray cast on its mesh), facing its front, the
    knees bent until the soles reach the floor (or the toes pointing down on a high seat)."""
    from holoscene.synth.scene import seat_on_surface

    rot = yaw_matrix(torch.tensor(piece.yaw, dtype=torch.float64)).numpy()
    depth_frac = 0.15 if piece.model.category == "chair" else 0.3
    # at most 25 cm in from the front edge: on a 2.2 m bed 0.3 of the depth put the knees 20 cm
    # behind the edge and the shins and feet 29-65 cm deep inside the bed (tuning seeds 1, 9,
    # 10, 21, by the check on the true meshes); a seat where the check finds the sitter inside
    # or off balance is refused (the scene draws again)
    depth = max(depth_frac * piece.size[2], 0.5 * piece.size[2] - 0.25)
    seat_xz = (piece.centre + rot @ np.array([rng.uniform(-0.15, 0.15) * piece.size[0] * (piece.model.category != "chair"),
                                              0.0, depth]))[[0, 2]]
    seat_y = _seat_height(piece, seat_xz)
    if seat_y is None or not 0.25 < seat_y - floor_y < 0.85:
        return None
    pose, shift, verts = seat_on_surface(poser, seat_xz, seat_y, piece.yaw, floor_y)
    low = verts[:, 1].min()
    if low < floor_y:
        shift[1] += floor_y - low
        verts = verts + [0.0, floor_y - low, 0.0]
    depth, balanced = _seat_check(verts, poser.model.faces.numpy(), piece, floor_y)
    if depth > 0.015 or not balanced:  # the check's penetration limit is 20 mm
        return None
    return pose, piece.yaw, shift


def catalogue_check_config(simulate: bool = True):
    """The physics check's defaults, but every catalogue mesh decomposed as a shell of 128
    patches (``object_decomposition="shell_hulls"``): coacd took minutes for one 12 000-face
    chair and over two for a 25 000-face sofa even at coarse settings, and most catalogue meshes
    are open, which the check decomposes as shells anyway."""
    import physics_check

    return physics_check.CheckConfig(object_decomposition="shell_hulls", shell_parts=128, simulate=simulate,
                                     intersection_volumes=simulate)


def check_mesh(piece: Placed, name: str):
    """The piece's true mesh for the physics check: the catalogue model's unit mesh under the
    piece's box (its decomposition cached by the model)."""
    import physics_check

    unit, _ = model_mesh(piece.model)
    return physics_check.SceneMesh(name, "object", np.asarray(unit.vertices), np.asarray(unit.faces),
                                   piece.local_to_world(), template=piece.model.key)


def _seat_check(verts: np.ndarray, faces: np.ndarray, piece: Placed, floor_y: float) -> tuple[float, bool]:
    """A sitter on its seat by the physics check (the piece's true mesh as shells, the floor, no
    simulation): how deep (m) the body lies inside the piece (a sitter's legs inside a bed) and
    whether its centre of mass is over its support (a sitter on a bed's edge with its legs
    hanging fell 58 mm outside)."""
    from scene_fit import body_check_mesh

    import physics_check

    scene = physics_check.Scene((check_mesh(piece, "object:seat"), body_check_mesh("body", verts, faces)), floor_y)
    report = physics_check.check_scene(scene, catalogue_check_config(simulate=False))
    depth = max((1e-3 * p.max_depth_mm for p in report.pairs if {p.a, p.b} == {"body", "object:seat"}), default=0.0)
    return depth, report.support[0].com_inside_support_polygon


def _beside(poser, piece: Placed, floor_y: float, rng: np.random.Generator, pose_class: str):
    """Stand or crouch beside the piece (its left or right side), turned toward the camera side."""
    from holoscene.synth.body import sample_pose

    kind = "crouching" if pose_class == "crouch" else str(rng.choice(["standing", "reaching"]))
    pose = sample_pose(poser.model, kind, rng)
    yaw = float(piece.yaw + rng.uniform(-0.8, 0.8))
    side = float(rng.choice([-1.0, 1.0]))
    rot = yaw_matrix(torch.tensor(piece.yaw, dtype=torch.float64)).numpy()
    verts = poser.world(pose, yaw)
    soles = verts[poser.regions["soles"]]
    target = piece.centre + rot @ np.array([side * (0.5 * piece.size[0] + rng.uniform(0.35, 0.6)), 0.0,
                                            rng.uniform(0.0, 0.4) * piece.size[2]])
    ref = soles.mean(axis=0)
    shift = np.array([target[0] - ref[0], floor_y - verts[:, 1].min(), target[2] - ref[2]])
    return pose, yaw, shift


def place_person(model, rng: np.random.Generator, interaction: str, anchor: int, pieces: list[Placed],
                 others: list[Person], room: Room, camera: dict) -> Person | None:
    """One person interacting with ``pieces[anchor]``, inside the room, clear of the other
    pieces and people; None when that fails."""
    from holoscene.synth.balance import balance_on_floor
    from holoscene.synth.body import sample_shape
    from holoscene.synth.scene import _place_standing, _Poser

    shape = torch.tensor(sample_shape(model, rng), dtype=torch.float32)
    poser = _Poser(model, shape, camera["pitch"], camera["roll"])
    piece = pieces[anchor]
    if interaction == "sit":
        placed = _sit(poser, piece, room.floor_y, rng)
    elif interaction == "hand_on_table":
        placed = _place_standing(poser, piece, room.floor_y, rng, True)
    else:
        placed = _beside(poser, piece, room.floor_y, rng, interaction)
    if placed is None:
        return None
    pose, yaw, shift = placed
    params = poser.params(pose, yaw, shift)
    if interaction in ("stand", "crouch"):  # a drawn pose dropped onto the floor by its lowest vertex
        params = balance_on_floor(model, params, poser.rwc, room.floor_y)
        if params is None:
            return None
    with torch.no_grad():
        out = model(params)
    verts = out.vertices[0].double().numpy() @ poser.rwc.T
    kps = out.keypoints[0].double().numpy() @ poser.rwc.T
    lo, hi = verts[:, [0, 2]].min(0), verts[:, [0, 2]].max(0)
    body_rect = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    if not room.contains(body_rect, 0.02) or np.min(np.linalg.norm(body_rect, axis=1)) < 0.8:
        return None
    for k, p in enumerate(pieces):
        if k == anchor and interaction == "sit":
            continue
        # no body vertex inside a piece's box (grown by 3 cm; the anchor's shrunk by 1 cm, as the
        # hand rests on its top)
        if _inside_box(verts, p, -0.01 if k == anchor else 0.03).any():
            return None
    for o in others:
        olo, ohi = o.vertices_world[:, [0, 2]].min(0), o.vertices_world[:, [0, 2]].max(0)
        if np.all(lo < ohi + 0.1) and np.all(olo < hi + 0.1):
            return None
    cam = _to_cam(kps, camera)
    uv = _project(cam, camera)
    w, h = 2 * camera["cx"], 2 * camera["cy"]
    inside = (cam[:, 2] > 0.5) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    if np.any(cam[:, 2] < 0.5) or inside[:17].sum() < 8:
        return None
    return Person(interaction, anchor, params, verts, kps, sample_clothes(rng))


def _inside_box(points_world: np.ndarray, piece: Placed, margin: float) -> np.ndarray:
    """(P,) bool: which points lie inside the piece's box grown by ``margin`` (metres)."""
    rot = yaw_matrix(torch.tensor(piece.yaw, dtype=torch.float64)).numpy()
    local = (points_world - piece.centre) @ rot
    return np.all(np.abs(local) < piece.size / 2 + margin, axis=1)


SKIN_TONES = ((0.92, 0.75, 0.62), (0.85, 0.64, 0.5), (0.71, 0.5, 0.36), (0.55, 0.36, 0.24), (0.36, 0.23, 0.15))
HAIR = ((0.05, 0.04, 0.03), (0.25, 0.15, 0.08), (0.55, 0.4, 0.22), (0.6, 0.58, 0.55))


def sample_clothes(rng: np.random.Generator) -> dict:
    """Linear RGB colours of skin, hair, shirt, trousers and shoes; short or long sleeves."""
    hsv = lambda h, s, v: tuple(float(x) for x in _hsv_to_rgb(h, s, v))
    return {"skin": SKIN_TONES[int(rng.integers(len(SKIN_TONES)))], "hair": HAIR[int(rng.integers(len(HAIR)))],
            "shirt": hsv(rng.uniform(), rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.9)),
            "trousers": hsv(rng.uniform(0.55, 0.7), rng.uniform(0.1, 0.6), rng.uniform(0.05, 0.45)),
            "shoes": hsv(rng.uniform(), rng.uniform(0, 0.4), rng.uniform(0.02, 0.3)),
            "short_sleeves": bool(rng.random() < 0.4)}


def _hsv_to_rgb(h: float, s: float, v: float) -> np.ndarray:
    import colorsys

    return np.array(colorsys.hsv_to_rgb(h, s, v)) ** 2.2


# --------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------

@dataclass
class Scene:
    seed: int
    camera: dict
    room: Room
    pieces: list[Placed]
    people: list[Person]
    look: dict  # materials and lights (seeded)


def compose(seed: int, model, cfg: RenderConfig = RenderConfig()) -> Scene:
    """The scene of ``seed`` (deterministic)."""
    rng = np.random.default_rng(seed)
    n_people = int(rng.choice(3, p=np.array(cfg.people_weights) / sum(cfg.people_weights)))
    first = INTERACTIONS[seed % len(INTERACTIONS)]
    for _ in range(cfg.attempts):
        camera = sample_camera(rng, cfg)
        room = sample_room(rng, cfg, camera["height"])
        interactions = [first if i == 0 else str(rng.choice(INTERACTIONS)) for i in range(n_people)]
        anchors = [str(rng.choice({"sit": SEATS, "hand_on_table": TABLES}.get(a, FURNITURE))) for a in interactions]
        n = max(int(rng.integers(cfg.objects_range[0], cfg.objects_range[1] + 1)), len(anchors))
        categories = anchors + [str(rng.choice(FURNITURE, p=_WEIGHTS)) for _ in range(n - len(anchors))]
        pieces = place_furniture(rng, categories[:len(anchors)], room, camera, cfg, len(anchors))
        if pieces is None:
            continue
        people: list[Person] = []
        for k, interaction in enumerate(interactions):
            person = place_person(model, rng, interaction, k, pieces, people, room, camera)
            if person is None:
                break
            people.append(person)
        if len(people) < n_people:
            continue
        pieces = place_furniture(rng, categories[len(anchors):], room, camera, cfg, 0, pieces, people)
        if not pieces and not people:
            continue
        return Scene(seed, camera, room, pieces, people, sample_look(rng, room))
    raise RuntimeError(f"no valid scene in {cfg.attempts} attempts (seed {seed})")


def sample_look(rng: np.random.Generator, room: Room) -> dict:
    """Materials, window, door and lights."""
    walls = ("back", "left", "right")
    window_wall = str(rng.choice(walls))
    door_wall = str(rng.choice([w for w in walls if w != window_wall] + ["front"]))
    paint = _hsv_to_rgb(rng.uniform(0.05, 0.6), rng.uniform(0.02, 0.25), rng.uniform(0.7, 0.95))
    wood = _hsv_to_rgb(rng.uniform(0.05, 0.1), rng.uniform(0.4, 0.7), rng.uniform(0.35, 0.75))
    return {
        "floor": str(rng.choice(["wood", "tiles", "carpet"])),
        "floor_colour": [float(x) for x in (wood if rng.random() < 0.6 else
                                            _hsv_to_rgb(rng.uniform(), rng.uniform(0, 0.3), rng.uniform(0.3, 0.8)))],
        "tile_size": float(rng.uniform(0.3, 0.6)),
        "wall": str(rng.choice(["plaster", "paint"])),
        "wall_colour": [float(x) for x in paint],
        "trim_colour": [float(x) for x in (_hsv_to_rgb(0.1, 0.05, 0.95) if rng.random() < 0.7 else wood)],
        "door_colour": [float(x) for x in (wood if rng.random() < 0.5 else _hsv_to_rgb(0.1, 0.03, 0.9))],
        "window_wall": window_wall, "door_wall": door_wall,
        "window": {"offset": float(rng.uniform(-0.25, 0.25)), "width": float(rng.uniform(0.9, 1.8)),
                   "sill": float(rng.uniform(0.7, 1.0)), "height": float(min(rng.uniform(1.1, 1.5), room.height - 1.2))},
        "door": {"offset": float(rng.uniform(-0.35, 0.35)), "width": float(rng.uniform(0.8, 0.95)),
                 "height": float(min(2.05, room.height - 0.15))},
        "ceiling_lights": int(rng.integers(1, 3)),
        "lamp_power": float(rng.uniform(80, 220)),
        "lamp_colour": [float(x) for x in _hsv_to_rgb(rng.uniform(0.07, 0.12), rng.uniform(0.1, 0.35), 1.0)],
        "sun": {"strength": float(rng.uniform(1.5, 5.0)), "elevation": float(rng.uniform(0.3, 0.9)),
                "azimuth": float(rng.uniform(-0.6, 0.6))},
        "sky_strength": float(rng.uniform(0.4, 1.2)),
    }


def _room_boxes(scene: Scene) -> list[dict]:
    """Floor, ceiling, walls (the window's wall around its hole), skirting, window and door
    frames, as boxes in the world frame: ``{"name", "centre", "size", "yaw", "material"}``."""
    room, look = scene.room, scene.look
    t, fy, H = 0.12, room.floor_y, room.height
    hw, hd = room.width / 2, room.depth / 2
    boxes: list[dict] = []

    def add(name: str, cx: float, cy: float, cz: float, sx: float, sy: float, sz: float, material: str) -> None:
        boxes.append({"name": name, "room_centre": [cx, cy, cz], "size": [sx, sy, sz], "material": material})

    add("floor", 0, fy - 0.05, 0, room.width + 2 * t, 0.1, room.depth + 2 * t, "floor")
    add("ceiling", 0, fy + H + 0.05, 0, room.width + 2 * t, 0.1, room.depth + 2 * t, "ceiling")
    # walls: (name, centre along the wall's normal, length axis) in room coordinates
    walls = {"back": ("z", -hd - t / 2, room.width), "front": ("z", hd + t / 2, room.width),
             "left": ("x", -hw - t / 2, room.depth), "right": ("x", hw + t / 2, room.depth)}
    for name, (axis, pos, length) in walls.items():
        holes = []
        if look["window_wall"] == name:
            win = look["window"]
            holes.append(("window", win["offset"] * length, win["width"], fy + win["sill"], win["height"]))
        if look["door_wall"] == name:
            door = look["door"]
            holes.append(("door", door["offset"] * length, door["width"], fy, door["height"]))
        _wall_with_holes(add, name, axis, pos, length, t, fy, H, [h for h in holes if h[0] == "window"])
        inner = pos + (t / 2 if pos < 0 else -t / 2)
        sign = 1.0 if pos < 0 else -1.0  # toward the room
        # skirting along the wall, broken at a door
        spans = [(-length / 2, length / 2)]
        for kind, off, width, bottom, height in holes:
            if kind == "door":
                spans = [(spans[0][0], off - width / 2 - 0.07), (off + width / 2 + 0.07, spans[0][1])]
        for i, (a, b) in enumerate(spans):
            _along(add, f"skirting_{name}_{i}", axis, inner + sign * 0.008, (a + b) / 2, b - a, fy + 0.04, 0.08, 0.016,
                   "trim")
        for kind, off, width, bottom, height in holes:
            _frame(add, f"{kind}_{name}", axis, inner, sign, off, width, bottom, height, kind == "door", look)
    return boxes


def _along(add, name, axis, normal_pos, along_pos, length, cy, sy, thickness, material) -> None:
    if axis == "z":
        add(name, along_pos, cy, normal_pos, length, sy, thickness, material)
    else:
        add(name, normal_pos, cy, along_pos, thickness, sy, length, material)


def _wall_with_holes(add, name, axis, pos, length, t, fy, H, windows) -> None:
    """A wall slab, cut around one window into four pieces."""
    full = length + 2 * t
    if not windows:
        _along(add, f"wall_{name}", axis, pos, 0.0, full, fy + H / 2, H, t, "wall")
        return
    _, off, width, bottom, height = windows[0]
    left, right, top = off - width / 2, off + width / 2, bottom + height
    _along(add, f"wall_{name}_a", axis, pos, (-full / 2 + left) / 2, left + full / 2, fy + H / 2, H, t, "wall")
    _along(add, f"wall_{name}_b", axis, pos, (right + full / 2) / 2, full / 2 - right, fy + H / 2, H, t, "wall")
    _along(add, f"wall_{name}_c", axis, pos, off, width, (fy + bottom) / 2, bottom - fy, t, "wall")
    _along(add, f"wall_{name}_d", axis, pos, off, width, (top + fy + H) / 2, fy + H - top, t, "wall")


def _frame(add, name, axis, inner, sign, off, width, bottom, height, door: bool, look: dict) -> None:
    """A window's or door's frame (casing 7 cm wide standing 2 cm off the wall), a window's
    mullions and sill, a door's leaf and handle."""
    c, d = 0.07, 0.02
    pos = inner + sign * d / 2
    top = bottom + height
    _along(add, f"{name}_jamb_l", axis, pos, off - width / 2 - c / 2, c, bottom + height / 2 + c / 2, height + c, d, "trim")
    _along(add, f"{name}_jamb_r", axis, pos, off + width / 2 + c / 2, c, bottom + height / 2 + c / 2, height + c, d, "trim")
    _along(add, f"{name}_head", axis, pos, off, width, top + c / 2, c, d, "trim")
    if door:
        _along(add, f"{name}_leaf", axis, inner - sign * 0.01, off, width, bottom + height / 2, height, 0.04, "door")
        _along(add, f"{name}_handle", axis, inner + sign * 0.03, off + sign * 0.0 + width / 2 - 0.08, 0.12,
               bottom + 1.0, 0.025, 0.05, "metal")
    else:
        _along(add, f"{name}_sill", axis, inner + sign * 0.04, off, width + 2 * c, bottom - 0.02, 0.04, 0.1, "trim")
        _along(add, f"{name}_bottom", axis, inner - sign * 0.06, off, width, bottom + 0.025, 0.05, 0.06, "trim")
        _along(add, f"{name}_top", axis, inner - sign * 0.06, off, width, top - 0.025, 0.05, 0.06, "trim")
        _along(add, f"{name}_mullion", axis, inner - sign * 0.06, off, 0.05, bottom + height / 2, height, 0.06, "trim")
        _along(add, f"{name}_transom", axis, inner - sign * 0.06, off, width, bottom + 0.62 * height, 0.04, 0.06, "trim")


def _room_to_world(room: Room, p: np.ndarray) -> np.ndarray:
    """(..., 3) room coordinates (x, y, z; y absolute) -> world."""
    c, s = math.cos(room.yaw), math.sin(room.yaw)
    x, z = p[..., 0], p[..., 2]
    return np.stack([c * x + s * z + room.centre_xz[0], p[..., 1], -s * x + c * z + room.centre_xz[1]], -1)


def _blender(points_world: np.ndarray) -> np.ndarray:
    return np.asarray(points_world) @ _GLTF_TO_BLENDER.T


def _to_blender_4x4() -> np.ndarray:
    g = np.eye(4)
    g[:3, :3] = _GLTF_TO_BLENDER
    return g


def _matrix_blender(m_world: np.ndarray) -> np.ndarray:
    """A 4 x 4 world-frame transform as the same transform in Blender's frame."""
    g = np.eye(4)
    g[:3, :3] = _GLTF_TO_BLENDER
    return g @ m_world @ np.linalg.inv(g)


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray, face_material: list[str]) -> None:
    """A triangle mesh as OBJ with one ``usemtl`` group per material (no MTL file)."""
    order = np.argsort(np.array(face_material), kind="stable")
    lines = [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in vertices]
    current = None
    for i in order:
        if face_material[i] != current:
            current = face_material[i]
            lines.append(f"usemtl {current}")
        a, b, c = faces[i] + 1
        lines.append(f"f {a} {b} {c}")
    path.write_text("\n".join(lines) + "\n")


@lru_cache(maxsize=1)
def _clothing_labels(num_vertices: int) -> tuple[np.ndarray, tuple[str, ...]]:
    """(V,) part label of every Anny vertex and the part names (physics_check's 16 parts)."""
    from holoscene.outputs import body_part_labels

    labels, names = body_part_labels(num_vertices)
    return labels, names


def clothing(person: Person, model) -> list[str]:
    """The material of every face: skin, hair, shirt, trousers or shoes, from the body parts
    (hair: the top and back of the head in the rest pose)."""
    labels, names = _clothing_labels(person.vertices_world.shape[0])
    part = np.array(names)[labels]
    with torch.no_grad():
        rest = model(model.zero_params(1)).vertices[0].numpy()  # camera frame: up is -y, front -z
    up, back = -rest[:, 1], rest[:, 2]
    head = part == "head"
    top = up[head].max()
    hair = head & ((up > top - 0.07) | ((up > top - 0.17) & (back > np.median(back[head]) + 0.02)))
    sleeve = ("upperarm",) if person.clothes["short_sleeves"] else ("upperarm", "forearm")
    starts = lambda prefixes: np.array([str(q).startswith(prefixes) for q in part])
    material = np.full(len(part), "skin", dtype=object)
    material[starts(("chest", "abdomen") + sleeve)] = "shirt"
    material[starts(("pelvis", "thigh", "shin"))] = "trousers"
    material[starts(("foot",))] = "shoes"
    material[hair] = "hair"
    faces = model.faces.numpy()
    rank = {"skin": 0, "hair": 1, "shirt": 2, "trousers": 3, "shoes": 4}
    codes = np.array([rank[m] for m in material])[faces]  # a face takes its vertices' highest code
    inv = {v: k for k, v in rank.items()}
    return [inv[c] for c in codes.max(1)]


def scene_description(scene: Scene, model, folder: Path, samples: int, size: tuple[int, int]) -> dict:
    """The JSON the Blender script reads (Blender's frame: z up) and the meshes beside it."""
    cam = scene.camera
    w, h = size
    rot = _GLTF_TO_BLENDER @ world_from_cam(cam["pitch"], cam["roll"]).numpy() @ np.diag([1.0, -1.0, -1.0])
    cam_matrix = np.eye(4)
    cam_matrix[:3, :3] = rot
    boxes = []
    for b in _room_boxes(scene):
        m = np.eye(4)
        m[:3, :3] = yaw_matrix(torch.tensor(scene.room.yaw, dtype=torch.float64)).numpy() @ np.diag(b["size"])
        m[:3, 3] = _room_to_world(scene.room, np.array(b["room_centre"]))
        boxes.append({"name": b["name"], "matrix": _matrix_blender(m).tolist(), "material": b["material"]})
    furniture = []
    for k, p in enumerate(scene.pieces):
        _, to_unit = model_mesh(p.model)
        furniture.append({"obj": str(blender_obj(p.model)), "key": p.model.key, "pass_index": k + 1,
                          # raw OBJ coordinates (y up, as the world frame) -> world -> Blender
                          "matrix": (_to_blender_4x4() @ p.local_to_world() @ to_unit).tolist()})
    people = []
    for k, person in enumerate(scene.people):
        path = folder / f"person_{k}.obj"
        write_obj(path, _blender(person.vertices_world), model.faces.numpy(), clothing(person, model))
        people.append({"obj": path.name, "pass_index": _INDEX_PEOPLE + k,
                       "colours": {m: list(person.clothes[m]) for m in ("skin", "hair", "shirt", "trousers", "shoes")}})
    room = scene.room
    lights = []
    for i in range(scene.look["ceiling_lights"]):
        x = (i - (scene.look["ceiling_lights"] - 1) / 2) * room.width / 3
        lights.append({"room": [x, room.floor_y + room.height - 0.02, 0.0]})
    for light in lights:
        light["location"] = _blender(_room_to_world(room, np.array(light.pop("room")))).tolist()
    win_normal = {"back": [0, 0, 1.0], "front": [0, 0, -1.0], "left": [1.0, 0, 0], "right": [-1.0, 0, 0]}
    normal_world = _room_to_world(room, np.array(win_normal[scene.look["window_wall"]])) - \
        _room_to_world(room, np.zeros(3))
    return {"seed": scene.seed, "image_size": [w, h], "samples": samples,
            "camera": {"matrix": cam_matrix.tolist(), "lens_mm": cam["fx"] * 36.0 / w, "sensor_width_mm": 36.0},
            "boxes": boxes, "furniture": furniture, "people": people, "look": scene.look,
            "ceiling_lights": lights, "window_normal": _blender(normal_world).tolist(),
            "outputs": {"image": "image.png", "index": "index.u16"}}


# --------------------------------------------------------------------------------------------
# Ground truth after the render
# --------------------------------------------------------------------------------------------

def silhouette_pixels(vertices_cam: np.ndarray, faces: np.ndarray, camera: dict, size: tuple[int, int]) -> int:
    """Pixels of a mesh's whole silhouette (alone, no occluder) on a canvas three times the
    image in each direction, so that the parts outside the image count too."""
    w, h = size
    uv = _project(vertices_cam, camera) + [w, h]
    ok = vertices_cam[:, 2] > 0.05
    tri = faces[np.all(ok[faces], axis=1)]
    canvas = Image.new("1", (3 * w, 3 * h), 0)
    draw = ImageDraw.Draw(canvas)
    pts = uv[tri]
    for t in pts:
        draw.polygon([tuple(p) for p in t], fill=1)
    return int(np.asarray(canvas).sum())


def _mask_box(mask: np.ndarray) -> list[float] | None:
    ys, xs = np.nonzero(mask)
    if not len(xs):
        return None
    return [float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)]


def ground_truth(scene: Scene, model, index: np.ndarray, size: tuple[int, int]) -> tuple[dict, dict]:
    """gt.json and detections_gt.json from the scene and the object-index pass (H, W)."""
    cam = scene.camera
    rot = world_from_cam(cam["pitch"], cam["roll"]).numpy()
    objects = []
    for k, p in enumerate(scene.pieces):
        corners_w = box_corners_world(torch.tensor(p.centre[None]), torch.tensor(p.size[None]),
                                      torch.tensor([p.yaw], dtype=torch.float64))[0].numpy()
        mesh = p.mesh_world()
        mask = index == k + 1
        full = silhouette_pixels(np.asarray(mesh.vertices) @ rot, np.asarray(mesh.faces), cam, size)
        objects.append({"category": p.model.category, "bbox": _mask_box(mask),
                        "center": (rot.T @ p.centre).tolist(), "center_world": p.centre.tolist(),
                        "size": p.size.tolist(), "yaw": p.yaw, "corners": (corners_w @ rot).tolist(),
                        "visible_fraction": float(mask.sum() / max(full, 1)), "visible_pixels": int(mask.sum()),
                        "model": {"key": p.model.key, "id": p.model.id, "name": p.model.name}})
    people = []
    faces = model.faces.numpy()
    for k, person in enumerate(scene.people):
        mask = index == _INDEX_PEOPLE + k
        kps_cam = person.keypoints_world @ rot
        full = silhouette_pixels(person.vertices_world @ rot, faces, cam, size)
        people.append({"bbox": _mask_box(mask), "interaction": person.interaction, "anchor_object": person.anchor,
                       "keypoints2d": {"names": list(KEYPOINT_NAMES), "uv": _project(kps_cam, cam).tolist()},
                       "keypoints3d": {"names": list(KEYPOINT_NAMES), "xyz": kps_cam.tolist()},
                       "visible_fraction": float(mask.sum() / max(full, 1)), "visible_pixels": int(mask.sum()),
                       "params": person.params.to_dict()})
    w, h = size
    gt = {"image_size": [w, h], "seed": scene.seed,
          "camera": {k: cam[k] for k in ("fx", "fy", "cx", "cy", "pitch", "roll", "height")},
          "floor_y": scene.room.floor_y,
          "room": {"width": scene.room.width, "depth": scene.room.depth, "height": scene.room.height,
                   "yaw": scene.room.yaw, "centre_xz": scene.room.centre_xz.tolist()},
          "objects": objects, "people": people}
    return gt, detections_document(gt)


#: an object or person is in detections_gt.json (and counted by the benchmark) from this visible fraction
MIN_VISIBLE = 0.1
MIN_VISIBLE_PX = 200


def countable(entry: dict) -> bool:
    return entry["bbox"] is not None and entry["visible_fraction"] >= MIN_VISIBLE and \
        entry["visible_pixels"] >= MIN_VISIBLE_PX


def detections_document(gt: dict) -> dict:
    """Perfect detections: the countable objects' visible boxes and people's true keypoints
    (BODY_25 with the feet; confidence 1 inside the image, 0 outside), the true intrinsics."""
    w, h = gt["image_size"]
    people = []
    for p in gt["people"]:
        if not countable(p):
            continue
        uv = np.array(p["keypoints2d"]["uv"])
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0) & (uv[:, 1] <= h)
        kps = np.concatenate([uv, inside[:, None].astype(float)], 1)
        kps[~inside, :2] = 0.0
        people.append({"format": "body25", "keypoints": np.round(from_internal(kps, "body25"), 3).tolist()})
    objects = [{"category": o["category"], "bbox": o["bbox"], "score": 1.0} for o in gt["objects"] if countable(o)]
    cam = gt["camera"]
    return {"image_size": [w, h], "camera": {k: cam[k] for k in ("fx", "fy", "cx", "cy")},
            "people": people, "objects": objects}


# --------------------------------------------------------------------------------------------
# The driver
# --------------------------------------------------------------------------------------------

def denoise_png(path: Path, sigma: float = 0.04) -> None:
    """Non-local means on the rendered PNG (scikit-image), in place: Debian's Blender has no
    OpenImageDenoise, and a few Cycles samples leave grain on indirectly lit walls."""
    from skimage.restoration import denoise_nl_means

    rgb = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32) / 255
    out = denoise_nl_means(rgb, h=0.8 * sigma, sigma=sigma, patch_size=5, patch_distance=6, fast_mode=True,
                           channel_axis=-1)
    Image.fromarray((np.clip(out, 0, 1) * 255 + 0.5).astype(np.uint8)).save(path)


def render_one(seed: int, out: Path, model, samples: int, size: tuple[int, int], blender: str,
               keep_index: bool = False, denoise: bool = True, jpeg_quality: int | None = None) -> dict:
    """Compose, render and annotate one scene into ``out/<id>``; returns timings and licences."""
    t0 = time.perf_counter()
    scene = compose(seed, model, RenderConfig(image_size=size))
    folder = out / f"{seed:05d}"
    folder.mkdir(parents=True, exist_ok=True)
    desc = scene_description(scene, model, folder, samples, size)
    (folder / "scene.json").write_text(json.dumps(desc, indent=1))
    t1 = time.perf_counter()
    cmd = [blender, "--background", "--factory-startup", "--python", str(BLENDER_SCRIPT), "--",
           str(folder / "scene.json")]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    run = subprocess.run(cmd, capture_output=True, text=True, check=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    render_cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    if run.returncode != 0 or not (folder / "index.u16").exists():
        raise RuntimeError(f"blender failed on seed {seed}:\n{run.stdout[-3000:]}\n{run.stderr[-3000:]}")
    if denoise:
        denoise_png(folder / "image.png")
    if jpeg_quality:
        Image.open(folder / "image.png").convert("RGB").save(folder / "image.jpg", quality=jpeg_quality)
        (folder / "image.png").unlink()
    t2 = time.perf_counter()
    index = np.fromfile(folder / "index.u16", dtype="<u2").reshape(size[1], size[0])
    gt, dets = ground_truth(scene, model, index, size)
    (folder / "gt.json").write_text(json.dumps(gt, indent=1))
    (folder / "detections_gt.json").write_text(json.dumps(dets, indent=1))
    for name in ["scene.json"] + [f"person_{k}.obj" for k in range(len(scene.people))] + \
            ([] if keep_index else ["index.u16"]):
        (folder / name).unlink(missing_ok=True)
    return {"seed": seed, "compose_s": t1 - t0, "render_s": t2 - t1, "render_cpu_s": render_cpu, "gt_s": time.perf_counter() - t2,
            "models": [p.model for p in scene.pieces], "people": len(scene.people),
            "objects": len(scene.pieces)}


def write_licences(out: Path, models: list[CatalogueModel]) -> None:
    path = out / "LICENSES.json"
    known = json.loads(path.read_text()) if path.exists() else {"models": {}}
    for m in models:
        known["models"][m.key] = {"library": f"{m.library}.sh3f (Debian package sweethome3d-furniture)",
                                  "id": m.id, "name": m.name, "category": m.category, "creator": m.creator,
                                  "license": m.licence, "model": m.model_path}
    known["models"] = dict(sorted(known["models"].items()))
    known["note"] = ("Furniture models rendered in these images, from Sweet Home 3D's furniture libraries "
                     "as packaged by Debian; each entry gives the library's licence and the model's creator. "
                     "The bodies are Anny (CC0 assets); rooms and materials are procedural.")
    path.write_text(json.dumps(known, indent=1))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--first-seed", type=int, required=True)
    ap.add_argument("--count", type=int, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--samples", type=int, default=24, help="Cycles samples per pixel")
    ap.add_argument("--size", type=int, nargs=2, default=(640, 480), metavar=("W", "H"))
    ap.add_argument("--blender", default=shutil.which("blender") or "blender")
    ap.add_argument("--jpeg", type=int, default=None, metavar="QUALITY",
                    help="write image.jpg at this quality instead of image.png (a committed set stays small)")
    ap.add_argument("--no-denoise", action="store_true", help="keep Cycles' image as rendered")
    ap.add_argument("--keep-index", action="store_true", help="keep each scene's object-index pass (index.u16)")
    ap.add_argument("--skip-existing", action="store_true",
                    help="leave the seeds whose <id>/gt.json exists as they are (resume a stopped run)")
    args = ap.parse_args()
    if args.count < 1 or args.samples < 1:
        ap.error("--count and --samples must be at least 1")
    logging.basicConfig(level=logging.WARNING)
    # a sitter's seat is checked on its catalogue mesh, mostly open: the check's warning says so
    logging.getLogger("physics_check.prepare").setLevel(logging.ERROR)
    torch.set_num_threads(1)
    from holoscene.body.anny_model import get_anny_body

    model = get_anny_body()
    args.out.mkdir(parents=True, exist_ok=True)
    for seed in range(args.first_seed, args.first_seed + args.count):
        if args.skip_existing and (args.out / f"{seed:05d}" / "gt.json").exists():
            print(f"seed {seed:5d}: exists, skipped", flush=True)
            continue
        info = render_one(seed, args.out, model, args.samples, tuple(args.size), args.blender, args.keep_index,
                          not args.no_denoise, args.jpeg)
        write_licences(args.out, info["models"])
        print(f"seed {seed:5d}: {info['objects']} objects, {info['people']} people; compose {info['compose_s']:.1f} s, "
              f"render {info['render_s']:.1f} s ({info['render_cpu_s']:.1f} s CPU in Blender), ground truth {info['gt_s']:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
