"""Body support and object stability on scenes with known answers."""

import numpy as np
import pytest
from pc_helpers import body_mesh, box, replace

from physics_check import CoacdConfig, Scene, SceneMesh, check_scene


def test_body_standing_on_floor_is_supported(config, anny_lowres):
    report = check_scene(Scene((body_mesh(anny_lowres),), 0.0), config)
    s = report.support[0]
    assert report.body_supported and s.supported, report.reasons
    assert s.lowest_point_above_floor_mm == pytest.approx(0.0, abs=1e-6)
    assert s.com_inside_support_polygon and s.com_margin_mm > 10.0
    assert s.supporters == ["floor"] and s.support_polygon_area_m2 > 0.02
    # The rest pose stands on toes and mid-feet (heels 13 mm up): it rocks a little in 0.5 s.
    assert abs(s.sim_com_drop_mm) < 10.0 and s.sim_tilt_deg < 5.0
    feet = {(c.part, c.other) for c in report.part_contacts}
    assert {("foot.L", "floor"), ("foot.R", "floor")} <= feet
    assert all(c.part.startswith(("foot", "shin")) for c in report.part_contacts)
    assert report.plausible and report.sim_warnings == []
    info = report.meshes[0]
    assert info.decomposition == "part_hulls" and info.parts >= 28
    # Overlapping hulls hold more volume than the body; the mass still comes from the mesh.
    assert info.parts_volume_m3 > info.volume_m3
    assert s.mass_kg == pytest.approx(1000.0 * info.volume_m3, rel=1e-3)


def test_body_20cm_above_floor_is_not_supported(config, anny_lowres):
    report = check_scene(Scene((body_mesh(anny_lowres, lift_m=0.2),), 0.0), config)
    s = report.support[0]
    assert not report.body_supported and not report.plausible
    assert s.support_points == 0 and not s.com_inside_support_polygon
    assert s.lowest_point_above_floor_mm == pytest.approx(200.0, abs=1e-6)
    # Free fall lands it after about 0.2 s: its centre of mass drops the whole 20 cm.
    assert s.sim_com_drop_mm == pytest.approx(200.0, abs=15.0)
    assert any("no support" in r for r in report.reasons)


def test_body_leaning_out_of_its_feet_polygon_is_not_supported(config, anny_lowres):
    v, f, labels, names = anny_lowres
    # Tilt the whole body 25 degrees forward about its heels: its centre of mass leaves the
    # polygon of the contacts (only the heel edges still touch).
    a = np.radians(25.0)
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    pivot = np.array([0.0, 0.0, v[:, 2].min()])
    tilted = (v - pivot) @ rot.T + pivot
    tilted[:, 1] -= tilted[:, 1].min()
    mesh = body_mesh((tilted, f, labels, names))
    report = check_scene(Scene((mesh,), 0.0), config)
    s = report.support[0]
    assert not s.com_inside_support_polygon and not report.body_supported
    assert s.com_margin_mm < -100.0


def test_body_without_labels_uses_coacd_and_names_no_parts(config, anny_lowres):
    # A coarse, quick coacd: this test is about the code path, the benchmark about fidelity.
    quick = CoacdConfig(threshold=0.1, mcts_iterations=20, mcts_nodes=5, resolution=500,
                        max_input_faces=1500)
    fast = replace(config, simulate=False, body_coacd=quick)
    report = check_scene(Scene((body_mesh(anny_lowres, labelled=False),), 0.0), fast)
    assert report.meshes[0].decomposition == "coacd" and report.meshes[0].parts >= 5
    assert {c.part for c in report.part_contacts} == {"body"}
    assert report.support[0].com_inside_support_polygon


def _stool_under(anny_sitting):
    """A box whose top touches the lowest thigh/pelvis vertex, ending 2 cm behind the calves."""
    v, _, labels, names = anny_sitting
    part = np.array(names)[labels]
    seat = v[np.isin(part, ["thigh.L", "thigh.R", "pelvis"])]
    legs = v[np.isin(part, ["shin.L", "shin.R", "foot.L", "foot.R"])]
    top, z0, z1 = seat[:, 1].min(), seat[:, 2].min() - 0.05, legs[:, 2].min() - 0.02
    return box("object:stool", (0.5, top, z1 - z0), (0.0, top / 2, (z0 + z1) / 2))


def test_body_sitting_on_a_stool_is_supported_by_it_and_the_floor(config, anny_sitting):
    body = body_mesh(anny_sitting)
    report = check_scene(Scene((body, _stool_under(anny_sitting)), 0.0), config)
    s = report.support[0]
    assert report.plausible and s.supported, report.reasons
    assert s.supporters == ["floor", "object:stool"] and s.com_margin_mm > 30.0
    assert report.max_penetration_mm < 2.0
    touching = {(c.part, c.other) for c in report.part_contacts}
    assert {("pelvis", "object:stool"), ("foot.L", "floor"), ("foot.R", "floor")} <= touching
    # Without the stool the same body has only its feet under it, far in front of its centre
    # of mass: not supported.
    alone = check_scene(Scene((body,), 0.0), config).support[0]
    assert not alone.supported and alone.com_margin_mm < -100.0 and alone.supporters == ["floor"]


def test_resting_box_and_stable_stack(config):
    scene = Scene((box("object:low", (0.6, 0.4, 0.6), (0, 0.2, 0)),
                   box("object:top", (0.3, 0.3, 0.3), (0.1, 0.4 + 0.15, 0.0), 20.0)), 0.0)
    report = check_scene(scene, config)
    assert report.objects_stable and report.plausible and report.sim_warnings == []
    assert all(o.tilt_deg < 0.5 and abs(o.drop_mm) < 2.0 for o in report.objects)


def test_stack_overhanging_its_support_topples(config):
    # The top box's centre is 5 cm beyond the lower box's edge.
    scene = Scene((box("object:low", (0.4, 0.4, 0.4), (0, 0.2, 0)),
                   box("object:top", (0.3, 0.3, 0.3), (0.25, 0.4 + 0.15, 0.0))), 0.0)
    report = check_scene(scene, config)
    top = next(o for o in report.objects if o.name == "object:top")
    low = next(o for o in report.objects if o.name == "object:low")
    assert not top.stable and top.tilt_deg > 20.0 and top.drop_mm > 50.0
    assert low.tilt_deg < 5.0
    assert not report.objects_stable and not report.plausible
    assert any("object:top is unstable" in r for r in report.reasons)


def test_tall_thin_object_leaning_on_its_edge_falls(config):
    # A 1 m pole tilted 15 degrees, standing on one bottom edge.
    pole = box("object:pole", (0.08, 1.0, 0.08), (0.0, 0.0, 0.0), roll_deg=15.0)
    lowest = pole.world_vertices()[:, 1].min()
    pole.transform[1, 3] -= lowest
    report = check_scene(Scene((pole,), 0.0), config)
    o = report.objects[0]
    assert not o.stable and o.tilt_deg > 30.0
    upright = box("object:pole", (0.08, 1.0, 0.08), (0.0, 0.5, 0.0))
    assert check_scene(Scene((upright,), 0.0), config).objects[0].stable


def test_object_thrown_out_of_a_deep_penetration_is_not_at_rest(config):
    # Half buried (20 cm), the box is pushed up out of the floor: it rises (no drop) 20 cm.
    report = check_scene(Scene((box("object:a", (0.4, 0.4, 0.4), (0, 0.0, 0)),), 0.0), config)
    o = report.objects[0]
    assert o.drop_mm == pytest.approx(-200.0, abs=5.0) and not o.stable
    assert any("moved 200 mm" in r for r in report.reasons)


def test_two_people_are_checked_separately_and_against_each_other(config, anny_lowres):
    v, f, labels, names = anny_lowres
    width = v[:, 0].max() - v[:, 0].min()  # arms out: about 1.04 m
    a = body_mesh(anny_lowres)
    b = SceneMesh("body:2", "body", v + [width - 0.03, 0.0, 0.0], f, part_labels=labels,
                  part_names=names)
    report = check_scene(Scene((a, b), 0.0), replace(config, simulate=False))
    assert [s.body for s in report.support] == ["body", "body:2"]
    assert all(s.com_inside_support_polygon for s in report.support)
    hands = next(p for p in report.pairs if {p.a, p.b} == {"body", "body:2"})
    assert hands.max_depth_mm == pytest.approx(30.0, abs=3.0)  # fingertips 3 cm into each other
    assert {c.part for c in report.part_contacts if c.other in ("body", "body:2")} == {
        "hand.L", "hand.R"}


def test_a_negative_drop_is_worded_as_a_rise():
    from physics_check.check import judge
    from physics_check.config import CheckConfig
    from physics_check.report import ObjectStability, SupportReport

    body = SupportReport(body="body", mass_kg=70.0, lowest_point_above_floor_mm=1.0, com=[0.0, 0.9, 0.0],
                         support_points=6, support_polygon_area_m2=0.05, com_inside_support_polygon=True,
                         com_margin_mm=30.0, supporters=["floor"], sim_com_drop_mm=-61.4, sim_tilt_deg=12.5,
                         supported=False)
    chair = ObjectStability(name="object:0_chair", mass_kg=5.0, displacement_mm=140.0, drop_mm=-8.25,
                            tilt_deg=2.0, stable=False)
    report = judge([], [body], [chair], [], CheckConfig(), 0.0)
    assert report.reasons == ["body falls: centre of mass rises 61 mm, tilts 12.5 deg in 0.5 s",
                              "object:0_chair is unstable: tilt 2.0 deg, rise 8.2 mm, moved 140 mm in 1 s"]


def test_support_polygon_is_the_outline_of_what_rests_on_the_floor(config):
    # A 0.6 x 0.4 m slab lying flat on the floor: it is held up by its whole underside, so the
    # polygon is its footprint (0.24 m^2), not the patch around MuJoCo's few plane contacts.
    unit = box("slab", (0.6, 0.1, 0.4), (0.1, 0.05, -0.2))
    slab = SceneMesh("body", "body", unit.vertices, unit.faces, unit.transform)
    report = check_scene(Scene((slab,), 0.0), replace(config, simulate=False, body_decomposition="hull"))
    s = report.support[0]
    assert s.supporters == ["floor"]
    assert s.support_polygon_area_m2 == pytest.approx(0.24, rel=1e-3)
    assert s.com_margin_mm == pytest.approx(200.0, abs=1.0)  # half the short side


def test_support_polygon_is_the_outline_of_what_rests_on_an_object(config):
    # The slab on a 1 x 0.7 m table top 0.75 m high: held up by its underside over the top.
    table = box("object:table", (1.0, 0.75, 0.7), (0.0, 0.375, 0.0))
    unit = box("slab", (0.6, 0.1, 0.4), (0.1, 0.755 + 0.05, -0.1))
    slab = SceneMesh("body", "body", unit.vertices, unit.faces, unit.transform)
    report = check_scene(Scene((table, slab), 0.0), replace(config, simulate=False, body_decomposition="hull",
                                                            object_decomposition="hull"))
    s = report.support[0]
    assert s.supporters == ["object:table"]
    assert s.support_polygon_area_m2 == pytest.approx(0.24, rel=1e-3)
    assert s.com_margin_mm == pytest.approx(200.0, abs=1.0)
