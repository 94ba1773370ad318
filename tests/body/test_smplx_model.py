"""The SMPL-X backend, exercised with a generated model file of the real shapes (SMPL-X itself
cannot be shipped). The fake body is a crude stick figure laid out in SMPL-X's documented frame
(y up, facing +z, +x = the body's left) so that the camera-frame conventions can be checked."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

smplx = pytest.importorskip("smplx")

from holoscene.body.keypoints import INDEX, NAMES
from holoscene.body.smplx_model import BODY_JOINTS, KEYPOINT_JOINTS, SmplxBody
from holoscene.camera import project
from holoscene.errors import ModelUnavailableError
from holoscene.fit_body import BodyFitConfig, BodyStage, PersonFit, fit_people
from holoscene.synth.body import (
    POSE_CLASSES,
    NoiseConfig,
    generate_bodies,
    observe,
    sample_pose,
    standing_height_m,
)

V, F, J = 10475, 20908, 55
# SMPL-X's kinematic tree: parents of the 55 joints (22 body, jaw, 2 eyes, 2 x 15 finger joints)
PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 15, 15, 15,
           20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38,
           21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53]
# left side and midline joint positions (m) of a T-posed figure, pelvis at the origin
_LEFT = {
    "pelvis": (0, 0, 0), "left_hip": (0.09, -0.08, 0), "spine1": (0, 0.11, -0.02),
    "left_knee": (0.10, -0.48, 0.01), "spine2": (0, 0.24, -0.01), "left_ankle": (0.11, -0.88, -0.03),
    "spine3": (0, 0.30, 0.0), "left_foot": (0.12, -0.94, 0.10), "neck": (0, 0.52, -0.02),
    "left_collar": (0.07, 0.45, 0.0), "head": (0, 0.62, 0.01), "left_shoulder": (0.18, 0.46, -0.01),
    "left_elbow": (0.44, 0.46, -0.02), "left_wrist": (0.69, 0.46, -0.01),
}
# vertices smplx reads keypoints from: offsets from a joint, and that joint
_SPECIAL = {
    "nose": ("head", (0.0, 0.01, 0.11)), "leye": ("head", (0.03, 0.04, 0.09)),
    "lear": ("head", (0.08, 0.02, 0.0)), "LBigToe": ("left_foot", (-0.02, -0.03, 0.10)),
    "LSmallToe": ("left_foot", (0.03, -0.03, 0.07)), "LHeel": ("left_ankle", (0.0, -0.09, -0.07)),
}


def _joint_positions() -> np.ndarray:
    pos = np.zeros((J, 3))
    for name, p in _LEFT.items():
        pos[BODY_JOINTS.index(name)] = p
        if name.startswith("left_"):
            pos[BODY_JOINTS.index("right_" + name[5:])] = (-p[0], p[1], p[2])
    pos[22], pos[23], pos[24] = (0, 0.57, 0.05), (0.03, 0.66, 0.08), (-0.03, 0.66, 0.08)
    for side, wrist in ((1.0, 20), (-1.0, 21)):  # five fingers of three joints per hand
        base = 25 if side > 0 else 40
        for f, dz in enumerate((0.03, 0.01, -0.03, -0.01, 0.05)):
            for k in range(3):
                pos[base + 3 * f + k] = pos[wrist] + (side * (0.08 + 0.03 * k), 0.0, dz)
    return pos


def write_fake_smplx(path: Path, seed: int = 0) -> Path:
    """A random but valid SMPL-X ``.npz`` with every array ``smplx.SMPLX`` reads."""
    rng = np.random.default_rng(seed)
    joints = _joint_positions()
    owner = rng.integers(0, 22, size=V)  # body-joint skin, a few finger vertices below
    owner[rng.choice(V, 400, replace=False)] = rng.integers(25, J, size=400)
    children = {p: c for c, p in enumerate(PARENTS) if p >= 0}
    end = np.array([joints[children[j]] if j in children else joints[j] for j in range(J)])
    t = rng.uniform(size=(V, 1))
    verts = joints[owner] + t * (end[owner] - joints[owner]) + rng.normal(scale=0.04, size=(V, 3))
    weights = np.zeros((V, J))
    weights[np.arange(V), owner] = 0.8
    weights[np.arange(V), np.maximum(np.array(PARENTS)[owner], 0)] += 0.2
    ids = smplx.vertex_ids.vertex_ids["smplx"]
    mirrored = {"nose": "nose", "leye": "reye", "lear": "rear", "LBigToe": "RBigToe",
                "LSmallToe": "RSmallToe", "LHeel": "RHeel"}
    for name, (joint, offset) in _SPECIAL.items():
        for key, sign in ((name, 1.0), (mirrored[name], -1.0)):
            j = BODY_JOINTS.index(joint if sign > 0 or joint == "head" else "right_" + joint[5:])
            verts[ids[key]] = joints[j] + np.array(offset) * (sign, 1.0, 1.0)
            weights[ids[key]] = 0.0
            weights[ids[key], j] = 1.0
    regressor = np.zeros((J, V))
    for j in range(J):  # two dedicated vertices per joint, symmetric about it
        a, b = 10200 + 2 * j, 10201 + 2 * j
        d = rng.normal(scale=0.01, size=3)
        verts[a], verts[b] = joints[j] + d, joints[j] - d
        regressor[j, [a, b]] = 0.5
        weights[[a, b]] = 0.0
        weights[[a, b], j] = 1.0
    shapedirs = rng.normal(scale=0.002, size=(V, 3, 20))
    shapedirs[:, :, 0] = 0.05 * verts  # beta 0: 5 % uniform scale
    bary = rng.uniform(size=(51, 3))
    np.savez(
        path, v_template=verts.astype(np.float32), f=rng.integers(0, V, size=(F, 3)),
        shapedirs=shapedirs.astype(np.float32),
        posedirs=rng.normal(scale=1e-3, size=(V, 3, 486)).astype(np.float32),
        J_regressor=regressor.astype(np.float32), weights=weights.astype(np.float32),
        kintree_table=np.stack([np.array(PARENTS), np.arange(J)]),
        lmk_faces_idx=rng.integers(0, F, size=51), lmk_bary_coords=bary / bary.sum(1, keepdims=True),
        hands_componentsl=np.eye(45), hands_componentsr=np.eye(45),
        hands_meanl=np.zeros(45), hands_meanr=np.zeros(45))
    return path


@pytest.fixture(scope="module")
def model_path(tmp_path_factory) -> Path:
    return write_fake_smplx(tmp_path_factory.mktemp("smplx") / "SMPLX_FAKE.npz")


@pytest.fixture(scope="module")
def model(model_path) -> SmplxBody:
    return SmplxBody(model_path)


def _random_params(model: SmplxBody, b: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    p = model.zero_params(b)
    span = model.pose_upper - model.pose_lower
    return p.with_(global_orient=0.3 * torch.randn(b, 3, generator=g),
                   transl=torch.randn(b, 3, generator=g) + torch.tensor([0.0, 0.0, 3.0]),
                   body_pose=model.pose_lower + span * torch.rand(b, 21, 3, generator=g),
                   shape=torch.randn(b, model.num_shape, generator=g))


def test_matches_the_smplx_package_forward(model, model_path):
    """Our subset-aware forward against smplx's own ``SMPLX.forward`` (the naive reference)."""
    b = 3
    params = _random_params(model, b, seed=1).with_(global_orient=torch.zeros(b, 3))
    ref_model = smplx.SMPLX(str(model_path), ext="npz", num_betas=10, use_pca=False, flat_hand_mean=True,
                            batch_size=b)
    with torch.no_grad():
        ref = ref_model(betas=params.shape, body_pose=params.body_pose.reshape(b, -1),
                        global_orient=torch.zeros(b, 3), transl=torch.zeros(b, 3))
        ours = model(params)
        pelvis_rest = ref_model(betas=params.shape, body_pose=torch.zeros(b, 63),
                                global_orient=torch.zeros(b, 3), transl=torch.zeros(b, 3)).joints[:, :1]
    to_cam = lambda x: (x - pelvis_rest) * torch.tensor([1.0, -1.0, -1.0]) + params.transl[:, None]
    torch.testing.assert_close(ours.vertices, to_cam(ref.vertices), atol=2e-5, rtol=0)
    idx = [KEYPOINT_JOINTS[n] for n in NAMES]
    torch.testing.assert_close(ours.keypoints, to_cam(ref.joints[:, idx]), atol=2e-5, rtol=0)


def test_shapes_limits_and_modes(model):
    assert model.num_vertices == V and tuple(model.faces.shape) == (F, 3) and model.num_shape == 10
    assert len(model.free_bones) == 21 and tuple(model.pose_lower.shape) == (21, 3)
    assert torch.all(model.pose_lower < model.pose_upper)
    left = [model.free_bones.index(n) for n in model.free_bones if n.startswith("left_")]
    right = [model.free_bones.index("right_" + model.free_bones[i][5:]) for i in left]
    torch.testing.assert_close(model.pose_lower[right, 0], model.pose_lower[left, 0])
    torch.testing.assert_close(model.pose_lower[right, 1:], -model.pose_upper[left, 1:])
    assert set(BodyFitConfig().modes) <= set(model.modes)  # the fit's default starts exist
    mirror = torch.tensor([1.0, -1.0, -1.0])
    for name, mode in model.modes.items():
        assert tuple(mode.shape) == (21, 3)
        assert torch.all(mode >= model.pose_lower) and torch.all(mode <= model.pose_upper)
        if name.endswith("+reach_left"):  # the mirror image of reaching with the right arm
            other = model.modes[name.replace("left", "right")]
            torch.testing.assert_close(mode[right], other[left] * mirror)
        elif not name.endswith("+reach_right"):
            torch.testing.assert_close(mode[right], mode[left] * mirror)
    out = model(model.zero_params(2))
    assert tuple(out.vertices.shape) == (2, V, 3) and tuple(out.keypoints.shape) == (2, 23, 3)
    assert tuple(out.joints.shape) == (2, len(model.joint_names), 3)
    for a, b, _ in model.capsules:
        assert a in model.joint_names and b in model.joint_names
    assert max(max(p) for p in model.capsule_pairs) < len(model.capsules)


def test_camera_frame_upright_and_facing_the_camera(model):
    params = model.zero_params(1)
    params = params.with_(body_pose=model.modes["standing"][None], transl=torch.tensor([[0.2, 0.1, 3.0]]))
    kp = model(params).keypoints[0]
    assert kp[INDEX["nose"], 1] < kp[INDEX["left_hip"], 1] - 0.5 < kp[INDEX["left_ankle"], 1] - 1.0
    ears = 0.5 * (kp[INDEX["left_ear"]] + kp[INDEX["right_ear"]])
    assert kp[INDEX["nose"], 2] < ears[2] - 0.05  # the face is toward the camera (-z)
    assert kp[INDEX["left_big_toe"], 2] < kp[INDEX["left_heel"], 2] - 0.1
    assert kp[INDEX["left_shoulder"], 0] > kp[INDEX["right_shoulder"], 0] + 0.2  # body's left = +x
    assert kp[INDEX["left_wrist"], 1] > kp[INDEX["left_shoulder"], 1] + 0.3  # arms hang down
    reach = model(params.with_(body_pose=model.modes["standing+reach_left"][None])).keypoints[0]
    arm = reach[INDEX["left_wrist"]] - reach[INDEX["left_shoulder"]]
    assert arm[2] < -0.4 and abs(float(arm[1])) < 0.15  # forward (toward the camera), shoulder height
    pelvis = model(params).joints[0, model.joint_names.index("pelvis")]
    torch.testing.assert_close(pelvis, params.transl[0])  # the origin is the pelvis
    # global_orient turns the body about the camera axes: pi about y shows its back
    back = model(params.with_(global_orient=torch.tensor([[0.0, np.pi, 0.0]]))).keypoints[0]
    assert back[INDEX["left_shoulder"], 0] < back[INDEX["right_shoulder"], 0]


def test_subset_and_gradients(model):
    params = _random_params(model, 2, seed=2)
    full = model(params)
    ids = torch.tensor([0, 17, 5000, 10474])
    sub = model(params, vertex_ids=ids)
    torch.testing.assert_close(sub.vertices, full.vertices[:, ids])
    torch.testing.assert_close(sub.keypoints, full.keypoints)
    empty = model(params, vertex_ids=torch.zeros(0, dtype=torch.long))
    assert empty.vertices.shape[1] == 0
    torch.testing.assert_close(empty.keypoints, full.keypoints)
    for at_rest in (False, True):
        leaves = [t.clone().requires_grad_(True) for t in (model.zero_params(2) if at_rest else params).tensors()]
        out = model(type(params)(*leaves), vertex_ids=ids)
        # a loss that no rotation leaves unchanged (a norm would have zero gradient at rest)
        g = torch.Generator().manual_seed(0)
        loss = sum((x * torch.randn(x.shape, generator=g)).sum() for x in (out.keypoints, out.vertices, out.joints))
        loss.backward()
        for name, t in zip(("global_orient", "transl", "body_pose", "shape"), leaves):
            assert torch.isfinite(t.grad).all(), name
            assert t.grad.abs().sum() > 0, name
        # every free bone moves some keypoint or vertex (toes move the toe keypoints)
        assert torch.all(leaves[2].grad.abs().sum(-1) > 0)


def test_regions(model):
    rest = model.v_template
    soles = model.region_vertex_ids("soles")
    assert len(soles) > 0 and rest[soles, 1].max() < rest[:, 1].min() + 0.03
    hands = model.region_vertex_ids("hands")
    assert len(hands) > 0 and torch.all(rest[hands, 0].abs() > 0.4)
    for region in ("seat", "thighs_back", "back"):
        ids = model.region_vertex_ids(region)
        assert len(ids) > 0
    with pytest.raises(ValueError, match="unknown contact region"):
        model.region_vertex_ids("elbows")


def test_missing_file_bad_file_and_missing_package(tmp_path, model_path, monkeypatch):
    with pytest.raises(ModelUnavailableError, match="not found.*smpl-x.is.tue.mpg.de"):
        SmplxBody(tmp_path / "SMPLX_NEUTRAL.npz")
    arrays = dict(np.load(model_path))
    del arrays["J_regressor"]
    np.savez(tmp_path / "broken.npz", **arrays)
    with pytest.raises(ModelUnavailableError, match="not a valid SMPL-X model file"):
        SmplxBody(tmp_path / "broken.npz")
    (tmp_path / "model.pkl").write_bytes(b"")
    with pytest.raises(ModelUnavailableError, match="only the .npz"):
        SmplxBody(tmp_path / "model.pkl")
    monkeypatch.setitem(sys.modules, "smplx", None)
    with pytest.raises(ModelUnavailableError, match=r"pip install \"holoscene\[smplx\]\""):
        SmplxBody(model_path)


def test_synthetic_bodies_and_fit_work_with_the_smplx_backend(model):
    bodies = generate_bodies(model, 4, seed=3)
    assert [b.pose_class for b in bodies] == list(POSE_CLASSES)
    rng = np.random.default_rng(4)
    for _ in range(5):  # the generator's reaching table for SMPL-X (no jitter): forward and up
        pose = sample_pose(model, "reaching", rng, jitter_deg=0.0)
        kp = model(model.zero_params(1).with_(body_pose=pose[None])).keypoints[0]
        ok = [(kp[INDEX[f"{s}_shoulder"], 2] - kp[INDEX[f"{s}_wrist"], 2] > 0.3)
              and (kp[INDEX[f"{s}_hip"], 1] - kp[INDEX[f"{s}_wrist"], 1] > 0.35) for s in ("left", "right")]
        assert any(ok)
    body = bodies[0]
    obs = observe(body, NoiseConfig(noise_px=0.0, drop_probability=0.0, swap_probability=0.0),
                  np.random.default_rng(0))
    quick = BodyFitConfig(stages=(
        BodyStage("torso", 10, free=("global_orient", "transl"), torso_only=True, joint_limits=0.0),
        BodyStage("all", 15, pose_prior=15.0, shape_prior=10.0, bending=0.5)), modes=("standing",))
    fit = fit_people(obs.detections(), model, quick).people[0]
    assert isinstance(fit, PersonFit)
    err = np.linalg.norm(fit.keypoints2d - body.keypoints2d, axis=1)
    assert np.median(err) < 10.0
    px = project(torch.from_numpy(fit.keypoints3d), body.intrinsics).numpy()
    np.testing.assert_allclose(px, fit.keypoints2d, atol=1e-3)


def test_standing_height_follows_the_scale_beta(model):
    """The fake model's beta 0 scales the template by 5 % per unit: the height must follow."""
    base = standing_height_m(model, torch.zeros(10))
    rest = model.v_template
    assert base == pytest.approx(float(rest[:, 1].max() - rest[:, 1].min()), rel=1e-5)
    shape = torch.zeros(10)
    shape[0] = 2.0
    assert standing_height_m(model, shape) / base == pytest.approx(1.1, rel=1e-5)


def test_cli_reconstructs_with_a_users_smplx_file(tmp_path, model_path, model, anny_body, capsys):
    import json

    from holoscene.cli import main

    example = Path(__file__).resolve().parents[2] / "examples" / "scene_sitting.json"
    out = tmp_path / "out"
    code = main(["reconstruct", "--detections", str(example), "--smplx-model", str(model_path),
                 "--out", str(out), "--no-check", "--stage1-only"])
    assert code == 0
    person = json.loads((out / "result.json").read_text())["people"][0]
    assert person["num_vertices"] == model.num_vertices != anny_body.num_vertices  # SMPL-X's mesh
    assert person["mean_keypoint_error_px"] < 40
    code = main(["fit-body", "--detections", str(example), "--smplx-model", str(tmp_path / "none.npz"),
                 "--out", str(tmp_path / "b")])
    err = capsys.readouterr().err
    assert code == 2 and "none.npz" in err and "smpl-x.is.tue.mpg.de" in err and "Traceback" not in err


def test_a_batch_worker_reconstructs_with_a_users_smplx_file(tmp_path, model_path, model, anny_body, capsys):
    """The Ray actor's class, called in this process: it loads the SMPL-X file once and every
    input gets that body; the command refuses a missing file before any Ray starts."""
    import json

    from holoscene.batch import BatchConfig
    from holoscene.batch.inputs import BatchInput
    from holoscene.batch.ray_runner import ReconstructWorker
    from holoscene.cli import main

    example = Path(__file__).resolve().parents[2] / "examples" / "scene_sitting.json"
    config = BatchConfig(check=False, stage2=False, smplx_model=str(model_path))
    worker = ReconstructWorker(str(tmp_path / "out"), config)
    assert worker.error is None and worker.body_model.num_vertices == model.num_vertices
    outcome = worker.run(BatchInput("sitting", example, None))
    assert outcome.status == "done", outcome.error
    person = json.loads((tmp_path / "out" / "sitting" / "result.json").read_text())["people"][0]
    assert person["num_vertices"] == model.num_vertices != anny_body.num_vertices
    broken = ReconstructWorker(str(tmp_path / "out2"), BatchConfig(smplx_model=str(tmp_path / "none.npz")))
    assert broken.error is not None and "none.npz" in broken.error.message
    code = main(["batch", str(example), "--out", str(tmp_path / "b"), "--smplx-model", str(tmp_path / "none.npz")])
    err = capsys.readouterr().err
    assert code == 2 and "none.npz" in err and "Traceback" not in err
