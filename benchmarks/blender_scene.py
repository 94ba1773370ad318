"""Render one scene description of ``benchmarks/render_scenes.py`` with Cycles on the CPU.

    blender --background --factory-startup --python benchmarks/blender_scene.py -- DIR/<id>/scene.json

Reads the JSON (Blender's frame: z up, metres; every transform given as a 4 x 4 matrix, so
this script makes no frame decisions), builds the room boxes with procedural materials (wood,
tiles or carpet floors; plaster or paint walls; painted trim, a door leaf, metal), imports the
furniture OBJ models with their own materials, builds the people from their OBJ files (one
``usemtl`` group per clothing part: skin, hair, shirt, trousers, shoes), lights the room
(ceiling area lamps, a sun and a sky through the window, a weak fill light at the camera) and
writes beside the JSON:

- ``image.png``: the render (8-bit sRGB, Filmic);
- ``index.u16``: the object-index pass, (H, W) little-endian uint16, top row first (furniture
  1.., people 100.., room 0).

Blender's bundled Python has no numpy here (Debian's Blender uses the system Python), so this
script uses none.

Runs inside Blender's Python (bpy); imports nothing from holoscene.
"""

from __future__ import annotations

import array
import json
import math
import sys
from pathlib import Path

import bpy
from mathutils import Matrix, Vector


def _args() -> Path:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    if len(argv) != 1:
        raise SystemExit("usage: blender --background --python blender_scene.py -- scene.json")
    return Path(argv[0])


# ---------------------------------------------------------------- materials

def _principled(name: str, colour, roughness: float = 0.5, metallic: float = 0.0):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["Metallic"].default_value = metallic
    return mat, bsdf


def _object_coords(mat, scale: float):
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    coord = nodes.new("ShaderNodeTexCoord")
    mapping = nodes.new("ShaderNodeMapping")
    mapping.inputs["Scale"].default_value = (scale, scale, scale)
    links.new(coord.outputs["Object"], mapping.inputs["Vector"])
    return mapping.outputs["Vector"]


def _bump(mat, bsdf, height_socket, strength: float) -> None:
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bump = nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = strength
    links.new(height_socket, bump.inputs["Height"])
    links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])


def _shade(colour, factor: float):
    return tuple(max(0.0, min(1.0, c * factor)) for c in colour)


def _mottled(mat, bsdf, colour, scale: float, detail: float, low: float, high: float):
    """Base colour mottled by a noise texture in object coordinates, from ``colour * low`` to
    ``colour * high``; returns the noise node (its ``Fac`` drives the caller's bump)."""
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    noise = nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = scale
    noise.inputs["Detail"].default_value = detail
    links.new(_object_coords(mat, 1.0), noise.inputs["Vector"])
    ramp = nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (*_shade(colour, low), 1)
    ramp.color_ramp.elements[1].color = (*_shade(colour, high), 1)
    links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    return noise


def floor_material(look: dict):
    colour = tuple(look["floor_colour"])
    kind = look["floor"]
    mat, bsdf = _principled(f"floor_{kind}", colour, 0.45)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    if kind == "carpet":
        bsdf.inputs["Roughness"].default_value = 1.0
        noise = _mottled(mat, bsdf, colour, 400.0, 4.0, 0.8, 1.1)
        _bump(mat, bsdf, noise.outputs["Fac"], 0.3)
        return mat
    brick = nodes.new("ShaderNodeTexBrick")
    vec = _object_coords(mat, 1.0)
    links.new(vec, brick.inputs["Vector"])
    if kind == "wood":  # planks: long bricks, a thin dark joint, grain from a wave texture
        brick.offset, brick.squash = 0.37, 1.0
        brick.inputs["Brick Width"].default_value = 1.2
        brick.inputs["Row Height"].default_value = 0.14
        brick.inputs["Mortar Size"].default_value = 0.002
        brick.inputs["Color1"].default_value = (*_shade(colour, 0.85), 1)
        brick.inputs["Color2"].default_value = (*_shade(colour, 1.15), 1)
        brick.inputs["Mortar"].default_value = (*_shade(colour, 0.35), 1)
        wave = nodes.new("ShaderNodeTexWave")
        wave.inputs["Scale"].default_value = 3.0
        wave.inputs["Distortion"].default_value = 6.0
        wave.inputs["Detail"].default_value = 3.0
        links.new(vec, wave.inputs["Vector"])
        mix = nodes.new("ShaderNodeMixRGB")
        mix.blend_type = "MULTIPLY"
        mix.inputs["Fac"].default_value = 0.35
        links.new(brick.outputs["Color"], mix.inputs["Color1"])
        links.new(wave.outputs["Color"], mix.inputs["Color2"])
        links.new(mix.outputs["Color"], bsdf.inputs["Base Color"])
        bsdf.inputs["Roughness"].default_value = 0.35
    else:  # tiles: square, grey grout
        size = look["tile_size"]
        brick.offset = 0.0
        brick.inputs["Brick Width"].default_value = size
        brick.inputs["Row Height"].default_value = size
        brick.inputs["Mortar Size"].default_value = 0.004
        brick.inputs["Color1"].default_value = (*_shade(colour, 0.95), 1)
        brick.inputs["Color2"].default_value = (*_shade(colour, 1.05), 1)
        brick.inputs["Mortar"].default_value = (0.35, 0.35, 0.33, 1)
        links.new(brick.outputs["Color"], bsdf.inputs["Base Color"])
        bsdf.inputs["Roughness"].default_value = 0.2
    _bump(mat, bsdf, brick.outputs["Fac"], 0.2)
    return mat


def wall_material(look: dict, name: str = "wall", colour=None):
    colour = tuple(colour or look["wall_colour"])
    mat, bsdf = _principled(name, colour, 0.8 if look["wall"] == "plaster" else 0.55)
    noise = _mottled(mat, bsdf, colour, 60.0 if look["wall"] == "plaster" else 8.0, 8.0, 0.93, 1.04)
    _bump(mat, bsdf, noise.outputs["Fac"], 0.15 if look["wall"] == "plaster" else 0.02)
    return mat


def room_materials(look: dict) -> dict:
    ceiling = wall_material({**look, "wall": "plaster"}, "ceiling", (0.85, 0.85, 0.83))
    return {"floor": floor_material(look), "wall": wall_material(look), "ceiling": ceiling,
            "trim": _principled("trim", tuple(look["trim_colour"]), 0.3)[0],
            "door": _principled("door", tuple(look["door_colour"]), 0.4)[0],
            "metal": _principled("metal", (0.7, 0.7, 0.68), 0.25, 1.0)[0]}


# ---------------------------------------------------------------- geometry

_CUBE_V = [(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
_CUBE_F = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]


def add_box(name: str, matrix, material) -> None:
    """A box: the unit cube under ``matrix``, baked into the vertices (object coordinates are
    then world metres, which the procedural textures use)."""
    m = Matrix(matrix)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(m @ _vec(v)) for v in _CUBE_V], [], _CUBE_F)
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)


def _vec(v):
    return Vector(v)


def import_furniture(entry: dict) -> None:
    before = set(bpy.data.objects)
    bpy.ops.wm.obj_import(filepath=entry["obj"], forward_axis="Y", up_axis="Z")  # no axis change
    m = Matrix(entry["matrix"])
    for obj in set(bpy.data.objects) - before:
        if obj.type != "MESH":
            continue
        obj.data.transform(m @ obj.matrix_world)
        obj.matrix_world = Matrix.Identity(4)
        obj.pass_index = entry["pass_index"]
        for slot in obj.material_slots:  # SH3D's OBJ materials: keep their colours and textures
            if slot.material is not None and slot.material.use_nodes:
                _drop_missing_textures(slot.material)
                bsdf = slot.material.node_tree.nodes.get("Principled BSDF")
                if bsdf is not None:
                    bsdf.inputs["Specular"].default_value = min(bsdf.inputs["Specular"].default_value, 0.5)


def _drop_missing_textures(mat) -> None:
    """Remove image textures whose file is absent (some models name a path on their author's
    disk): the material keeps its MTL colour instead of Blender's magenta."""
    import os

    for node in list(mat.node_tree.nodes):
        if node.type == "TEX_IMAGE":
            image = node.image
            if image is None or not os.path.exists(bpy.path.abspath(image.filepath)):
                mat.node_tree.nodes.remove(node)


def read_obj(path: Path) -> tuple[list, list, list]:
    verts, faces, groups, current = [], [], [], "skin"
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            verts.append(tuple(float(x) for x in line.split()[1:4]))
        elif line.startswith("usemtl"):
            current = line.split()[1]
        elif line.startswith("f "):
            faces.append(tuple(int(x.split("/")[0]) - 1 for x in line.split()[1:]))
            groups.append(current)
    return verts, faces, groups


def add_person(entry: dict, folder: Path) -> None:
    verts, faces, groups = read_obj(folder / entry["obj"])
    names = ["skin", "hair", "shirt", "trousers", "shoes"]
    mesh = bpy.data.meshes.new(entry["obj"])
    mesh.from_pydata(verts, [], faces)
    rough = {"skin": 0.45, "hair": 0.6, "shirt": 0.8, "trousers": 0.75, "shoes": 0.4}
    for n in names:
        mat, bsdf = _principled(f"{entry['obj']}_{n}", tuple(entry["colours"][n]), rough[n])
        if n == "skin":
            bsdf.inputs["Subsurface"].default_value = 0.0
        mesh.materials.append(mat)
    index = {n: i for i, n in enumerate(names)}
    for poly, g in zip(mesh.polygons, groups):
        poly.material_index = index[g]
        poly.use_smooth = True
    obj = bpy.data.objects.new(entry["obj"], mesh)
    obj.pass_index = entry["pass_index"]
    bpy.context.scene.collection.objects.link(obj)


# ---------------------------------------------------------------- lights, camera, render

def add_lights(desc: dict) -> None:
    look = desc["look"]
    for i, light in enumerate(desc["ceiling_lights"]):
        data = bpy.data.lights.new(f"ceiling_{i}", "POINT")  # a pendant lamp 40 cm under the ceiling
        data.energy = look["lamp_power"]
        data.shadow_soft_size = 0.15
        data.color = tuple(look["lamp_colour"])
        obj = bpy.data.objects.new(f"ceiling_{i}", data)
        obj.location = (light["location"][0], light["location"][1], light["location"][2] - 0.4)
        bpy.context.scene.collection.objects.link(obj)
    # the sun comes in through the window: from outside, along the window's inward normal, downward
    n = desc["window_normal"]
    sun = look["sun"]
    c, s = math.cos(sun["azimuth"]), math.sin(sun["azimuth"])
    horiz = Vector((c * n[0] - s * n[1], s * n[0] + c * n[1], 0.0))
    direction = horiz * math.cos(sun["elevation"]) - Vector((0.0, 0.0, 1.0)) * math.sin(sun["elevation"])
    data = bpy.data.lights.new("sun", "SUN")
    data.energy = sun["strength"]
    data.angle = math.radians(2.0)
    obj = bpy.data.objects.new("sun", data)
    obj.rotation_euler = _vec(-direction).to_track_quat("Z", "Y").to_euler()
    bpy.context.scene.collection.objects.link(obj)
    fill = bpy.data.lights.new("fill", "POINT")
    fill.energy = 25.0
    fill.shadow_soft_size = 0.5
    obj = bpy.data.objects.new("fill", fill)
    cam = Matrix(desc["camera"]["matrix"])
    obj.location = cam @ _vec((0.0, 0.3, 0.2))
    bpy.context.scene.collection.objects.link(obj)
    world = bpy.data.worlds.new("sky")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (0.55, 0.7, 0.95, 1.0)
    bg.inputs["Strength"].default_value = look["sky_strength"]
    bpy.context.scene.world = world


def add_camera(desc: dict) -> None:
    cam = desc["camera"]
    data = bpy.data.cameras.new("camera")
    data.sensor_fit = "HORIZONTAL"
    data.sensor_width = cam["sensor_width_mm"]
    data.lens = cam["lens_mm"]
    data.clip_start = 0.05
    data.clip_end = 50.0
    obj = bpy.data.objects.new("camera", data)
    obj.matrix_world = Matrix(cam["matrix"])
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.scene.camera = obj


def configure_render(desc: dict, folder: Path) -> None:
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = desc["samples"]
    cy.use_adaptive_sampling = True
    cy.adaptive_threshold = 0.05
    cy.seed = desc["seed"]
    cy.max_bounces, cy.diffuse_bounces, cy.glossy_bounces = 4, 2, 2
    cy.transmission_bounces, cy.transparent_max_bounces = 4, 4
    cy.sample_clamp_indirect = 1.0  # fewer fireflies on the floor at a few samples
    cy.caustics_reflective = cy.caustics_refractive = False
    cy.blur_glossy = 1.0
    cy.use_denoising = False  # Debian's Blender has no OpenImageDenoise (checked at run time below)
    try:
        import _cycles

        if getattr(_cycles, "with_openimagedenoise", False):
            cy.use_denoising, cy.denoiser = True, "OPENIMAGEDENOISE"
    except ImportError:
        pass
    cy.filter_width = 1.5
    w, h = desc["image_size"]
    scene.render.resolution_x, scene.render.resolution_y = w, h
    scene.render.resolution_percentage = 100
    scene.render.threads_mode = "FIXED"
    scene.render.threads = 2
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.filepath = str(folder / desc["outputs"]["image"])
    scene.view_settings.view_transform = "Filmic"
    scene.view_settings.look = "Medium Contrast"
    scene.view_settings.exposure = 0.3
    layer = bpy.context.view_layer
    layer.use_pass_object_index = True
    scene.use_nodes = True
    tree = scene.node_tree
    for node in list(tree.nodes):
        tree.nodes.remove(node)
    layers = tree.nodes.new("CompositorNodeRLayers")
    composite = tree.nodes.new("CompositorNodeComposite")
    index = tree.nodes.new("CompositorNodeOutputFile")  # linear float EXR: the raw indices
    index.base_path = str(folder)
    index.format.file_format = "OPEN_EXR"
    index.format.color_depth = "32"
    index.file_slots[0].path = "index_pass_"
    tree.links.new(layers.outputs["Image"], composite.inputs["Image"])
    tree.links.new(layers.outputs["IndexOB"], index.inputs[0])


def main() -> None:
    path = _args()
    desc = json.loads(path.read_text())
    folder = path.parent
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mats = room_materials(desc["look"])
    for box in desc["boxes"]:
        add_box(box["name"], box["matrix"], mats[box["material"]])
    for entry in desc["furniture"]:
        import_furniture(entry)
    for entry in desc["people"]:
        add_person(entry, folder)
    add_lights(desc)
    add_camera(desc)
    configure_render(desc, folder)
    bpy.ops.render.render(write_still=True)
    exr = folder / f"index_pass_{bpy.context.scene.frame_current:04d}.exr"
    viewer = bpy.data.images.load(str(exr))
    w, h = viewer.size
    pixels = array.array("f", bytes(4 * w * h * 4))
    viewer.pixels.foreach_get(pixels)
    rows = []
    for y in range(h - 1, -1, -1):  # Blender's first row is the bottom one
        rows.extend(round(v) for v in pixels[4 * w * y:4 * w * (y + 1):4])
    (folder / desc["outputs"]["index"]).write_bytes(array.array("H", rows).tobytes())
    exr.unlink()


main()
