"""The stratified body sampler (issue 17): its ranges, its strata, its determinism, and the
default generator left as it was."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from holoscene.body.keypoints import INDEX
from holoscene.camera import project, world_from_cam
from holoscene.io import parse_detections
from holoscene.synth.body import (
    LEG_KEYPOINTS,
    STRATIFIED_POSE_CLASSES,
    NoiseConfig,
    StratifiedConfig,
    generate_bodies,
    generate_stratified,
    observe,
    sample_stratified_body,
)

CFG = StratifiedConfig()


@pytest.fixture(scope="module")
def model(anny_body):
    return anny_body


@pytest.fixture(scope="module")
def drawn(model):
    # 30 consecutive seeds: every pose class x size bin twice, both camera strata
    return generate_stratified(model, 40, 30)


def test_balanced_strata(drawn):
    pairs = {(b.strata.pose, b.strata.size) for b in drawn[:15]}
    assert len(pairs) == 15
    assert sorted({b.strata.noise for b in drawn}) == ["0px", "4px", "8px"]
    assert [b.strata.pose for b in drawn[:5]] == list(STRATIFIED_POSE_CLASSES)
    assert sum(b.camera_given for b in drawn) == 15


def test_person_heights_within_their_bins(drawn):
    bins = dict(zip(CFG.size_bin_names, CFG.size_bins_px))
    for b in drawn:
        lo, hi = bins[b.strata.size]
        uv = project(torch.from_numpy(b.body.vertices), b.body.intrinsics).numpy()
        height_px = float(np.ptp(uv[:, 1]))
        assert height_px == pytest.approx(b.person_height_px, abs=1e-3)
        assert lo <= height_px < hi, (b.seed, b.strata.size, height_px)
        # fully in view, inside the margin
        assert uv.min() >= CFG.margin_px - 1e-6
        assert uv[:, 0].max() <= b.body.intrinsics.width - CFG.margin_px + 1e-6
        assert uv[:, 1].max() <= b.body.intrinsics.height - CFG.margin_px + 1e-6
        assert b.body.intrinsics.height * CFG.max_image_fraction >= lo


def test_camera_within_its_ranges_and_the_body_on_the_floor(drawn):
    for b in drawn:
        assert -5.0 <= math.degrees(b.body.pitch_rad) <= 35.0
        assert -8.0 <= math.degrees(b.roll_rad) <= 8.0
        assert 0.6 <= b.camera_height_m <= 2.2
        assert 40.0 <= b.fov_deg <= 90.0
        intr = b.body.intrinsics
        assert math.degrees(2 * math.atan(0.5 * intr.width / intr.fx)) == pytest.approx(b.fov_deg, abs=1e-6)
        assert (intr.width, intr.height) in CFG.image_sizes
        assert 1.0 <= b.body.distance_m <= 12.0
        verts_w = b.body.vertices @ world_from_cam(b.body.pitch_rad, b.roll_rad).numpy().T
        assert verts_w[:, 1].min() == pytest.approx(-b.camera_height_m, abs=2e-3)
        # upright in the world: the nose above the hips
        kp_w = b.body.keypoints3d @ world_from_cam(b.body.pitch_rad, b.roll_rad).numpy().T
        assert kp_w[INDEX["nose"], 1] > kp_w[INDEX["left_hip"], 1] + 0.2


def test_walking_has_one_foot_off_the_floor(drawn):
    walking = [b for b in drawn if b.strata.pose == "walking"]
    assert len(walking) == 6
    for b in walking:
        kp_w = b.body.keypoints3d @ world_from_cam(b.body.pitch_rad, b.roll_rad).numpy().T
        heels = sorted(kp_w[INDEX[f"{s}_heel"], 1] for s in ("left", "right"))
        assert heels[1] - heels[0] > 0.05


def test_detections_carry_the_camera_only_when_given(drawn):
    for b in drawn:
        det = parse_detections(b.observation.document)
        assert det.camera_given == b.camera_given == (b.strata.camera == "given")
        assert ("camera" in b.observation.document) == b.camera_given
        if b.camera_given:
            assert det.intrinsics.fx == pytest.approx(b.body.intrinsics.fx)
        else:  # the fit falls back to the default focal length (0.6 x the image diagonal)
            assert det.intrinsics.fx == pytest.approx(0.6 * math.hypot(b.body.intrinsics.width,
                                                                        b.body.intrinsics.height))


def test_missing_swapped_and_occluded_keypoints(drawn):
    legs = [INDEX[n] for n in LEG_KEYPOINTS]
    torso = [INDEX[n] for n in ("left_shoulder", "right_shoulder", "left_hip", "right_hip")]
    assert {b.strata.legs for b in drawn} == {"visible", "occluded"}
    for b in drawn:
        kps = b.observation.keypoints
        dropped = set(b.observation.dropped)
        if b.legs_occluded:
            assert set(legs) <= dropped
            assert len(dropped - set(legs)) <= CFG.missing_keypoints[1]
        else:
            assert len(dropped) <= CFG.missing_keypoints[1]
        assert not dropped & set(torso)
        assert (b.strata.swap == "swapped") == bool(b.observation.swapped)
        if b.strata.noise == "0px":  # visible, unswapped keypoints are the exact projections
            visible = [i for i in range(23) if i not in dropped and not any(
                i in (INDEX[p], INDEX[q]) for p, q in b.observation.swapped)]
            np.testing.assert_allclose(kps[visible, :2], b.body.keypoints2d[visible], atol=1e-9)


def test_deterministic_in_the_seed(model, drawn):
    again = sample_stratified_body(model, 47)
    first = drawn[7]
    assert first.seed == 47
    np.testing.assert_array_equal(again.body.vertices, first.body.vertices)
    np.testing.assert_array_equal(again.observation.keypoints, first.observation.keypoints)
    assert again.strata == first.strata
    assert np.abs(drawn[8].body.vertices.mean(0) - first.body.vertices.mean(0)).max() > 0.05


def test_default_generator_unchanged(model):
    """Numbers recorded from generate_bodies(model, 4, seed=5) before the stratified sampler."""
    bodies = generate_bodies(model, 4, seed=5)
    recorded = [  # pose class, distance m, pitch rad, floor y m, nose u px, nose v px, height m
        ("standing", 3.90616, 0.421499, -1.884445, 570.0714, 152.7093, 1.61287),
        ("sitting", 4.658225, 0.418106, -1.701895, 477.3636, 203.169, 1.72871),
        ("reaching", 3.877169, 0.191849, -1.145194, 597.4146, 229.799, 1.50374),
        ("crouching", 3.028487, 0.054675, -0.999153, 888.4853, 571.7674, 1.48033),
    ]
    for b, (cls, dist, pitch, floor, u, v, height) in zip(bodies, recorded):
        assert b.pose_class == cls
        assert b.distance_m == pytest.approx(dist, abs=2e-6)
        assert b.pitch_rad == pytest.approx(pitch, abs=2e-6)
        assert b.floor_y == pytest.approx(floor, abs=2e-6)
        assert b.keypoints2d[0] == pytest.approx([u, v], abs=2e-3)
        assert b.height_m == pytest.approx(height, abs=2e-5)
    obs = observe(bodies[0], NoiseConfig(), np.random.default_rng(3))
    assert obs.dropped == () and obs.swapped == ()
    assert obs.keypoints[5] == pytest.approx([585.9183, 195.9269, 0.8492], abs=2e-3)


def test_fit_intrinsics_option_only_without_a_camera(drawn):
    """BodyFitConfig.default_focal_per_diagonal (off by default) replaces the default focal
    length of a camera-less document only."""
    from dataclasses import replace

    from holoscene.fit_body import BodyFitConfig, fit_intrinsics

    without = next(b for b in drawn if not b.camera_given)
    given = next(b for b in drawn if b.camera_given)
    det = parse_detections(without.observation.document)
    w, h = without.body.intrinsics.width, without.body.intrinsics.height
    assert fit_intrinsics(det, BodyFitConfig()) == det.intrinsics
    assert fit_intrinsics(det, BodyFitConfig()).fx == pytest.approx(0.6 * math.hypot(w, h))
    intr = fit_intrinsics(det, BodyFitConfig(default_focal_per_diagonal=0.8))
    assert intr.fx == intr.fy == pytest.approx(0.8 * math.hypot(w, h))
    assert (intr.cx, intr.cy, intr.width, intr.height) == (w / 2, h / 2, w, h)
    det_given = parse_detections(given.observation.document)
    assert fit_intrinsics(det_given, BodyFitConfig(default_focal_per_diagonal=0.6)) == det_given.intrinsics
    with pytest.raises(ValueError, match="must be > 0"):
        fit_intrinsics(det, replace(BodyFitConfig(), default_focal_per_diagonal=0.0))


def test_walking_starts_lift_one_foot(model):
    """BodyFitConfig.walking_starts' two starts: one heel at least 5 cm above the other, the
    swing knee bent about 60 degrees, the other leg straight; the default starts unchanged."""
    from holoscene.fit_body import BodyFitConfig, _starts, walking_modes

    modes = walking_modes(model)
    assert sorted(modes) == ["walking_left", "walking_right"]
    for name, swing in (("walking_left", "left"), ("walking_right", "right")):
        params = model.zero_params(1).with_(body_pose=modes[name][None])
        with torch.no_grad():
            kp = model(params).keypoints[0].numpy()  # canonical frame: y points down
        stance = "right" if swing == "left" else "left"
        assert kp[INDEX[f"{stance}_heel"], 1] - kp[INDEX[f"{swing}_heel"], 1] > 0.05
        knee = {s: _angle_deg(kp, f"{s}_hip", f"{s}_knee", f"{s}_ankle") for s in ("left", "right")}
        assert 180.0 - knee[swing] == pytest.approx(60.0, abs=8.0)
        assert knee[stance] > 170.0
    kps = np.zeros((23, 3))
    kps[:, :2] = np.random.default_rng(0).uniform(100, 400, size=(23, 2))
    kps[:, 2] = 1.0
    names, _, _ = _starts(model, kps, BodyFitConfig())
    assert names == [n for n in names if "walking" not in n] and len(names) in (12, 24)
    with_walk, stacked, _ = _starts(model, kps, BodyFitConfig(walking_starts=True))
    assert len(with_walk) == len(names) + 2 * (len(names) // 12)
    assert with_walk[: len(BodyFitConfig().modes)] == names[: len(BodyFitConfig().modes)]
    assert torch.equal(stacked[with_walk.index("walking_left")], modes["walking_left"])


def _angle_deg(kp: np.ndarray, a: str, b: str, c: str) -> float:
    u, v = kp[INDEX[a]] - kp[INDEX[b]], kp[INDEX[c]] - kp[INDEX[b]]
    return float(np.degrees(np.arccos(u @ v / np.linalg.norm(u) / np.linalg.norm(v))))
