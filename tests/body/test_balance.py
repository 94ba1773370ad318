"""Synthetic bodies stood on both feet over their centre of mass (holoscene.synth.balance)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
import trimesh

import physics_check
from holoscene.outputs import body_part_labels
from holoscene.synth.balance import BalanceConfig, balance_on_floor, com_margin
from holoscene.synth.body import sample_pose
from holoscene.synth.scene import _Poser


def _sheared_box(shear_x: float, lift: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 0.4 x 1.0 x 0.2 m box standing on y = 0 (raised by ``lift``), its top moved ``shear_x``
    along x: a parallelepiped whose centre of mass sits ``shear_x / 2`` along x. Returns the
    vertices, faces and the bottom vertices' ids."""
    box = trimesh.creation.box((0.4, 1.0, 0.2))
    v = np.asarray(box.vertices, dtype=np.float64) + [0.0, 0.5 + lift, 0.0]
    top = v[:, 1] > 0.5 + lift
    v[top, 0] += shear_x
    return v, np.asarray(box.faces), np.flatnonzero(~top)


def test_com_margin_is_the_distance_to_the_nearest_edge_of_the_soles():
    v, f, bottom = _sheared_box(0.0)
    assert com_margin(v, f, bottom, 0.0, 0.01) == pytest.approx(0.1)  # the 0.2 m depth's half
    v, f, bottom = _sheared_box(0.3)  # the centre of mass 0.15 along x: 0.05 from the +x edge
    assert com_margin(v, f, bottom, 0.0, 0.01) == pytest.approx(0.05)
    v, f, bottom = _sheared_box(0.6)  # 0.3 along x: 0.1 outside
    assert com_margin(v, f, bottom, 0.0, 0.01) == pytest.approx(-0.1)
    v, f, bottom = _sheared_box(0.0, lift=0.02)  # the soles 2 cm above the floor: no support
    assert com_margin(v, f, bottom, 0.0, 0.01) == float("-inf")


@pytest.fixture(scope="module")
def dropped(anny_body):
    """A drawn crouching pose put upright in a tilted camera's world, dropped onto the floor by
    its lowest vertex (as the rendered scenes did before the balance)."""
    model = anny_body
    poser = _Poser(model, torch.zeros(model.zero_params(1).shape.shape[1]), 0.2, -0.05)
    pose = sample_pose(model, "crouching", np.random.default_rng(4))
    floor_y = -1.3
    low = poser.world(pose, 0.4)[:, 1].min()
    params = poser.params(pose, 0.4, np.array([0.3, floor_y - low, -3.0]))
    return model, poser, params, floor_y


def _world(model, poser, params) -> np.ndarray:
    with torch.no_grad():
        return model(params).vertices[0].double().numpy() @ poser.rwc.T


def test_a_dropped_crouch_is_stood_on_both_feet_and_the_check_agrees(dropped):
    model, poser, params, floor_y = dropped
    soles, faces = model.region_vertex_ids("soles").numpy(), model.faces.numpy()
    before = com_margin(_world(model, poser, params), faces, soles, floor_y, 0.01)
    assert before < -0.05  # this draw leans 5+ cm off its feet
    out = balance_on_floor(model, params, poser.rwc, floor_y)
    assert out is not None
    v = _world(model, poser, out)
    assert v[:, 1].min() == pytest.approx(floor_y, abs=1e-5)
    assert com_margin(v, faces, soles, floor_y, 0.01) >= 0.03
    # both feet down: each foot's sole has points on the floor
    with torch.no_grad():
        rest = model(model.zero_params(1)).vertices[0, soles, 0].numpy()  # x: across the body
    for side in (rest > rest.mean(), rest <= rest.mean()):
        assert v[soles[side], 1].min() < floor_y + 0.003
    # the pose is the drawn one, moved a little
    assert float((out.body_pose - params.body_pose).pow(2).mean().sqrt()) < 0.2
    assert np.allclose(out.shape.numpy(), params.shape.numpy())
    # the independent judge: physics_check's support polygon from the body's convex parts
    labels, names = body_part_labels(len(v))
    scene = physics_check.Scene((physics_check.SceneMesh("body", "body", v, faces, part_labels=labels,
                                                         part_names=names),), floor_y)
    report = physics_check.check_scene(scene, physics_check.CheckConfig(simulate=False))
    assert report.support[0].com_inside_support_polygon
    assert report.support[0].com_margin_mm > 20.0


def test_a_body_that_cannot_be_balanced_in_the_steps_given_is_refused(dropped):
    model, poser, params, floor_y = dropped
    assert balance_on_floor(model, params, poser.rwc, floor_y, replace(BalanceConfig(), iterations=0)) is None
