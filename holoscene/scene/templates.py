"""Template meshes of furniture, made here from boolean unions of boxes and cylinders.

Every template is one watertight manifold mesh whose axis-aligned bounding box is exactly the
unit cube [-0.5, 0.5]^3, in the object's local frame (x right, y up, z toward the front; see
:mod:`holoscene.scene.categories`). An object box (centre, size, yaw) places it by scaling each
axis by ``size`` and rotating by ``yaw`` about the up axis.

The parts are drawn in centimetres of a typical piece and then normalised, so a variant keeps
its proportions only up to the box it is placed in.

A user mesh library (:func:`load_library`) replaces the built-in templates per category: a folder
with one sub-folder per category name holding OBJ/PLY/GLB/STL files; each file is made
watertight by a manifold union of its parts, then normalised into the unit cube.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path

import manifold3d
import numpy as np
import trimesh

from holoscene.errors import InputError
from holoscene.scene.categories import CATEGORIES, GENERIC

logger = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off")


@dataclass(frozen=True)
class Template:
    """A watertight mesh in the unit cube.

    Attributes:
        name: unique name, ``"<category>/<variant>"``.
        category: canonical category name.
        vertices: (V, 3) float64, local frame, inside [-0.5, 0.5]^3 and touching every face.
        faces: (F, 3) int64, outward-facing triangles.
    """

    name: str
    category: str
    vertices: np.ndarray
    faces: np.ndarray
    #: the convex parts whose union the mesh is, each as (K, 4) half-spaces ``n . x <= b`` (rows
    #: n_x, n_y, n_z, b; unit n; unit-cube frame), or None (a user's mesh: not known)
    parts: tuple[np.ndarray, ...] | None = None

    def to_trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)

    @cached_property
    def outline(self) -> np.ndarray:
        """(P, 3) the convex hull's vertices (unit cube): the points whose projections bound the
        placed mesh's image box (8 to about 50 points for the built-in templates)."""
        return np.asarray(self.to_trimesh().convex_hull.vertices, dtype=np.float64)

    @cached_property
    def surface_samples(self) -> np.ndarray:
        """(SURFACE_SAMPLES, 3) points on the surface (unit cube), area-uniform, seeded: where
        Stage II looks for object surface inside the body."""
        pts, _ = trimesh.sample.sample_surface(self.to_trimesh(), SURFACE_SAMPLES, seed=0)
        return np.asarray(pts, dtype=np.float64)


#: surface points per template for the object-in-body side of the body-scene penetration.
#: 600 (one per ~30 cm^2 of a chair) missed a seat's front edge through the calves. On the 30
#: benchmark scenes (``benchmarks/scene_fit.py --scenes 30 --jobs 1``) 2400 ends 76.7 % of them
#: under 2 cm of penetration against 70.0 % (PJE 200 -> 200 mm, 3D IoU 34.2 -> 34.0 %); on a
#: second set of Stage I bodies (an older body fit) 90 % against 73-77 % (measured on 2026-12-16
#: before the winding-number penetration metric and the seated synthetic feet of that day, see
#: docs/experiments.md). The count is cheap:
#: object_in_body prunes the points far from the body before its distance matrix.
SURFACE_SAMPLES = 2400


def stack_surface_samples(templates: list[Template]) -> np.ndarray:
    """(O, SURFACE_SAMPLES, 3) the templates' surface samples (unit cube)."""
    if not templates:
        return np.zeros((0, SURFACE_SAMPLES, 3))
    return np.stack([t.surface_samples for t in templates])


def stack_outlines(templates: list[Template]) -> np.ndarray:
    """(O, P, 3) the templates' outlines, each padded to the longest by repeating its first point
    (a repeated point changes no image box)."""
    if not templates:
        return np.zeros((0, 8, 3))
    longest = max(len(t.outline) for t in templates)
    return np.stack([np.concatenate([t.outline, np.repeat(t.outline[:1], longest - len(t.outline), 0)])
                     for t in templates])


# ---------------------------------------------------------------------------------------------
# primitives (centimetres, object frame)


def _box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> manifold3d.Manifold:
    return manifold3d.Manifold.cube([x1 - x0, y1 - y0, z1 - z0]).translate([x0, y0, z0])


def _cyl_y(x: float, z: float, y0: float, y1: float, r: float, segments: int = 24) -> manifold3d.Manifold:
    """A cylinder along the up axis (manifold's cylinders run along z: rotate -90 about x)."""
    c = manifold3d.Manifold.cylinder(y1 - y0, r, r, segments).rotate([-90.0, 0.0, 0.0])
    return c.translate([x, y0, z])


def _union(parts: list[manifold3d.Manifold]) -> manifold3d.Manifold:
    return manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)


def _legs(w: float, d: float, h: float, t: float, inset: float = 0.0) -> list[manifold3d.Manifold]:
    """Four square legs of side t under a w x d footprint centred at the origin, from y=0 to h."""
    xs = (-w / 2 + inset, w / 2 - inset - t)
    zs = (-d / 2 + inset, d / 2 - inset - t)
    return [_box(x, x + t, 0, h, z, z + t) for x in xs for z in zs]


# ---------------------------------------------------------------------------------------------
# the variants


def _chair_plain() -> list[manifold3d.Manifold]:
    w, d = 46.0, 48.0
    parts = _legs(w, d, 44, 4) + [_box(-w / 2, w / 2, 42, 46, -d / 2, d / 2)]
    parts.append(_box(-w / 2, w / 2, 46, 88, -d / 2, -d / 2 + 4))  # back at -z, seat faces +z
    return parts


def _chair_arms() -> list[manifold3d.Manifold]:
    w, d = 58.0, 56.0
    parts = _legs(w, d, 40, 5) + [_box(-w / 2, w / 2, 38, 45, -d / 2, d / 2)]
    parts.append(_box(-w / 2, w / 2, 45, 90, -d / 2, -d / 2 + 7))
    for x in (-w / 2, w / 2 - 6):
        parts.append(_box(x, x + 6, 45, 64, -d / 2, d / 2))
    return parts


def _table_4leg() -> list[manifold3d.Manifold]:
    w, d = 140.0, 86.0
    return _legs(w, d, 71, 6, inset=3) + [_box(-w / 2, w / 2, 71, 75, -d / 2, d / 2)]


def _table_pedestal() -> list[manifold3d.Manifold]:
    w, d = 110.0, 90.0
    return [_box(-30, 30, 0, 4, -30, 30), _cyl_y(0, 0, 3, 72, 7), _box(-w / 2, w / 2, 71, 75, -d / 2, d / 2)]


def _desk_panel() -> list[manifold3d.Manifold]:
    w, d = 140.0, 70.0
    parts = [_box(-w / 2, w / 2, 72, 76, -d / 2, d / 2)]
    parts += [_box(x, x + 4, 0, 72, -d / 2, d / 2) for x in (-w / 2, w / 2 - 4)]
    parts.append(_box(-w / 2, w / 2, 30, 72, -d / 2, -d / 2 + 2))  # modesty panel at the back
    return parts


def _desk_drawers() -> list[manifold3d.Manifold]:
    w, d = 140.0, 70.0
    parts = [_box(-w / 2, w / 2, 72, 76, -d / 2, d / 2), _box(w / 2 - 45, w / 2, 0, 72, -d / 2, d / 2)]
    parts.append(_box(-w / 2, -w / 2 + 4, 0, 72, -d / 2, d / 2))
    return parts


def _sofa(seats: int) -> list[manifold3d.Manifold]:
    w, d, arm = 60.0 * seats + 40, 90.0, 20.0
    parts = [_box(-w / 2, w / 2, 8, 42, -d / 2, d / 2),  # base and seat cushions
             _box(-w / 2, w / 2, 42, 85, -d / 2, -d / 2 + 22)]  # back at -z
    parts += [_box(x, x + arm, 42, 64, -d / 2, d / 2) for x in (-w / 2, w / 2 - arm)]
    parts += [_box(x, x + 6, 0, 9, z, z + 6) for x in (-w / 2 + 4, w / 2 - 10) for z in (-d / 2 + 4, d / 2 - 10)]
    return parts


def _bed(footboard: bool) -> list[manifold3d.Manifold]:
    w, d = 160.0, 205.0
    parts = [_box(-w / 2, w / 2, 10, 32, -d / 2, d / 2), _box(-w / 2 + 2, w / 2 - 2, 32, 55, -d / 2 + 6, d / 2 - 2)]
    parts.append(_box(-w / 2, w / 2, 0, 100, -d / 2, -d / 2 + 6))  # headboard at -z
    parts += _legs(w, d, 10, 6)
    if footboard:
        parts.append(_box(-w / 2, w / 2, 0, 60, d / 2 - 5, d / 2))
    return parts


def _cabinet(legs: bool) -> list[manifold3d.Manifold]:
    w, h, d = 100.0, 120.0, 45.0
    base = 15.0 if legs else 6.0
    parts = [_box(-w / 2, w / 2, base, h, -d / 2, d / 2)]
    parts += _legs(w, d, base, 5, inset=2) if legs else [_box(-w / 2 + 3, w / 2 - 3, 0, base, -d / 2 + 3, d / 2 - 3)]
    return parts


def _night_stand(legs: bool) -> list[manifold3d.Manifold]:
    w, h, d = 50.0, 60.0, 40.0
    base = 14.0 if legs else 0.0
    parts = [_box(-w / 2, w / 2, base, h, -d / 2, d / 2)]
    if legs:
        parts += _legs(w, d, base + 1, 4)
    return parts


def _bookshelf(doors: bool) -> list[manifold3d.Manifold]:
    w, h, d, t = 90.0, 180.0, 35.0, 2.5
    parts = [_box(x, x + t, 0, h, -d / 2, d / 2) for x in (-w / 2, w / 2 - t)]
    parts.append(_box(-w / 2, w / 2, 0, h, -d / 2, -d / 2 + 1.5))  # back panel
    parts += [_box(-w / 2, w / 2, y, y + t, -d / 2, d / 2) for y in (0.0, 45.0, 90.0, 135.0, h - t)]
    if doors:
        parts.append(_box(-w / 2, w / 2, 0, 80, -d / 2, d / 2))
    return parts


def _toilet() -> list[manifold3d.Manifold]:
    return [_box(-13, 13, 0, 30, -5, 25), _cyl_y(0, 20, 28, 40, 19, 32), _box(-20, 20, 30, 78, -30, -10)]


def _plain_box() -> list[manifold3d.Manifold]:
    return [_box(-0.5, 0.5, -0.5, 0.5, -0.5, 0.5)]


#: each variant's convex parts (their union is the template)
BUILDERS: dict[str, dict[str, Callable[[], list[manifold3d.Manifold]]]] = {
    "bed": {"plain": lambda: _bed(False), "footboard": lambda: _bed(True)},
    "chair": {"plain": _chair_plain, "arms": _chair_arms},
    "sofa": {"2seat": lambda: _sofa(2), "3seat": lambda: _sofa(3)},
    "table": {"4leg": _table_4leg, "pedestal": _table_pedestal},
    "desk": {"panel": _desk_panel, "drawers": _desk_drawers},
    "cabinet": {"plinth": lambda: _cabinet(False), "legs": lambda: _cabinet(True)},
    "night_stand": {"box": lambda: _night_stand(False), "legs": lambda: _night_stand(True)},
    "bookshelf": {"open": lambda: _bookshelf(False), "doors": lambda: _bookshelf(True)},
    "toilet": {"floor": _toilet},
    GENERIC: {"box": _plain_box},
}


def normalise_to_unit_cube(vertices: np.ndarray, bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Scale and shift (V, 3) vertices per axis so that their bounding box (or ``bounds``, (lo,
    hi): another mesh's, e.g. the whole template's for one of its parts) is [-0.5, 0.5]^3."""
    lo, hi = (vertices.min(axis=0), vertices.max(axis=0)) if bounds is None else bounds
    extent = hi - lo
    if np.any(extent <= 1e-9):
        raise InputError("mesh", f"degenerate mesh: bounding box extents {extent.tolist()}")
    return (vertices - (lo + hi) / 2) / extent


def half_spaces(points: np.ndarray, decimals: int = 9) -> np.ndarray:
    """(K, 4) the distinct facet planes ``n . x <= b`` (unit n) of the convex hull of (N, 3) points."""
    hull = trimesh.Trimesh(points, process=False).convex_hull
    normals = np.asarray(hull.face_normals, dtype=np.float64)
    offsets = np.einsum("ij,ij->i", normals, hull.vertices[hull.faces[:, 0]])
    planes = np.concatenate([normals, offsets[:, None]], axis=1)
    return np.unique(planes.round(decimals), axis=0)


def _from_parts(name: str, category: str, parts: list[manifold3d.Manifold]) -> Template:
    mesh = _union(parts).to_mesh()
    raw = np.asarray(mesh.vert_properties[:, :3], dtype=np.float64)
    bounds = raw.min(axis=0), raw.max(axis=0)
    unit = [normalise_to_unit_cube(np.asarray(p.to_mesh().vert_properties[:, :3], dtype=np.float64), bounds)
            for p in parts]
    return Template(name, category, normalise_to_unit_cube(raw), np.asarray(mesh.tri_verts, dtype=np.int64),
                    tuple(half_spaces(u) for u in unit))


@cache
def builtin_templates(category: str) -> tuple[Template, ...]:
    """The built-in variants of a canonical category, in a fixed order (the first is the default)."""
    if category not in BUILDERS:
        raise InputError("category", f"no templates for {category!r}; known: {sorted(BUILDERS)}")
    return tuple(_from_parts(f"{category}/{v}", category, build()) for v, build in BUILDERS[category].items())


def all_builtin_templates() -> tuple[Template, ...]:
    """Every built-in template of every category."""
    return tuple(t for c in CATEGORIES for t in builtin_templates(c))


def watertight_from_file(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh file and return one watertight (V, 3), (F, 3) mesh (manifold union of its parts).

    Raises:
        InputError: when the file cannot be read or no part of it is a closed manifold.
    """
    try:
        loaded = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for bad files
        raise InputError("mesh_library", f"cannot read {path}: {exc}") from None
    parts = []
    for piece in loaded.split(only_watertight=False):
        solid = manifold3d.Manifold(manifold3d.Mesh(np.asarray(piece.vertices, np.float32),
                                                    np.asarray(piece.faces, np.uint32)))
        if solid.status() == manifold3d.Error.NoError and not solid.is_empty():
            parts.append(solid)
    if not parts:
        raise InputError("mesh_library", f"{path}: no closed (watertight) part to use")
    mesh = _union(parts).to_mesh()
    return np.asarray(mesh.vert_properties[:, :3], np.float64), np.asarray(mesh.tri_verts, np.int64)


def load_library(root: str | Path) -> dict[str, tuple[Template, ...]]:
    """A user mesh library: ``root/<category>/*.obj|ply|glb|stl`` -> templates per category.

    Folder names are canonical category names (``chair``, ``night_stand``, ...). Files are
    sorted by name; the first is the category's default.

    Raises:
        InputError: naming the folder or file that cannot be used.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError("mesh_library", f"not a folder: {root}")
    library: dict[str, tuple[Template, ...]] = {}
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        if folder.name not in CATEGORIES:
            raise InputError("mesh_library", f"{folder}: unknown category; known: {sorted(CATEGORIES)}")
        files = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES)
        templates = []
        for f in files:
            verts, faces = watertight_from_file(f)
            templates.append(Template(f"{folder.name}/{f.stem}", folder.name, normalise_to_unit_cube(verts), faces))
        if templates:
            library[folder.name] = tuple(templates)
            logger.info("mesh library: %d template(s) for %s", len(templates), folder.name)
    return library


def templates_for(category: str, library: dict[str, tuple[Template, ...]] | None = None) -> tuple[Template, ...]:
    """The templates to use for a category: the user library's when it has any, else the built-in."""
    if library and category in library:
        return library[category]
    return builtin_templates(category)
