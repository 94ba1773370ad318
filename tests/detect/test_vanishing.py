"""Camera pitch and roll from an image's lines: synthetic line drawings with known vanishing
points, a photo turned by a known rotation, the fallback on images without lines, and the
camera's source in result.json."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageDraw

from holoscene.camera import Intrinsics, world_from_cam
from holoscene.detect.lines import Segments, detect_segments, drop_inside
from holoscene.detect.vanishing import (
    VanishingConfig,
    camera_from_image,
    camera_from_segments,
    detections_entries,
)
from holoscene.errors import InputError
from holoscene.io import parse_detections
from holoscene.synth.rotated_photo import rotate_photo, rotated_tilt, segments_inside, tilt_rotation

RENDERED = Path(__file__).resolve().parents[1] / "data" / "rendered"


def _room_drawing(pitch: float, roll: float, focal: float, seed: int = 0, size=(640, 480)) -> np.ndarray:
    """A line drawing of a box-shaped room's edges seen by a camera at (pitch, roll): vertical
    edges and edges along two horizontal directions (yaw 20 and 110 degrees), random positions
    2-6 m away, dark lines on a noisy light background."""
    rng = np.random.default_rng(seed)
    w, h = size
    rot = world_from_cam(pitch, roll).numpy()  # x_world = rot @ x_cam
    yaw = math.radians(20.0)
    dirs = [np.array([0.0, 1.0, 0.0]), np.array([math.cos(yaw), 0.0, math.sin(yaw)]),
            np.array([-math.sin(yaw), 0.0, math.cos(yaw)])]
    img = Image.fromarray(rng.normal(200, 6, (h, w, 3)).clip(0, 255).astype(np.uint8))
    draw = ImageDraw.Draw(img)
    for k in range(45):
        d = dirs[k % 3]
        start = np.array([rng.uniform(-3, 3), rng.uniform(-1.5, 1.0), -rng.uniform(2, 6)])  # world, in front
        ends = [start, start + d * rng.uniform(0.4, 1.2)]
        cam = [rot.T @ p for p in ends]
        if min(p[2] for p in cam) < 0.3:
            continue
        uv = [(focal * p[0] / p[2] + w / 2, focal * p[1] / p[2] + h / 2) for p in cam]
        draw.line([uv[0], uv[1]], fill=(40, 40, 40), width=2)
    return np.asarray(img)


@pytest.mark.parametrize("pitch_deg, roll_deg", [(12.0, -4.0), (-6.0, 7.0), (0.0, 0.0), (25.0, 2.0)])
def test_known_focal_gives_the_drawing_s_pitch_and_roll(pitch_deg, roll_deg):
    pitch, roll = math.radians(pitch_deg), math.radians(roll_deg)
    rgb = _room_drawing(pitch, roll, 500.0)
    intr = Intrinsics(500.0, 500.0, 320.0, 240.0, 640, 480)
    cam = camera_from_image(rgb, intr)
    assert cam is not None and not cam.focal_found and cam.focal_px == 500.0
    assert abs(math.degrees(cam.pitch) - pitch_deg) < 0.4
    assert abs(math.degrees(cam.roll) - roll_deg) < 0.3
    # the spread is a spread: small here, but not zero
    assert 0.004 < cam.pitch_sigma < 0.03 and 0.004 < cam.roll_sigma < 0.03
    assert cam.inliers >= 8


@pytest.mark.parametrize("pitch_deg", [15.0, 22.0])
def test_unknown_focal_is_found_from_the_horizontal_lines(pitch_deg):
    rgb = _room_drawing(math.radians(pitch_deg), math.radians(3.0), 420.0, seed=1)
    cam = camera_from_image(rgb)  # no intrinsics: the default focal (480 px) is only the fallback
    assert cam is not None and cam.focal_found
    assert cam.focal_px == pytest.approx(420.0, rel=0.08)
    # tan(pitch) scales with the focal length: 8 % of it moves a 22-degree pitch by 1.6 degrees
    # (measured: 15.05 at 422 px, 23.0 at 394 px)
    assert abs(math.degrees(cam.pitch) - pitch_deg) < 1.2
    assert abs(math.degrees(cam.roll) - 3.0) < 0.4
    # with a focal length taken as known but twice too long the pitch would be far off: tan(pitch)
    # scales with it
    wrong = camera_from_segments(detect_segments(rgb), Intrinsics(840.0, 840.0, 320.0, 240.0, 640, 480), True)
    assert abs(math.degrees(wrong.pitch) - pitch_deg) > 5.0


def test_a_found_focal_length_far_from_the_default_is_not_reported():
    # a long lens (880 px, 1.8 x the default 480 px): found, used for up, not given as the camera
    rgb = _room_drawing(math.radians(20.0), math.radians(2.0), 880.0, seed=1)
    kept = camera_from_image(rgb, config=VanishingConfig(max_focal_log_ratio=None))
    assert kept is not None and kept.focal_found and kept.focal_px == pytest.approx(880.0, rel=0.08)
    cam = camera_from_image(rgb)
    assert cam is not None and not cam.focal_found and cam.focal_px == pytest.approx(kept.focal_px)
    assert (cam.pitch, cam.roll, cam.pitch_sigma) == pytest.approx((kept.pitch, kept.roll, kept.pitch_sigma))
    assert "camera" not in detections_entries(cam, 640, 480) and "camera" in detections_entries(kept, 640, 480)
    # within 1.5 x of the default it is reported (420 px: the test above)


def test_the_entries_parse_as_a_tilt_and_a_camera_from_the_lines():
    cam = camera_from_image(_room_drawing(math.radians(15.0), 0.0, 420.0, seed=1))
    doc = {"image_size": [640, 480], "objects": [{"category": "chair", "bbox": [10, 10, 50, 60]}],
           **detections_entries(cam, 640, 480)}
    det = parse_detections(doc)
    assert det.camera_tilt.source == "lines" and det.intrinsics_source == "lines"
    assert det.camera_tilt.pitch == pytest.approx(cam.pitch, abs=1e-6)
    assert det.camera_tilt.roll_sigma == pytest.approx(cam.roll_sigma, abs=1e-6)
    assert det.intrinsics.fx == pytest.approx(cam.focal_px, abs=1e-3)
    with pytest.raises(InputError, match="camera_tilt.source"):
        parse_detections({**doc, "camera_tilt": {**doc["camera_tilt"], "source": "gyro"}})


@pytest.mark.parametrize("kind", ["blank", "noise", "circles"])
def test_weak_lines_give_up(kind):
    rng = np.random.default_rng(3)
    if kind == "blank":
        rgb = np.full((480, 640, 3), 128, np.uint8)
    elif kind == "noise":
        rgb = rng.integers(0, 256, (480, 640, 3)).astype(np.uint8)
    else:  # curves only: no two edges agree on a vanishing point
        img = Image.new("RGB", (640, 480), (220, 220, 220))
        draw = ImageDraw.Draw(img)
        for _ in range(25):
            x, y, r = rng.uniform(0, 640), rng.uniform(0, 480), rng.uniform(10, 120)
            draw.ellipse([x - r, y - r, x + r, y + r], outline=(30, 30, 30), width=2)
        rgb = np.asarray(img)
    assert camera_from_image(rgb) is None


def test_segments_of_a_drawn_line_lie_on_it():
    img = Image.new("RGB", (320, 240), (255, 255, 255))
    ImageDraw.Draw(img).line([(40, 30), (260, 200)], fill=(0, 0, 0), width=3)
    seg = detect_segments(np.asarray(img))
    assert len(seg) >= 1 and seg.lengths[0] > 230  # the line is 278 px long
    x1, y1, x2, y2 = seg.endpoints[0]
    # both ends within 2 px of the drawn line (of direction (220, 170))
    n = np.array([170.0, -220.0]) / math.hypot(170, 220)
    for x, y in ((x1, y1), (x2, y2)):
        assert abs((x - 40) * n[0] + (y - 30) * n[1]) < 2.0
    assert len(drop_inside(seg, np.array([[0, 0, 320, 240]]))) == 0
    with pytest.raises(InputError, match="image"):
        detect_segments(np.zeros((10, 10), np.uint8))


def _rendered(i: int) -> tuple[np.ndarray, dict]:
    folder = RENDERED / f"{i:05d}"
    path = next(folder.glob("image.*"))
    return np.asarray(Image.open(path).convert("RGB")), json.loads((folder / "gt.json").read_text())["camera"]


def test_rendered_photo_with_its_camera():
    """Rendered scene 10 (walls, a bed, doors): the true intrinsics give the true tilt."""
    rgb, gt = _rendered(10)
    cam = camera_from_image(rgb, Intrinsics(gt["fx"], gt["fy"], gt["cx"], gt["cy"], 640, 480))
    assert cam is not None
    assert abs(cam.pitch - gt["pitch"]) < math.radians(1.0)
    assert abs(cam.roll - gt["roll"]) < math.radians(0.5)


@pytest.mark.parametrize("d_pitch, d_roll", [(4.0, 0.0), (-4.0, 0.0), (0.0, 3.0)])
def test_a_photo_turned_by_a_known_rotation_changes_tilt_by_that_rotation(d_pitch, d_roll):
    rgb, _ = _rendered(10)
    intr = Intrinsics.default_for_image(640, 480)  # any K works, as long as warp and estimate share it
    before = camera_from_segments(detect_segments(rgb), intr, True)
    rot = tilt_rotation(math.radians(d_pitch), math.radians(d_roll))
    turned, valid = rotate_photo(rgb, intr, rot)
    after = camera_from_segments(segments_inside(detect_segments(turned), valid), intr, True)
    assert before is not None and after is not None
    want_pitch, want_roll = rotated_tilt(before.pitch, before.roll, rot)
    assert abs(math.degrees(after.pitch - want_pitch)) < 1.5
    assert abs(math.degrees(after.roll - want_roll)) < 0.6


def test_rotation_helpers_round_trip():
    rot = tilt_rotation(math.radians(10.0), math.radians(-5.0))
    pitch, roll = rotated_tilt(0.0, 0.0, rot)
    assert math.degrees(pitch) == pytest.approx(10.0, abs=1e-9) and math.degrees(roll) == pytest.approx(-5.0, abs=1e-9)
    with pytest.raises(InputError, match="rot"):
        rotate_photo(np.zeros((8, 8, 3), np.uint8), Intrinsics.default_for_image(8, 8), np.eye(3) * 2)
    empty = Segments(np.zeros((0, 4)), np.zeros(0))
    assert camera_from_segments(empty, Intrinsics.default_for_image(8, 8), True) is None


def _room_segments(pitch: float, roll: float, focal: float, families: list[tuple[np.ndarray, int]], seed: int = 0,
                   noise_px: float = 0.3, size=(640, 480)) -> Segments:
    """Segments of 3D lines seen by a camera at (pitch, roll): ``count`` lines along each world
    direction of ``families`` (unit (3,), world +y up), 0.4-1.2 m long, 2-6 m away, their image
    endpoints moved by Gaussian noise of ``noise_px``; lines partly out of view are left out."""
    rng = np.random.default_rng(seed)
    w, h = size
    rot = world_from_cam(pitch, roll).numpy()
    ends = []
    for d, count in families:
        kept = 0
        while kept < count:
            start = np.array([rng.uniform(-3, 3), rng.uniform(-1.5, 1.0), -rng.uniform(2, 6)])
            cam = [rot.T @ p for p in (start, start + d * rng.uniform(0.4, 1.2))]
            if min(p[2] for p in cam) < 0.3:
                continue
            uv = np.array([(focal * p[0] / p[2] + w / 2, focal * p[1] / p[2] + h / 2) for p in cam]).ravel()
            if uv.min() < 0 or uv[0::2].max() > w or uv[1::2].max() > h or np.hypot(*(uv[2:] - uv[:2])) < 25:
                continue
            ends.append(uv + rng.normal(0.0, noise_px, 4))
            kept += 1
    ends = np.array(ends)
    return Segments(ends, np.ones(len(ends)))


_UP = np.array([0.0, 1.0, 0.0])
_X = np.array([math.cos(0.35), 0.0, math.sin(0.35)])  # the room's two floor-plan directions
_Z = np.array([-math.sin(0.35), 0.0, math.cos(0.35)])
_K = Intrinsics(500.0, 500.0, 320.0, 240.0, 640, 480)


def test_a_room_without_vertical_edges_gives_its_tilt_from_the_horizon_when_asked():
    """Floor and ceiling edges only (plain walls): with ``horizon_only`` up is the normal of the
    horizon through the two floor-plan vanishing points; by default no verticals confirm it and
    the lines give up, as the vertical point alone does."""
    pitch, roll = math.radians(14.0), math.radians(-3.0)
    seg = _room_segments(pitch, roll, 500.0, [(_X, 12), (_Z, 12)], seed=2)
    cam = camera_from_segments(seg, _K, True, VanishingConfig(horizon_only=True))
    assert cam is not None and cam.from_horizon and cam.horizontal_families == 2
    assert abs(math.degrees(cam.pitch - pitch)) < 0.3 and abs(math.degrees(cam.roll - roll)) < 0.3
    assert camera_from_segments(seg, _K, True) is None
    assert camera_from_segments(seg, _K, True, VanishingConfig(manhattan=False)) is None
    # two directions 60 degrees apart are no room's floor plan: no horizon from them
    slanted = np.array([math.cos(0.35 + math.pi / 3), 0.0, math.sin(0.35 + math.pi / 3)])
    seg = _room_segments(pitch, roll, 500.0, [(_X, 12), (slanted, 12)], seed=2)
    assert camera_from_segments(seg, _K, True, VanishingConfig(horizon_only=True)) is None


def test_the_room_s_frame_beats_a_longer_family_of_slanted_lines():
    """A family of parallel lines 16 degrees off vertical (a leaning shelf, a staircase's rail)
    with twice the verticals' segments: the strongest near-vertical point is theirs, but the
    room's frame (verticals and both floor-plan directions) explains more of the image."""
    pitch, roll = math.radians(8.0), math.radians(2.0)
    slant = np.array([0.0, math.cos(math.radians(16.0)), math.sin(math.radians(16.0))])
    seg = _room_segments(pitch, roll, 500.0, [(_UP, 8), (slant, 16), (_X, 10), (_Z, 10)], seed=4)
    old = camera_from_segments(seg, _K, True, VanishingConfig(manhattan=False))
    assert old is not None and abs(math.degrees(old.pitch - pitch)) > 5.0
    cam = camera_from_segments(seg, _K, True)
    assert cam is not None and not cam.from_horizon and cam.horizontal_families == 2
    assert abs(math.degrees(cam.pitch - pitch)) < 0.5 and abs(math.degrees(cam.roll - roll)) < 0.3


def test_the_reported_spread_is_the_scatter_over_noise_draws():
    """Slow reference for the fit's covariance: 40 draws of the endpoint noise on the same room;
    the standard deviation of the estimates against the spread each fit reports (without the
    config's floor and scale, which cover what the fit cannot see)."""
    pitch, roll = math.radians(10.0), math.radians(-2.0)
    raw = VanishingConfig(sigma_scale=1.0, sigma_floor_deg=0.0)
    seg = _room_segments(pitch, roll, 500.0, [(_UP, 10), (_X, 8), (_Z, 8)], seed=5, noise_px=0.0)
    est, sig = [], []
    for k in range(40):
        noisy = Segments(seg.endpoints + np.random.default_rng(k).normal(0.0, 1.0, seg.endpoints.shape),
                         seg.strength)
        cam = camera_from_segments(noisy, _K, True, raw)
        assert cam is not None
        est.append((cam.pitch, cam.roll))
        sig.append((cam.pitch_sigma, cam.roll_sigma))
    scatter, reported = np.std(est, axis=0), np.median(sig, axis=0)
    assert np.all(scatter > 0)
    assert np.all((reported / scatter > 0.6) & (reported / scatter < 1.7)), (reported, scatter)


def test_the_coarse_pass_finds_a_soft_edge_the_fine_pass_misses():
    """A wall's shaded junction: a 24-grey-level step blurred over about 20 px."""
    from scipy import ndimage

    from holoscene.detect.lines import detect_segments_multiscale

    img = np.full((480, 640), 150.0)
    img[:, 330:] = 126.0
    img = ndimage.gaussian_filter(img, 7.0)
    rgb = np.repeat(img[..., None], 3, axis=2).round().astype(np.uint8)
    assert not any(abs(x1 - 330) < 4 and abs(x2 - 330) < 4 for x1, _, x2, _ in detect_segments(rgb).endpoints)
    seg = detect_segments_multiscale(rgb)
    along = [(y1, y2) for x1, y1, x2, y2 in seg.endpoints if abs(x1 - 330) < 4 and abs(x2 - 330) < 4]
    assert along and max(abs(y2 - y1) for y1, y2 in along) > 300
