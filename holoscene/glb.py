"""The scene GLB writer (pygltflib): named mesh nodes in world coordinates with extras.

GLB contract (read by ``physics_check``): glTF's frame (metres, +y up, the world frame of
:mod:`holoscene.camera`); a body's and the floor's vertices are stored in world coordinates
under nodes with identity transforms, an object's as its unit-cube template under a node whose
matrix is its box (translation x yaw x scale: the checker then decomposes each template once and
reuses its convex parts at every box); node ``body`` is the body, ``object:<name>`` each object, ``floor`` a
quad at y = floor_y (its node also carries ``extras.floor_y``), ``layout`` a node without a
mesh whose ``extras`` hold the room box. Object nodes' ``extras`` hold ``template`` (the
template's name, so a checker can reuse cached decompositions), ``category``, ``centre``,
``size``, ``yaw`` (world frame) and ``detection_index``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pygltflib


@dataclass(frozen=True)
class MeshNode:
    """A named mesh: vertices (V, 3) in its node's frame, faces (F, 3), extras for glTF.

    ``matrix``: the node's (4, 4) local-to-world transform (column vectors: world = M @ [v, 1]);
    None is the identity (vertices in world coordinates, metres).

    ``part_labels``: optional (V,) body-part index per vertex, written as the float vertex
    attribute ``_PART`` (the physics check then builds one convex hull per part; the names go in
    ``extras["part_names"]``).
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    extras: dict = field(default_factory=dict)
    color: tuple[int, int, int] = (180, 180, 180)
    part_labels: np.ndarray | None = None
    matrix: np.ndarray | None = None

    def world_vertices(self) -> np.ndarray:
        """(V, 3) vertices in the world frame (the node's matrix applied)."""
        v = np.asarray(self.vertices, dtype=np.float64)
        if self.matrix is None:
            return v
        m = np.asarray(self.matrix, dtype=np.float64)
        return v @ m[:3, :3].T + m[:3, 3]


def box_matrix(centre: np.ndarray, size: np.ndarray, yaw: float) -> np.ndarray:
    """(4, 4) transform of a unit-cube template placed by a box: translation(centre) x
    rotation(yaw about +y) x scale(size), the placement of :func:`holoscene.scene.boxes.place_template`.

    Args:
        centre: (3,) world box centre (metres). size: (3,) full extents. yaw: radians about +y.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    m = np.eye(4)
    m[:3, :3] = rot * np.asarray(size, dtype=np.float64)[None, :]
    m[:3, 3] = centre
    return m


def floor_quad(floor_y: float, centre_xz: tuple[float, float], half_side: float) -> tuple[np.ndarray, np.ndarray]:
    """(4, 3) vertices and (2, 3) up-facing faces of a square at height ``floor_y``."""
    cx, cz = centre_xz
    v = np.array([[cx - half_side, floor_y, cz - half_side], [cx + half_side, floor_y, cz - half_side],
                  [cx + half_side, floor_y, cz + half_side], [cx - half_side, floor_y, cz + half_side]])
    return v, np.array([[0, 2, 1], [0, 3, 2]])


def write_glb(path: str | Path, nodes: list[MeshNode], extra_nodes: dict[str, dict]) -> None:
    """Write meshes (one glTF node and mesh each) and mesh-less nodes with extras to a GLB file."""
    blob = bytearray()
    gltf = pygltflib.GLTF2(scene=0, scenes=[pygltflib.Scene(nodes=[])], asset=pygltflib.Asset(generator="holoscene"))
    for node in nodes:
        verts = np.ascontiguousarray(node.vertices, dtype=np.float32)
        faces = np.ascontiguousarray(node.faces, dtype=np.uint32)
        accessors = []
        for data, target, ctype, atype in ((faces.reshape(-1), pygltflib.ELEMENT_ARRAY_BUFFER,
                                            pygltflib.UNSIGNED_INT, pygltflib.SCALAR),
                                           (verts, pygltflib.ARRAY_BUFFER, pygltflib.FLOAT, pygltflib.VEC3)):
            while len(blob) % 4:
                blob.append(0)
            gltf.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob),
                                                         byteLength=data.nbytes, target=target))
            blob.extend(data.tobytes())
            acc = pygltflib.Accessor(bufferView=len(gltf.bufferViews) - 1, componentType=ctype,
                                     count=len(data), type=atype)
            if atype == pygltflib.VEC3:
                acc.min, acc.max = verts.min(axis=0).tolist(), verts.max(axis=0).tolist()
            gltf.accessors.append(acc)
            accessors.append(len(gltf.accessors) - 1)
        r, g, b = (c / 255 for c in node.color)
        gltf.materials.append(pygltflib.Material(name=node.name, doubleSided=True,
                                                 pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
                                                     baseColorFactor=[r, g, b, 1.0], metallicFactor=0.0)))
        attributes = pygltflib.Attributes(POSITION=accessors[1])
        if node.part_labels is not None:
            labels = np.ascontiguousarray(node.part_labels, dtype=np.float32)
            while len(blob) % 4:
                blob.append(0)
            gltf.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=labels.nbytes,
                                                         target=pygltflib.ARRAY_BUFFER))
            blob.extend(labels.tobytes())
            gltf.accessors.append(pygltflib.Accessor(bufferView=len(gltf.bufferViews) - 1, count=len(labels),
                                                     componentType=pygltflib.FLOAT, type=pygltflib.SCALAR))
            attributes._PART = len(gltf.accessors) - 1  # custom attribute (glTF: leading underscore)
        prim = pygltflib.Primitive(attributes=attributes, indices=accessors[0], material=len(gltf.materials) - 1)
        gltf.meshes.append(pygltflib.Mesh(name=node.name, primitives=[prim]))
        matrix = None if node.matrix is None else np.asarray(node.matrix, np.float64).T.reshape(-1).tolist()
        gltf.nodes.append(pygltflib.Node(name=node.name, mesh=len(gltf.meshes) - 1, extras=node.extras,
                                         matrix=matrix))
        gltf.scenes[0].nodes.append(len(gltf.nodes) - 1)
    for name, extras in extra_nodes.items():
        gltf.nodes.append(pygltflib.Node(name=name, extras=extras))
        gltf.scenes[0].nodes.append(len(gltf.nodes) - 1)
    gltf.buffers.append(pygltflib.Buffer(byteLength=len(blob)))
    gltf.set_binary_blob(bytes(blob))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    gltf.save_binary(str(path))
