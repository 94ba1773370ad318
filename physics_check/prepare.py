"""Turn each scene mesh into convex parts in the world frame (decomposition dispatch + cache)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from physics_check.config import CheckConfig
from physics_check.decompose import (
    Decomposition,
    coacd_decomposition,
    default_cache_dir,
    hull_volume,
    make_watertight,
    part_hulls,
    shell_hulls,
    single_hull,
    transform_parts,
)
from physics_check.errors import DecompositionError, SceneInputError
from physics_check.report import MeshInfo
from physics_check.scene import SceneMesh

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class PreparedMesh:
    """A scene mesh ready for the check: world-frame (y-up) geometry and its convex parts.

    ``vertices``/``faces``: (V, 3) world vertices and (F, 3) faces after merging duplicate
    vertices and filling holes (used for volumes and intersections); ``labels``: (V,) part
    labels of the original vertices or None; ``decomposition.parts`` are in the world frame.
    """

    mesh: SceneMesh
    vertices: np.ndarray
    faces: np.ndarray
    watertight: bool
    decomposition: Decomposition
    volume_m3: float | None
    parts_volume_m3: float

    def density_scale(self) -> float:
        """Factor on the density so that the parts weigh density x the true mesh volume
        (overlapping parts would otherwise count shared volume twice)."""
        if self.volume_m3 is None or self.parts_volume_m3 <= 0.0:
            return 1.0
        return self.volume_m3 / self.parts_volume_m3

    def info(self) -> MeshInfo:
        d = self.decomposition
        return MeshInfo(
            name=self.mesh.name, role=self.mesh.role, vertices=len(self.mesh.vertices),
            faces=len(self.mesh.faces), volume_m3=self.volume_m3, watertight=self.watertight,
            decomposition=d.method, parts=len(d.parts), parts_volume_m3=self.parts_volume_m3,
            cached=d.cached, seconds=d.seconds,
        )


def resolve_cache_dir(config: CheckConfig) -> Path | None:
    """The coacd cache directory, or None when caching is off."""
    if not config.use_cache:
        return None
    return Path(config.cache_dir).expanduser() if config.cache_dir else default_cache_dir()


def body_method(mesh: SceneMesh, config: CheckConfig) -> str:
    """The decomposition used for a body mesh (``auto`` -> part hulls if labelled, else coacd)."""
    if config.body_decomposition != "auto":
        return config.body_decomposition
    return "part_hulls" if mesh.part_labels is not None else "coacd"


def decompose_mesh(mesh: SceneMesh, config: CheckConfig, cache_dir: Path | None,
                   watertight: bool = True) -> Decomposition:
    """Convex parts of one scene mesh, in the world frame (y up, metres).

    coacd runs on the mesh in its local frame (so a template placed by a box transform hits the
    cache for every box size) and the parts are then moved by ``mesh.transform``. A mesh that
    is not ``watertight`` goes to ``shell_hulls`` instead (see :class:`CheckConfig`).
    """
    method = config.object_decomposition if mesh.role == "object" else body_method(mesh, config)
    if method == "shell_hulls" or (method == "coacd" and not watertight
                                   and config.open_mesh_decomposition == "shell_hulls"):
        return shell_hulls(mesh.world_vertices(), mesh.faces, config.shell_parts,
                           1e-3 * config.shell_thickness_mm, config.coacd.min_part_volume_m3)
    if method == "hull":
        return single_hull(mesh.world_vertices())
    if method == "part_hulls":
        if mesh.part_labels is None:
            raise SceneInputError(f"{mesh.name}.part_labels",
                                  "body_decomposition='part_hulls' needs per-vertex part labels")
        return part_hulls(mesh.world_vertices(), mesh.faces, mesh.part_labels, mesh.part_names,
                          config.coacd.min_part_volume_m3)
    coacd_cfg = config.coacd if mesh.role == "object" else config.body_coacd
    d = coacd_decomposition(mesh.vertices, mesh.faces, coacd_cfg, cache_dir)
    return Decomposition(transform_parts(d.parts, mesh.transform), d.method, d.seconds, d.cached,
                         d.watertight_input)


def prepare_mesh(mesh: SceneMesh, config: CheckConfig, cache_dir: Path | None) -> PreparedMesh:
    """Repair (merge, fill holes) and decompose one mesh; errors name the mesh."""
    v, f, watertight = make_watertight(mesh.world_vertices(), np.asarray(mesh.faces))
    if not watertight:
        log.warning("mesh %s is not watertight after repair", mesh.name)
    try:
        decomposition = decompose_mesh(mesh, config, cache_dir, watertight)
    except DecompositionError as exc:
        raise DecompositionError(f"mesh {mesh.name!r}: {exc}") from exc
    volume = None
    if watertight:
        import trimesh

        volume = float(abs(trimesh.Trimesh(v, f, process=False).volume))
    parts_volume = float(sum(hull_volume(p) for p in decomposition.parts))
    return PreparedMesh(mesh, v, f, watertight, decomposition, volume, parts_volume)
