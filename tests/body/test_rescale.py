"""rescale_body: a taller body farther away projects to the same image."""

import math

import pytest
import torch

from holoscene.body.model import rescale_body, rest_height


def _posed(model):
    params = model.zero_params(1)
    return params.with_(body_pose=model.modes["sitting"][None].clone(),
                        global_orient=torch.tensor([[0.1, 0.6, -0.05]]),
                        transl=torch.tensor([[0.3, 0.2, 4.0]]))


def _pixels(vertices):
    return 500.0 * vertices[:, :2] / vertices[:, 2:]


@pytest.mark.parametrize("factor", [0.88, 1.12])
def test_height_and_depth_scale_together_and_the_image_stays(anny_body, factor):
    params = _posed(anny_body)
    moved = rescale_body(anny_body, params, factor)
    h0, h1 = float(rest_height(anny_body, params.shape[0])), float(rest_height(anny_body, moved.shape[0]))
    assert h1 / h0 == pytest.approx(factor, rel=3e-3)
    with torch.no_grad():
        v0, v1 = anny_body(params).vertices[0], anny_body(moved).vertices[0]
        naive = anny_body(params.with_(transl=params.transl * factor)).vertices[0]
    assert torch.allclose(v1.mean(0), factor * v0.mean(0), atol=1e-3)
    assert torch.equal(moved.body_pose, params.body_pose) and torch.equal(moved.global_orient, params.global_orient)
    shift = (_pixels(v1) - _pixels(v0)).norm(dim=1).mean()
    naive_shift = (_pixels(naive) - _pixels(v0)).norm(dim=1).mean()
    # a body of the same size moved to the new depth would be 5-9 px off on average at f = 500
    assert float(shift) < 1.0 and float(naive_shift) > 5 * float(shift)


def test_rejects_a_non_positive_factor(anny_body):
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="factor"):
            rescale_body(anny_body, _posed(anny_body), bad)
