"""The support, floor and balance terms (holoscene.losses.physics) against slow references."""

import math

import numpy as np
import pytest
import torch
import trimesh

from holoscene.losses import physics as LP


def _mesh(m: trimesh.Trimesh) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.tensor(m.vertices, dtype=torch.float64), torch.tensor(m.faces, dtype=torch.long)


def test_lumped_volumes_sum_to_the_mesh_volume_and_give_its_centre_of_mass():
    # an off-centre, non-symmetric solid: a cone on its side, moved away from the origin
    cone = trimesh.creation.cone(radius=0.3, height=1.2, sections=48)
    cone.apply_transform(trimesh.transformations.rotation_matrix(0.7, [1, 0.2, 0]))
    cone.apply_translation([1.5, -0.4, 2.0])
    v, f = _mesh(cone)
    w = LP.lumped_vertex_volumes(v, f)
    assert float(w.sum()) == pytest.approx(cone.volume, rel=1e-9)
    com = LP.centre_of_mass(v, w).numpy()
    # the vertex mean is far from the cone's centre of mass (its apex is one vertex)
    assert np.linalg.norm(v.mean(0).numpy() - cone.center_mass) > 0.1
    np.testing.assert_allclose(com, cone.center_mass, atol=1e-9)


def test_centre_of_mass_on_a_subsample_of_a_fine_mesh():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    sphere.vertices[:, 1] *= 1.6  # an ellipsoid
    sphere.vertices[sphere.vertices[:, 0] > 0, 0] *= 1.8  # fatter on +x: the centre moves to +x
    v, f = _mesh(sphere)
    w = LP.lumped_vertex_volumes(v, f)
    exact = trimesh.Trimesh(sphere.vertices, sphere.faces).center_mass
    sub = torch.arange(0, len(v), 6)
    assert exact[0] > 0.1
    naive = LP.centre_of_mass(v[sub], w[sub]).numpy()  # an index stride is not a uniform sample
    volumes, counts = LP.sample_weights(v, f, sub)
    assert float(volumes.sum()) == pytest.approx(float(w.sum())) and float(counts.sum()) == len(v)
    approx = LP.centre_of_mass(v[sub], volumes, counts).numpy()
    assert np.linalg.norm(approx - exact) < 0.002 < np.linalg.norm(naive - exact)


def test_lowest_mean_and_below_surface():
    h = torch.tensor([0.05, 0.01, 0.2, 0.011], dtype=torch.float64)
    assert float(LP.lowest_mean(h, 2)) == pytest.approx(0.0105)
    assert float(LP.lowest_mean(h, 10)) == pytest.approx(float(h.mean()))
    depth = torch.tensor([-0.05, -0.002, 0.3], dtype=torch.float64)
    assert float(LP.below_surface(depth, 0.003)) == pytest.approx(0.047**2)
    with pytest.raises(ValueError, match=r"heights must be \(P,\)"):
        LP.below_surface(depth[None])


def test_support_gap_pulls_a_floating_region_down():
    h = torch.tensor([0.04, 0.05, 0.06, 0.30], dtype=torch.float64, requires_grad=True)
    loss = LP.support_gap(h, target_m=0.002, count=3)
    loss.backward()
    assert float(loss.detach()) == pytest.approx((0.05 - 0.002) ** 2)
    # the three lowest points move down together, the raised one not at all
    assert float(h.grad[0]) == pytest.approx(float(h.grad[2])) and float(h.grad[0]) > 0
    assert float(h.grad[3]) == 0.0
    flat = torch.tensor([0.002] * 8 + [0.1], dtype=torch.float64)
    assert float(LP.support_gap(flat, 0.002)) == 0.0  # a flat sole on its target costs nothing


def _balance_reference(com, corners_ccw, margin):
    total = 0.0
    for i, (ax, az) in enumerate(corners_ccw):
        bx, bz = corners_ccw[(i + 1) % len(corners_ccw)]
        ex, ez = bx - ax, bz - az
        inside = (ex * (com[1] - az) - ez * (com[0] - ax)) / math.hypot(ex, ez)
        total += max(margin - inside, 0.0) ** 2
    return total


def test_balance_is_the_hinge_on_the_support_polygon_with_its_gradient():
    # a trapezoid of contacts (counter-clockwise), two inner points and a raised hand
    pts = torch.tensor([[-0.1, -0.1], [0.1, -0.12], [0.12, 0.15], [-0.08, 0.16], [0.0, 0.0], [0.05, 0.05],
                        [0.6, 0.4]], dtype=torch.float64, requires_grad=True)
    heights = torch.tensor([0.0, 0.004, 0.009, 0.001, 0.0, 0.002, 0.5], dtype=torch.float64)
    for com_xz in ([0.11, 0.0], [0.3, -0.2], [0.0, 0.02]):
        com = torch.tensor(com_xz, dtype=torch.float64, requires_grad=True)
        value = LP.balance(com, pts, heights, 0.01, 0.02)
        ref = _balance_reference(com_xz, pts.detach()[:4].tolist(), 0.02)
        assert float(value.detach()) == pytest.approx(ref, rel=1e-10, abs=1e-15)
    assert float(value.detach()) == 0.0  # well inside
    com = torch.tensor([0.3, -0.2], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda c, p: LP.balance(c, p, heights, 0.01, 0.02), (com, pts))
    # moving the body as a whole (the centre of mass and its contacts) changes nothing
    shift = torch.zeros(2, dtype=torch.float64, requires_grad=True)
    LP.balance(com + shift, pts + shift, heights, 0.01, 0.02).backward()
    assert float(shift.grad.abs().max()) < 1e-12


def test_balance_ignores_points_in_the_air_and_falls_back_to_the_pressure():
    feet = torch.tensor([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.15], [-0.1, 0.15], [2.0, 2.0]], dtype=torch.float64)
    heights = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.3], dtype=torch.float64)
    centre = torch.tensor([0.0, 0.025], dtype=torch.float64)
    assert float(LP.balance(centre, feet, heights)) == 0.0
    assert float(LP.balance(centre + torch.tensor([0.2, 0.0], dtype=torch.float64), feet, heights)) == \
        pytest.approx((0.02 + 0.1) ** 2)
    # two contacts only (a line): the distance to their centre of pressure
    two = torch.tensor([0.0, 0.0, 0.5, 0.5, 0.5], dtype=torch.float64)
    cop = LP.centre_of_pressure(feet, two)
    assert float(LP.balance(centre, feet, two)) == pytest.approx(float(((centre - cop) ** 2).sum()))


def test_flat_on_surface_costs_only_points_above_where_a_flat_region_puts_them():
    rest = torch.tensor([0.0, 0.002, 0.006, 0.0])
    # lying flat 1 mm up: every point within the 4 mm slack of its rest height, no cost
    assert float(LP.flat_on_surface(rest + 0.001, rest, 0.004)) == 0.0
    # the toe end tipped 20 mm up: (20 + 6 - 6 - 4 mm)^2 = 16 mm^2 on one point of four
    heights = rest.clone()
    heights[2] += 0.020
    assert float(LP.flat_on_surface(heights, rest, 0.004)) == pytest.approx(0.016 ** 2 / 4, rel=1e-5)
    # points below the surface are not this term's business
    assert float(LP.flat_on_surface(rest - 0.05, rest, 0.004)) == 0.0
    with pytest.raises(ValueError, match="rest_heights"):
        LP.flat_on_surface(heights, rest[:3], 0.004)
