"""The Anny backend against Anny's own forward pass, and its frame conventions."""

import numpy as np
import pytest
import torch

from holoscene.body.anny_model import PHENOTYPES
from holoscene.body.keypoints import INDEX
from holoscene.body.model import axis_angle_to_matrix


def test_axis_angle_matches_reference_and_is_smooth_at_zero():
    import roma

    v = torch.tensor([[0.3, -0.2, 0.9], [1e-5, 0.0, 0.0], [0.0, 0.0, 3.0]], dtype=torch.float64)
    np.testing.assert_allclose(axis_angle_to_matrix(v), roma.rotvec_to_rotmat(v), atol=1e-10)
    z = torch.zeros(1, 3, dtype=torch.float64, requires_grad=True)
    axis_angle_to_matrix(z)[0, 1, 0].backward()
    assert torch.isfinite(z.grad).all() and z.grad[0, 2] == pytest.approx(1.0)


def test_matches_anny_forward_at_a_random_pose(anny_body):
    import anny

    body = anny_body
    g = torch.Generator().manual_seed(3)
    p = body.zero_params(2)
    p.body_pose = torch.rand(p.body_pose.shape, generator=g) - 0.5
    p.shape = torch.randn(2, 6, generator=g)
    out = body(p)
    m = body._anny
    delta = torch.eye(4).repeat(2, m.bone_count, 1, 1)
    delta[:, body._free_index, :3, :3] = axis_angle_to_matrix(p.body_pose)
    phen = torch.sigmoid(p.shape)
    ref = m(pose_parameters=delta, phenotype_kwargs={k: phen[:, i] for i, k in enumerate(PHENOTYPES)})
    ref_kp = anny.KeypointsRegressor.coco(m)(ref)
    canon = body._canonical
    assert (ref["vertices"] @ canon.T - out.vertices).abs().max() < 1e-5
    assert (ref_kp @ canon.T - out.keypoints).abs().max() < 1e-4
    subset = torch.tensor([0, 100, 5000])
    assert torch.allclose(body(p, vertex_ids=subset).vertices, out.vertices[:, subset], atol=1e-6)


def test_phenotype_coefficients_match_annys_own_function(anny_body):
    """Our precomputed phenotype -> blend-shape map against Anny's: values and gradients at
    64 random shapes (phenotypes from near 0 to near 1)."""
    body = anny_body
    assert body._phenotype_operator is not None  # the fast path is the one in use
    m = body._anny
    g = torch.Generator().manual_seed(11)
    shape = (torch.randn(64, 6, generator=g) * 3.0).requires_grad_(True)
    phen = body.phenotype(shape)
    _, pp, lc, fa = m.get_tensor_inputs(None, {k: phen[:, i] for i, k in enumerate(PHENOTYPES)}, None, None)
    ref = m._get_phenotype_blendshape_coefficients(pp, lc, fa)
    ours = body._coefficients(shape)
    assert ours.shape == ref.shape and float(ref.abs().max()) > 0.5
    assert float((ours - ref).abs().max()) < 1e-6
    w = torch.randn(ref.shape, generator=g)
    (g_ours,) = torch.autograd.grad((ours * w).sum(), shape, retain_graph=True)
    (g_ref,) = torch.autograd.grad((ref * w).sum(), shape)
    assert float(g_ref.abs().max()) > 0.1 and float((g_ours - g_ref).abs().max()) < 1e-5


def test_fixed_shape_reuse_never_goes_stale_and_keeps_gradients(anny_body):
    """The shape-only terms are reused for a repeated fixed shape; a new shape, an in-place
    edit or a shape that needs gradients must still get its own body."""
    body = anny_body
    g = torch.Generator().manual_seed(5)
    p = body.zero_params(2)
    p.body_pose = torch.rand(p.body_pose.shape, generator=g) - 0.5
    p.shape = torch.randn(2, 6, generator=g)
    first = body(p).vertices
    p.shape[0, 1] += 1.0  # in place: same tensor, other values
    edited = body(p).vertices
    assert (edited[0] - first[0]).abs().max() > 0.01 and torch.equal(edited[1], first[1])
    body._shape_memo = None
    assert torch.equal(body(p).vertices, edited)  # recomputed from scratch: the same numbers
    shape = p.shape.clone().requires_grad_(True)
    body(p.with_(shape=shape)).vertices[:, :, 1].sum().backward()
    assert shape.grad is not None and shape.grad.abs().max() > 1e-3


def test_rest_body_is_upright_and_faces_the_camera(anny_body):
    out = anny_body(anny_body.zero_params(1))
    kp = out.keypoints[0]
    assert kp[INDEX["nose"], 1] < kp[INDEX["left_ankle"], 1] - 1.2  # head above feet (y down)
    assert kp[INDEX["left_shoulder"], 0] > kp[INDEX["right_shoulder"], 0]  # their left on image right
    assert kp[INDEX["nose"], 2] < kp[INDEX["left_ear"], 2]  # nose nearer the camera
    height = float(out.vertices[0, :, 1].max() - out.vertices[0, :, 1].min())
    assert 1.5 < height < 1.8


def test_knee_flexion_moves_the_ankle_backward(anny_body):
    p = anny_body.zero_params(1)
    base = anny_body(p).keypoints[0, INDEX["left_ankle"]]
    p.body_pose[0, anny_body.free_bones.index("lowerleg01.L"), 0] = 1.2
    bent = anny_body(p).keypoints[0, INDEX["left_ankle"]]
    assert bent[2] > base[2] + 0.2 and bent[1] < base[1] - 0.1  # away from the camera and up


def test_limits_modes_and_regions(anny_body):
    nb = len(anny_body.free_bones)
    assert anny_body.pose_lower.shape == (nb, 3) and torch.all(anny_body.pose_lower < anny_body.pose_upper)
    for name, mode in anny_body.modes.items():
        assert torch.all(mode >= anny_body.pose_lower) and torch.all(mode <= anny_body.pose_upper), name
    rest = anny_body(anny_body.zero_params(1)).vertices[0]
    soles = anny_body.region_vertex_ids("soles")
    assert rest[soles, 1].min() > rest[:, 1].max() - 0.05  # soles are at the bottom (y down)
    hands = anny_body.region_vertex_ids("hands")
    assert len(set(soles.tolist()) & set(hands.tolist())) == 0
    with pytest.raises(ValueError, match="unknown contact region"):
        anny_body.region_vertex_ids("elbows")
