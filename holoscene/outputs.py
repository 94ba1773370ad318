"""Files of a reconstruction: ``result.json``, ``scene.glb`` and ``overlay.png``.

The GLB follows the contract of :mod:`holoscene.export` (nodes ``body``, ``object:<name>``,
``floor``, ``layout``; world frame, +y up, metres).
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

import numpy as np
from PIL import Image

from holoscene.camera import world_from_cam
from holoscene.glb import MeshNode, box_matrix, floor_quad, write_glb
from holoscene.metrics import _rectangle_xz
from holoscene.reconstruct import Reconstruction, result_json
from holoscene.render import draw_meshes, draw_top_view

PALETTE = ((70, 130, 220), (80, 180, 120), (220, 170, 60), (160, 100, 200), (60, 180, 190), (200, 100, 120))
BODY_COLOUR = (230, 120, 90)


@lru_cache(maxsize=2)
def body_part_labels(num_vertices: int) -> tuple[np.ndarray | None, tuple[str, ...] | None]:
    """(V,) part labels and names of the default Anny body for the GLB's ``_PART`` attribute,
    from Anny's skinning weights (the grouping is the physics check's own, so that it builds one
    hull per part instead of decomposing the body with coacd). (None, None) for another body."""
    from holoscene.body.anny_model import get_anny_body
    from physics_check.body_parts import anny_part_labels

    anny = get_anny_body()
    if num_vertices != anny.num_vertices:
        return None, None
    m = anny._anny
    return anny_part_labels(list(m.bone_labels), list(m.bone_parents), m.vertex_bone_indices.numpy(),
                            m.vertex_bone_weights.numpy())


def object_node_names(rec: Reconstruction) -> list[str]:
    """``object:<index>_<category>`` for every object, in detection order then the inferred ones
    (unique names)."""
    return [f"object:{i}_{c}" for i, c in enumerate(rec.categories)]


def scene_nodes(rec: Reconstruction) -> tuple[list[MeshNode], dict[str, dict]]:
    """The GLB's mesh nodes (world frame) and its mesh-less nodes with extras."""
    snap = rec.scene
    rot = world_from_cam(snap.pitch, snap.roll).numpy()
    nodes = []
    for i, (name, tmpl) in enumerate(zip(object_node_names(rec), rec.templates)):
        source = rec.object_sources[i] if i < len(rec.object_sources) else "detection"
        extras = {"role": "object", "template": tmpl.name, "category": rec.categories[i], "source": source,
                  "detection_index": i if source == "detection" else None, "centre": snap.centre[i].tolist(),
                  "size": snap.size[i].tolist(), "yaw": float(snap.yaw[i])}
        # the unit template under its box's transform: the check's decomposition cache hits
        nodes.append(MeshNode(name, tmpl.vertices, tmpl.faces, extras, PALETTE[i % len(PALETTE)],
                              matrix=box_matrix(snap.centre[i], snap.size[i], float(snap.yaw[i]))))
    labels, part_names = body_part_labels(len(rec.bodies[0].vertices)) if rec.bodies else (None, None)
    for k, body in enumerate(rec.bodies):
        name = "body" if k == 0 else f"body:{k}"
        extras = {"role": "body"} if part_names is None else {"role": "body", "part_names": list(part_names)}
        nodes.append(MeshNode(name, body.vertices @ rot.T, rec.body_faces, extras, BODY_COLOUR, labels))
    half = max(4.0, float(np.max(snap.layout_size[[0, 2]])) / 2 + 1.0)
    fv, ff = floor_quad(snap.floor_y, (float(snap.layout_centre[0]), float(snap.layout_centre[2])), half)
    nodes.append(MeshNode("floor", fv, ff, {"role": "floor", "floor_y": snap.floor_y}, (200, 200, 200)))
    layout = {"role": "layout", "center_world": snap.layout_centre.tolist(), "size": snap.layout_size.tolist(),
              "yaw": 0.0, "pitch": snap.pitch, "roll": snap.roll}
    return nodes, {"layout": layout}


def overlay_image(rec: Reconstruction, image: Image.Image | None) -> Image.Image:
    """The fitted meshes drawn over the image (or a blank canvas), beside a top view."""
    intr, snap = rec.intrinsics, rec.scene
    canvas = image.convert("RGB").resize((intr.width, intr.height)) if image is not None else \
        Image.new("RGB", (intr.width, intr.height), (255, 255, 255))
    rot = world_from_cam(snap.pitch, snap.roll).numpy()
    nodes, _ = scene_nodes(rec)
    meshes = [(n.world_vertices() @ rot, n.faces, n.color) for n in nodes if n.name != "floor"]
    left = draw_meshes(canvas, meshes, intr.fx, intr.fy, intr.cx, intr.cy)
    footprints = [(_rectangle_xz(snap.centre[i], snap.size[i], float(snap.yaw[i])), PALETTE[i % len(PALETTE)])
                  for i in range(len(rec.categories))]
    body_xz = (rec.bodies[0].vertices @ rot.T)[:, [0, 2]] if rec.bodies else None
    top = draw_top_view((intr.height, intr.height), footprints, body_xz, math.atan(intr.width / 2 / intr.fx))
    out = Image.new("RGB", (intr.width + top.width, intr.height), (255, 255, 255))
    out.paste(left, (0, 0))
    out.paste(top, (intr.width, 0))
    return out


def write_outputs(rec: Reconstruction, out_dir: str | Path, image: Image.Image | None = None) -> dict[str, Path]:
    """Write result.json, scene.glb and overlay.png into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"result": out / "result.json", "glb": out / "scene.glb", "overlay": out / "overlay.png"}
    paths["result"].write_text(json.dumps(result_json(rec), indent=1))
    nodes, extra = scene_nodes(rec)
    write_glb(paths["glb"], nodes, extra)
    overlay_image(rec, image).save(paths["overlay"])
    return paths
