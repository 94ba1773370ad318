"""Convex decomposition: the coacd cache, template reuse under box transforms, part hulls."""

import numpy as np
import pytest
import trimesh
from pc_helpers import UNIT_BOX, box_transform, replace

from physics_check import CheckConfig, Scene, SceneMesh, check_scene
from physics_check.body_parts import ANNY_PART_ANCHORS, BODY_PARTS, bone_parts
from physics_check.decompose import (
    CoacdConfig,
    coacd_decomposition,
    default_cache_dir,
    hull_volume,
    make_watertight,
    part_hulls,
)


def l_shape() -> trimesh.Trimesh:
    """A watertight L (two boxes unioned): concave, so coacd must split it."""
    a = trimesh.creation.box((1.0, 0.2, 1.0))
    b = trimesh.creation.box((0.2, 1.0, 1.0))
    b.apply_translation([-0.4, 0.6, 0.0])
    return trimesh.boolean.union([a, b], engine="manifold")


def test_coacd_cache_hits_and_returns_the_same_parts(tmp_path):
    mesh = l_shape()
    cfg = CoacdConfig()
    first = coacd_decomposition(mesh.vertices, mesh.faces, cfg, tmp_path)
    second = coacd_decomposition(mesh.vertices, mesh.faces, cfg, tmp_path)
    assert not first.cached and second.cached and len(list(tmp_path.glob("*.npz"))) == 1
    assert len(first.parts) >= 2
    for a, b in zip(first.parts, second.parts):
        np.testing.assert_array_equal(a, b)
    # The parts fill the L: volume within 2 %, and each part is convex (its own hull).
    assert sum(hull_volume(p) for p in first.parts) == pytest.approx(mesh.volume, rel=0.02)
    # The same mesh read back from a GLB (float32 vertices) hits the same entry.
    third = coacd_decomposition(mesh.vertices.astype(np.float32), mesh.faces, cfg, tmp_path)
    assert third.cached
    # Other parameters, other key.
    coacd_decomposition(mesh.vertices, mesh.faces, CoacdConfig(threshold=0.1), tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 2


def test_one_template_decomposition_serves_every_box_size(tmp_path):
    cfg = replace(CheckConfig(cache_dir=str(tmp_path)), simulate=False)
    template = l_shape()
    meshes = []
    for k, size in enumerate([(0.5, 0.8, 0.4), (1.2, 0.3, 0.9), (0.2, 0.2, 0.2)]):
        t = np.diag([*size, 1.0])
        t[:3, 3] = [3.0 * k, 1.0, 0.0]
        meshes.append(SceneMesh(f"object:l{k}", "object", template.vertices, template.faces, t))
    report = check_scene(Scene(tuple(meshes), 0.0), cfg)
    assert len(list(tmp_path.glob("*.npz"))) == 1
    assert [m.cached for m in report.meshes] == [False, True, True]
    for m, size in zip(report.meshes, [(0.5, 0.8, 0.4), (1.2, 0.3, 0.9), (0.2, 0.2, 0.2)]):
        # Volumes scale with the box: the scaled parts still fill the scaled mesh.
        assert m.parts_volume_m3 == pytest.approx(template.volume * np.prod(size), rel=0.02)


def test_default_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("PHYSICS_CHECK_CACHE_DIR", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("PHYSICS_CHECK_CACHE_DIR")
    assert default_cache_dir().parts[-3:] == (".cache", "holoscene", "coacd")


def test_open_mesh_is_made_watertight_first():
    mesh = UNIT_BOX.copy()
    v, f = mesh.vertices, mesh.faces[:-1]  # one triangle missing
    assert not trimesh.Trimesh(v, f).is_watertight
    v2, f2, watertight = make_watertight(v, f)
    assert watertight and trimesh.Trimesh(v2, f2).volume == pytest.approx(1.0)


def test_part_hulls_cover_each_part_and_meet_at_the_seams():
    # A 3 x 1 x 1 bar (vertices every 0.375 m along x) labelled in three blocks by x: the hulls
    # must meet exactly at the seam midpoints (x = -0.5625, 0.5625), no gap and no overlap.
    bar = trimesh.creation.box((3.0, 1.0, 1.0))
    bar = bar.subdivide().subdivide().subdivide()
    labels = np.digitize(bar.vertices[:, 0], [-0.5, 0.5]).astype(np.int64)
    d = part_hulls(bar.vertices, bar.faces, labels, ("a", "b", "c"), 1e-9)
    assert d.labels == ("a", "b", "c")
    spans = [(p[:, 0].min(), p[:, 0].max()) for p in d.parts]
    np.testing.assert_allclose(spans, [(-1.5, -0.5625), (-0.5625, 0.5625), (0.5625, 1.5)],
                               atol=1e-12)
    assert sum(hull_volume(p) for p in d.parts) == pytest.approx(3.0, abs=1e-9)


def test_bone_parts_follow_the_parent_chain():
    names = ["root", "spine05", "spine04", "upperleg01.L", "upperleg02.L", "lowerleg01.L",
             "toe1-1.L", "foot.L"]
    parents = [-1, 0, 1, 0, 3, 4, 7, 5]
    parts = bone_parts(names, parents, ANNY_PART_ANCHORS)
    got = [BODY_PARTS[i] for i in parts]
    assert got == ["pelvis", "pelvis", "abdomen", "thigh.L", "thigh.L", "shin.L", "foot.L",
                   "foot.L"]
    with pytest.raises(ValueError, match="no ancestor"):
        bone_parts(["x"], [-1], ANNY_PART_ANCHORS)


def test_anny_labels_cover_the_16_parts(anny_lowres):
    v, _, labels, names = anny_lowres
    assert labels.shape == (len(v),) and set(names) == set(BODY_PARTS)
    used = {names[i] for i in np.unique(labels)}
    assert used == set(BODY_PARTS)
    # Feet are the lowest vertices, the head the highest.
    assert names[labels[np.argmin(v[:, 1])]].startswith("foot")
    assert names[labels[np.argmax(v[:, 1])]] == "head"
    # Left is +x in Anny's frame.
    assert v[np.array([names[i] == "hand.L" for i in labels]), 0].mean() > 0.3


def test_a_closed_mesh_asked_for_as_a_shell_keeps_its_outer_surface(config):
    # object_decomposition="shell_hulls": a closed 0.4 x 0.3 x 0.5 box sunk 3 cm into the floor
    # and 2 cm into a second box; the shell's outer surface is the box's own, so the depths are
    # the true ones, and its parts hold a 10 mm shell's volume, not the box's
    sunk = SceneMesh("object:a", "object", UNIT_BOX.vertices, UNIT_BOX.faces,
                     box_transform((0.4, 0.3, 0.5), (0.0, 0.12, 0.0)))
    other = SceneMesh("object:b", "object", UNIT_BOX.vertices, UNIT_BOX.faces,
                      box_transform((0.4, 0.3, 0.5), (0.38, 0.15, 0.0)))
    shell = replace(config, object_decomposition="shell_hulls", simulate=False, shell_parts=24)
    report = check_scene(Scene((sunk, other), 0.0), shell)
    assert [m.decomposition for m in report.meshes] == ["shell_hulls", "shell_hulls"]
    assert all(m.watertight for m in report.meshes)  # closed, decomposed as a shell on request
    depth = {frozenset((p.a, p.b)): p.max_depth_mm for p in report.pairs}
    assert depth[frozenset(("object:a", "floor"))] == pytest.approx(30.0, abs=1.0)
    assert depth[frozenset(("object:a", "object:b"))] == pytest.approx(20.0, abs=1.0)
    area = 2 * (0.4 * 0.3 + 0.4 * 0.5 + 0.3 * 0.5)
    assert 0.6 * area * 0.010 < report.meshes[0].parts_volume_m3 < 1.6 * area * 0.010


def test_open_bowl_is_decomposed_as_a_shell_quickly(config):
    # A hemisphere bowl (open top) resting on the floor: coacd would remesh it for minutes.
    s = trimesh.creation.icosphere(3, 0.2)
    bowl = trimesh.Trimesh(s.vertices, s.faces[s.triangles_center[:, 1] < 0.0])
    bowl.remove_unreferenced_vertices()
    assert not bowl.is_watertight
    mesh = SceneMesh("object:bowl", "object", bowl.vertices + [0.0, 0.2, 0.0], bowl.faces)
    report = check_scene(Scene((mesh,), 0.0), replace(config, shell_thickness_mm=10.0))
    info = report.meshes[0]
    assert info.decomposition == "shell_hulls" and not info.watertight and info.parts == 48
    assert info.seconds < 1.0
    # The outer surface stays put: it touches the floor without penetrating it.
    floor = next(p for p in report.pairs if p.b == "floor")
    assert floor.max_depth_mm < 0.5 and floor.contacts >= 1
    # Shell volume: about area x thickness (curved patches add a little between chord and arc).
    area = 2 * np.pi * 0.2**2
    assert area * 0.010 < info.parts_volume_m3 < 1.6 * area * 0.010
    # It may rock on its faceted bottom, but it neither sinks nor raises MuJoCo warnings.
    assert abs(report.objects[0].drop_mm) < 5.0 and report.sim_warnings == []
