"""A seat box under a sitting body that no detection carries (holoscene.scene.inferred)."""

import math

import numpy as np
import pytest

from holoscene.scene.inferred import SeatConfig, infer_seat, object_under

FLOOR = -1.2


def _sitter(scale: float = 1.0):
    """Seat points 0.45 m above the floor around (0.3, -3.0), soles on the floor, then the
    whole body scaled about the camera by ``scale`` (a Stage I depth off by that much)."""
    rng = np.random.default_rng(0)
    seat = np.column_stack([0.3 + rng.uniform(-0.15, 0.15, 50), FLOOR + 0.45 + rng.uniform(0.0, 0.1, 50),
                            -3.0 + rng.uniform(-0.1, 0.1, 50)])
    seat[0, 1] = FLOOR + 0.45  # the lowest seat point
    soles = np.column_stack([rng.uniform(0.2, 0.4, 40), np.full(40, FLOOR), rng.uniform(-2.7, -2.5, 40)])
    return seat * scale, soles * scale


def test_object_under_follows_the_box_yaw():
    centres, sizes = np.array([[0.0, -0.8, -3.0]]), np.array([[1.2, 0.8, 0.4]])  # long along x
    # 0.5 m along x from the centre: inside the unturned box, outside it turned 90 degrees
    assert object_under(np.array([0.5, -3.0]), centres, sizes, np.array([0.0]), 0.0) == 0
    assert object_under(np.array([0.5, -3.0]), centres, sizes, np.array([math.pi / 2]), 0.0) is None
    # ... and inside again along z once turned; the grown margin reaches 10 cm past an edge
    assert object_under(np.array([0.0, -3.5]), centres, sizes, np.array([math.pi / 2]), 0.0) == 0
    assert object_under(np.array([0.0, -2.75]), centres, sizes, np.array([0.0]), 0.1) == 0
    assert object_under(np.array([0.0, -2.65]), centres, sizes, np.array([0.0]), 0.1) is None


def test_a_seat_box_goes_under_a_sitter_that_nothing_carries():
    seat, soles = _sitter()
    none = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    centre, size, yaw = infer_seat(seat, soles, FLOOR, *none)
    np.testing.assert_allclose(size, [0.45, 0.45, 0.45], atol=1e-9)  # top at the lowest seat point
    np.testing.assert_allclose(centre, [seat[:, 0].mean(), FLOOR + 0.225, seat[:, 2].mean()], atol=1e-9)
    assert yaw == 0.0
    # a Stage I body 10 % too near: scaled out onto the floor first, the same box
    near_seat, near_soles = _sitter(0.9)
    c2, s2, _ = infer_seat(near_seat, near_soles, FLOOR, *none)
    np.testing.assert_allclose(c2, centre, atol=1e-9)
    np.testing.assert_allclose(s2, size, atol=1e-9)


def test_no_seat_box_when_an_object_is_under_the_seat_or_the_height_is_off():
    seat, soles = _sitter()
    chair = (np.array([[0.35, FLOOR + 0.4, -3.05]]), np.array([[0.5, 0.8, 0.5]]), np.array([0.3]))
    assert infer_seat(seat, soles, FLOOR, *chair) is None
    # the chair's box a little beside the seat still counts (Stage II's seat search)
    beside = (np.array([[0.3 + 0.25 + 0.05, FLOOR + 0.4, -3.0]]), np.array([[0.5, 0.8, 0.5]]), np.array([0.0]))
    assert infer_seat(seat, soles, FLOOR, *beside, SeatConfig(search_m=0.1)) is None
    assert infer_seat(seat, soles, FLOOR, *beside, SeatConfig(search_m=0.0)) is not None
    none = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    on_the_floor = seat.copy()
    on_the_floor[:, 1] = FLOOR + 0.1
    assert infer_seat(on_the_floor, soles, FLOOR, *none) is None  # sitting on the floor itself
    assert infer_seat(seat, soles, FLOOR, *none, SeatConfig(max_height_m=0.4)) is None
    assert infer_seat(seat, soles * np.array([1, -1, 1]), FLOOR, *none) is None  # feet above the camera


def test_the_seat_box_depth_rescale_is_bounded():
    seat, soles = _sitter(0.5)  # half the distance: beyond the 0.25 bound on |log|
    none = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    centre, _, _ = infer_seat(seat, soles, FLOOR, *none, SeatConfig(max_height_m=2.0, min_height_m=-5.0))
    assert centre[2] == pytest.approx(seat[:, 2].mean() * math.exp(0.25), rel=1e-9)
