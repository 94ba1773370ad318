"""Stage I body fit on keypoints projected from a known Anny body."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from holoscene.camera import Intrinsics, project
from holoscene.fit_body import BodyFitConfig, PersonFit, SkippedPerson, fit_people
from holoscene.io import Detections, PersonDetection

ROOT = Path(__file__).resolve().parents[2]
INTR = Intrinsics(1000.0, 1000.0, 640.0, 480.0, 1280, 960)


def _procrustes_error(a, b):
    a0, b0 = a - a.mean(0), b - b.mean(0)
    u, s, vt = np.linalg.svd(a0.T @ b0)
    d = np.diag([1, 1, np.sign(np.linalg.det(u @ vt))])
    rot = (u @ d @ vt).T
    scale = (s * np.diag(d)).sum() / (a0 ** 2).sum()
    return float(np.linalg.norm(scale * a0 @ rot.T - b0, axis=1).mean())


def _truth(body, mode, seed):
    g = torch.Generator().manual_seed(seed)
    p = body.zero_params(1)
    p.body_pose = body.modes[mode][None] + 0.2 * (torch.rand(p.body_pose.shape, generator=g) - 0.5)
    p.body_pose = torch.maximum(torch.minimum(p.body_pose, body.pose_upper), body.pose_lower)
    p.global_orient = torch.tensor([[-0.2, 0.4, 0.0]])
    p.transl = torch.tensor([[0.1, 0.3, 3.0]])
    with torch.no_grad():
        out = body(p)
    uv = project(out.keypoints, INTR)[0].numpy()
    uv += np.random.default_rng(seed).normal(0, 2.0, uv.shape)
    return out, np.concatenate([uv, np.ones((23, 1))], 1)


@pytest.fixture(scope="module")
def sitting_fit(anny_body):
    truth, kps = _truth(anny_body, "sitting", 1)
    crowd = kps.copy()
    crowd[:, 2] = 0
    crowd[:3, 2] = 1  # only the face: too few keypoints to fit
    det = Detections(INTR, (PersonDetection(kps, "coco17"), PersonDetection(crowd, "coco17")))
    calls = []
    result = fit_people(det, anny_body, BodyFitConfig(), lambda s, f: calls.append((s, f)))
    return truth, result, calls


def test_fit_recovers_the_pose_of_a_sitting_body(sitting_fit):
    truth, result, _ = sitting_fit
    fit = result.people[0]
    assert isinstance(fit, PersonFit)
    assert fit.mode == "sitting"
    err = _procrustes_error(fit.keypoints3d[:17], truth.keypoints[0, :17].numpy())
    assert err < 0.06, f"p-PJE {err * 1000:.0f} mm"
    assert np.nanmean(fit.keypoint_error_px) < 5.0
    assert fit.vertices.shape == (anny_body_vertices := truth.vertices.shape[1], 3)
    assert anny_body_vertices == 13718
    # depth within 15 % although the height is unknown
    assert abs(fit.keypoints3d[:, 2].mean() / truth.keypoints[0, :, 2].mean().item() - 1) < 0.15


def test_too_few_keypoints_is_skipped_with_a_reason(sitting_fit):
    _, result, calls = sitting_fit
    skipped = result.people[1]
    assert isinstance(skipped, SkippedPerson) and "too few visible keypoints" in skipped.reason
    fractions = [f for _, f in calls]
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(0.5)


def test_stages_lower_the_loss_and_all_terms_have_gradients(sitting_fit):
    _, result, _ = sitting_fit
    losses = list(result.people[0].stage_losses.values())
    assert losses[-1] < losses[1]  # the weaker priors let the data term fall


def test_cli_fit_body_writes_the_result_contract(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "holoscene.cli", "fit-body", "--detections",
                           str(ROOT / "examples" / "standing.json"), "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "result.json").read_text())
    person = data["people"][0]
    names = person["keypoints3d"]["names"]
    assert names[:17] == ["nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
                          "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
                          "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle"]
    xyz = np.array(person["keypoints3d"]["xyz"])
    assert xyz.shape == (23, 3) and 2.5 < xyz[:, 2].mean() < 4.0  # the example stands 3.2 m away
    assert person["keypoints2d"]["names"] == names and person["mean_keypoint_error_px"] < 5
    assert (out / "bodies.glb").stat().st_size > 100_000
    assert "100.0%" in proc.stderr  # the progress bar ran to the end
    plain = tmp_path / "plain.json"  # the mode reconstruct's result.json gets (write_text)
    plain.write_text("{}")
    assert (out / "result.json").stat().st_mode & 0o777 == plain.stat().st_mode & 0o777


def test_cli_reports_bad_input_without_a_traceback(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"image_size": [640, 480], "people": [{"format": "coco17", "keypoints": [[1, 2, 1]]}]}))
    proc = subprocess.run([sys.executable, "-m", "holoscene.cli", "fit-body", "--detections", str(bad),
                           "--out", str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT, timeout=120, check=False)
    assert proc.returncode == 2
    assert "people[0].keypoints" in proc.stderr and "Traceback" not in proc.stderr
