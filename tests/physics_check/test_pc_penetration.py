"""Penetration depth and contact counts on scenes with known answers."""

import manifold3d
import numpy as np
import pytest
from pc_helpers import box, replace, sphere

from physics_check import Scene, SceneMesh, check_scene


def pair(report, a, b):
    found = [p for p in report.pairs if {p.a, p.b} == {a, b}]
    assert len(found) == 1, report.pairs
    return found[0]


def test_box_sunk_3cm_reports_30mm(config):
    scene = Scene((box("object:crate", (0.4, 0.3, 0.5), (0.2, 0.15 - 0.03 + 1.0, -2.0), 25.0),),
                  floor_y=1.0)
    report = check_scene(scene, config)
    p = pair(report, "object:crate", "floor")
    assert p.max_depth_mm == pytest.approx(30.0, abs=1.0)
    assert report.max_penetration_mm == pytest.approx(30.0, abs=1.0)
    assert p.penetrating and p.contacts >= 3
    # The intersection with the half-space below the floor: 3 cm x footprint 0.4 x 0.5.
    assert p.intersection_volume_cm3 == pytest.approx(0.03 * 0.4 * 0.5 * 1e6, rel=1e-3)
    assert report.plausible is False  # 30 mm > the 20 mm default threshold
    assert any("floor" in r and "30.0 mm" in r for r in report.reasons)


def test_an_open_mesh_sunk_into_the_floor_and_a_box_gets_depths_and_no_volume(config):
    # a crate without its top and one side (four triangles: the repair cannot close a hole of six
    # edges) 3 cm into the floor and 2 cm into a closed box: manifold3d refuses the open mesh, so
    # the volumes are None; the depths come from the convex parts as for any mesh (a catalogue
    # bed of the rendered scenes crashed the check here)
    crate = box("object:crate", (0.4, 0.3, 0.5), (0.0, 0.15 - 0.03, 0.0))
    centres = np.asarray(crate.vertices)[np.asarray(crate.faces)].mean(axis=1)
    gone = np.flatnonzero((centres[:, 1] > 0.49) | (centres[:, 0] < -0.49))  # top and the -x side
    assert len(gone) == 4
    crate = SceneMesh(crate.name, "object", crate.vertices, np.delete(np.asarray(crate.faces), gone, axis=0),
                      crate.transform)
    other = box("object:other", (0.4, 0.3, 0.5), (0.38, 0.15, 0.0))
    report = check_scene(Scene((crate, other), 0.0), replace(config, simulate=False))
    floor = pair(report, "object:crate", "floor")
    assert floor.max_depth_mm == pytest.approx(30.0, abs=3.0) and floor.intersection_volume_cm3 is None
    boxes = pair(report, "object:crate", "object:other")
    assert boxes.max_depth_mm == pytest.approx(20.0, abs=3.0) and boxes.intersection_volume_cm3 is None
    assert report.plausible is False


def test_box_resting_on_floor_touches_without_penetrating(config):
    report = check_scene(Scene((box("object:crate", (0.4, 0.3, 0.5), (0, 0.15, 0)),), 0.0), config)
    p = pair(report, "object:crate", "floor")
    assert p.max_depth_mm < 0.01 and not p.penetrating and p.contacts >= 3
    assert report.plausible and report.objects_stable and report.sim_warnings == []
    assert report.objects[0].mass_kg == pytest.approx(0.4 * 0.3 * 0.5 * 500.0, rel=1e-3)


def test_two_boxes_overlapping_2cm(config):
    a = box("object:a", (0.5, 0.4, 0.6), (0.0, 0.2, 0.0), 30.0)
    # b is a's twin shifted along a's local x axis by its width minus 2 cm.
    axis = np.array([np.cos(np.radians(30.0)), 0.0, -np.sin(np.radians(30.0))])
    b = box("object:b", (0.5, 0.4, 0.6), np.array([0.0, 0.2, 0.0]) + (0.5 - 0.02) * axis, 30.0)
    report = check_scene(Scene((a, b), 0.0), config)
    p = pair(report, "object:a", "object:b")
    assert p.max_depth_mm == pytest.approx(20.0, abs=1.0)
    assert p.intersection_volume_cm3 == pytest.approx(0.02 * 0.4 * 0.6 * 1e6, rel=1e-3)
    assert pair(report, "object:a", "floor").max_depth_mm < 0.01
    assert report.max_penetration_mm == pytest.approx(20.0, abs=1.0)


def _chair() -> SceneMesh:
    """A watertight chair (manifold union of boxes): seat top at y = 0.475, backrest front face
    at z = -0.2, seat front edge at z = 0.25."""
    pieces = [((0.5, 0.05, 0.5), (0.0, 0.45, 0.0)), ((0.5, 0.55, 0.05), (0.0, 0.725, -0.225))]
    pieces += [((0.05, 0.425, 0.05), (x, 0.2125, z)) for x in (-0.225, 0.225) for z in (-0.225, 0.225)]
    solid = manifold3d.Manifold.batch_boolean(
        [manifold3d.Manifold.cube(size, center=True).translate(c) for size, c in pieces],
        manifold3d.OpType.Add)
    mesh = solid.to_mesh()
    return SceneMesh("object:chair", "object", np.asarray(mesh.vert_properties[:, :3], float),
                     np.asarray(mesh.tri_verts, np.int64))


def test_sphere_in_chair_concavity_is_not_penetrating_unlike_single_hull(config):
    # The ball rests 3 mm above the seat, 3 mm in front of the backrest: inside the chair's
    # convex hull (the hull spans from the backrest top to the seat front) but touching nothing.
    ball = sphere("object:ball", 0.1, (0.0, 0.475 + 0.103, -0.2 + 0.103), subdivisions=3)
    scene = Scene((_chair(), ball), 0.0)
    report = check_scene(scene, replace(config, simulate=False))
    p = pair(report, "object:ball", "object:chair")
    assert p.max_depth_mm < 2.0 and not p.penetrating, p
    assert p.contacts >= 1  # within the 10 mm contact tolerance
    hull = check_scene(scene, replace(config, object_decomposition="hull", simulate=False))
    assert pair(hull, "object:ball", "object:chair").max_depth_mm > 100.0
    chair_info = next(m for m in report.meshes if m.name == "object:chair")
    assert chair_info.parts >= 2 and chair_info.decomposition == "coacd"
    # The parts fill the chair: volume within 10 % of the true mesh.
    assert chair_info.parts_volume_m3 == pytest.approx(chair_info.volume_m3, rel=0.10)


def test_box_on_chair_seat_is_stable_and_supported_by_the_seat(config):
    book = box("object:book", (0.2, 0.06, 0.25), (0.05, 0.475 + 0.03, 0.05), 10.0)
    report = check_scene(Scene((_chair(), book), 0.0), config)
    assert report.objects_stable and report.plausible, report.objects
    assert report.sim_warnings == []
    assert pair(report, "object:book", "object:chair").max_depth_mm < 1.0
    assert all(o.drop_mm < 2.0 and o.tilt_deg < 1.0 for o in report.objects)


def volume_below_plane(vertices: np.ndarray, faces: np.ndarray, y0: float) -> float:
    """Naive reference: volume of a closed mesh below y = y0 by the divergence theorem with the
    field (0, y - y0, 0), which vanishes on the cap: V = sum over the surface clipped to y < y0
    of (y - y0) n_y dA. Each triangle is clipped (Sutherland-Hodgman) and fanned."""
    total = 0.0
    for tri in vertices[faces] - [0.0, y0, 0.0]:
        if tri[:, 1].min() >= 0.0:
            continue
        poly = []
        for a, b in zip(tri, np.roll(tri, -1, axis=0)):
            if a[1] < 0.0:
                poly.append(a)
            if (a[1] < 0.0) != (b[1] < 0.0):
                poly.append(a + (b - a) * (a[1] / (a[1] - b[1])))
        for k in range(1, len(poly) - 1):
            area_y = 0.5 * np.cross(poly[k] - poly[0], poly[k + 1] - poly[0])[1]
            total += area_y * (poly[0][1] + poly[k][1] + poly[k + 1][1]) / 3.0
    return total


def test_volume_below_plane_reference_on_a_box():
    import trimesh

    cube = trimesh.creation.box((1.0, 2.0, 3.0))  # y in [-1, 1]
    assert volume_below_plane(cube.vertices, cube.faces, -0.25) == pytest.approx(0.75 * 3.0)


def test_body_sunk_25mm_into_the_floor(config, anny_lowres):
    from pc_helpers import body_mesh

    body = body_mesh(anny_lowres, lift_m=-0.025)
    report = check_scene(Scene((body,), 0.0), replace(config, simulate=False))
    p = pair(report, "body", "floor")
    assert p.max_depth_mm == pytest.approx(25.0, abs=0.01)
    ref_cm3 = 1e6 * volume_below_plane(body.world_vertices(), np.asarray(body.faces), 0.0)
    assert ref_cm3 > 50.0
    assert p.intersection_volume_cm3 == pytest.approx(ref_cm3, rel=1e-3)
    assert report.support[0].lowest_point_above_floor_mm == pytest.approx(-25.0)
