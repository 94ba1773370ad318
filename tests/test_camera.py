import math

import numpy as np
import pytest
import torch

from holoscene.camera import (
    Intrinsics,
    backproject,
    floor_in_camera,
    pitch_roll_from_up,
    project,
    world_from_cam,
)
from holoscene.errors import InputError


def test_rest_camera_looks_along_world_minus_z():
    r = world_from_cam(0.0, 0.0).numpy()
    np.testing.assert_allclose(r @ [0, 0, 1], [0, 0, -1], atol=1e-12)  # optical axis
    np.testing.assert_allclose(r @ [0, -1, 0], [0, 1, 0], atol=1e-12)  # image up is world up
    np.testing.assert_allclose(r @ [1, 0, 0], [1, 0, 0], atol=1e-12)


def test_positive_pitch_looks_down_and_positive_roll_turns_x_down():
    r = world_from_cam(math.radians(30), 0.0).numpy()
    axis = r @ [0, 0, 1]
    assert axis[1] == pytest.approx(-0.5)  # below the horizon by 30 degrees
    r = world_from_cam(0.0, math.radians(10)).numpy()
    assert (r @ [1, 0, 0])[1] == pytest.approx(-math.sin(math.radians(10)))


@pytest.mark.parametrize("pitch,roll", [(0.0, 0.0), (0.3, -0.1), (-0.5, 0.25), (1.0, 0.3)])
def test_pitch_roll_round_trip(pitch, roll):
    r = world_from_cam(pitch, roll).numpy()
    assert np.allclose(r @ r.T, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
    up_cam = r.T @ [0, 1, 0]
    assert pitch_roll_from_up(3.0 * up_cam) == pytest.approx((pitch, roll))


def test_floor_in_camera_contains_floor_points():
    pitch, roll, floor_y = 0.2, 0.05, -1.4
    normal, offset = floor_in_camera(pitch, roll, floor_y)
    r = world_from_cam(pitch, roll).numpy()
    for x_world in ([0.5, floor_y, -3.0], [-1.0, floor_y, -6.0]):
        x_cam = r.T @ np.array(x_world)
        assert normal @ x_cam + offset == pytest.approx(0.0, abs=1e-12)
    assert offset == pytest.approx(1.4)  # the camera height


def test_project_backproject_round_trip_and_gradient():
    k = Intrinsics(800.0, 810.0, 320.0, 240.0, 640, 480)
    px = np.array([[10.0, 20.0], [600.0, 400.0]])
    pts = backproject(px, np.array([2.0, 5.0]), k)
    np.testing.assert_allclose(project(torch.tensor(pts), k).numpy(), px, atol=1e-9)
    x = torch.tensor([[0.1, 0.2, 2.0]], requires_grad=True)
    project(x, k)[0, 0].backward()
    assert x.grad[0, 0] == pytest.approx(800.0 / 2.0)


def test_intrinsics_errors_name_the_field():
    with pytest.raises(InputError, match="camera.fx"):
        Intrinsics(-1.0, 1.0, 0.0, 0.0, 10, 10)
    with pytest.raises(InputError, match="camera.cy"):
        Intrinsics(1.0, 1.0, 0.0, float("nan"), 10, 10)
    k = Intrinsics.default_for_image(1280, 960)
    assert k.fx == pytest.approx(960.0) and (k.cx, k.cy) == (640.0, 480.0)  # 0.6 x the 1600 px diagonal
