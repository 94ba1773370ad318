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


def test_soft_min_bounds_and_below_surface():
    h = torch.tensor([0.05, 0.01, 0.2, 0.011], dtype=torch.float64)
    t = 0.002
    s = float(LP.soft_min(h, t))
    assert 0.01 <= s <= 0.01 + t * math.log(4)
    assert float(LP.soft_min(h[1:2], t)) == pytest.approx(0.01)
    depth = torch.tensor([-0.05, -0.002, 0.3], dtype=torch.float64)
    assert float(LP.below_surface(depth, 0.003)) == pytest.approx(0.047**2)
    with pytest.raises(ValueError, match=r"heights must be \(P,\)"):
        LP.below_surface(depth[None])


def test_support_gap_pulls_a_floating_region_down():
    h = torch.tensor([0.04, 0.05, 0.06], dtype=torch.float64, requires_grad=True)
    loss = LP.support_gap(h, target_m=0.002, temperature_m=0.002)
    loss.backward()
    assert float(loss.detach()) == pytest.approx((float(LP.soft_min(h.detach(), 0.002)) - 0.002) ** 2)
    assert float(h.grad[0]) > 0 and float(h.grad[0]) > 10 * float(h.grad[2])  # the lowest point moves most


def _balance_reference(com, pts, heights, band, t):
    w = [1.0 / (1.0 + math.exp(-(band - h) / t)) for h in heights]
    cop = [sum(wi * p[k] for wi, p in zip(w, pts)) / sum(w) for k in range(2)]
    return (com[0] - cop[0]) ** 2 + (com[1] - cop[1]) ** 2


def test_balance_matches_a_loop_reference_with_its_gradient():
    rng = np.random.default_rng(3)
    pts = torch.tensor(rng.uniform(-0.2, 0.2, (12, 2)), dtype=torch.float64, requires_grad=True)
    heights = torch.tensor(rng.uniform(-0.005, 0.04, 12), dtype=torch.float64, requires_grad=True)
    com = torch.tensor([0.15, -0.1], dtype=torch.float64, requires_grad=True)
    value = LP.balance(com, pts, heights, 0.01, 0.004)
    ref = _balance_reference(com.tolist(), pts.tolist(), heights.tolist(), 0.01, 0.004)
    assert float(value.detach()) == pytest.approx(ref, rel=1e-12)
    assert torch.autograd.gradcheck(lambda c, p, h: LP.balance(c, p, h, 0.01, 0.004), (com, pts, heights))


def test_balance_is_zero_over_the_support_and_ignores_points_in_the_air():
    feet = torch.tensor([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.15], [-0.1, 0.15], [2.0, 2.0]], dtype=torch.float64)
    heights = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.3], dtype=torch.float64)  # the last one is a raised hand
    centre = torch.tensor([0.0, 0.025], dtype=torch.float64)
    assert float(LP.balance(centre, feet, heights)) < 1e-10
    assert float(LP.balance(centre + torch.tensor([0.2, 0.0], dtype=torch.float64), feet, heights)) == \
        pytest.approx(0.04, rel=1e-6)
