"""Stage I body fit: a body model fitted to one person's 2D keypoints (the paper's L_body).

SMPLify-X's recipe with our own pose prior (VPoser is non-commercial):

1. Depth from the torso: ``z = f * L3D / L2D`` with L the mean shoulder-hip edge length (3D from
   each start's rest pose, 2D from the detections).
2. Several starts fitted as one batch: one per pose mode (standing, sitting, crouching), each
   pulled toward its own mode, and, when the 2D shoulders are narrow relative to the torso, each
   also turned 180 degrees about the vertical. The start with the lowest final loss wins.
3. Stages (:class:`BodyStage`): translation and global orientation on the torso keypoints only,
   then all parameters with the pose-prior weight stepped down. L-BFGS with strong-Wolfe line
   search in every stage.

Losses are the pure functions of :mod:`holoscene.losses.body`. Pixel residuals are rescaled so
that the person's keypoint box has a diagonal of ``reference_size_px`` (500 px by default): the
same weights then work at any image resolution, and the Geman-McClure scale ``rho`` (100) is in
those rescaled pixels.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import torch

from holoscene.body.keypoints import INDEX, NAMES
from holoscene.body.model import BodyModel, BodyOutput, BodyParams, axis_angle_to_matrix
from holoscene.camera import Intrinsics, project
from holoscene.errors import FitError
from holoscene.io import Detections, PersonDetection
from holoscene.losses import body as L

logger = logging.getLogger(__name__)

Progress = Callable[[str, float], None]
PARAM_NAMES = ("global_orient", "transl", "body_pose", "shape")
TORSO = ("left_shoulder", "right_shoulder", "left_hip", "right_hip")
#: Limb keypoint pairs whose left/right labels a detector may swap (see swap_tolerant).
SWAPPABLE = tuple((INDEX[f"left_{p}"], INDEX[f"right_{p}"]) for p in (
    "elbow", "wrist", "knee", "ankle", "big_toe", "small_toe", "heel"))
_TORSO_EDGES = (("left_shoulder", "left_hip"), ("right_shoulder", "right_hip"))


@dataclass(frozen=True)
class BodyStage:
    """One L-BFGS stage: which parameters are free, which keypoints count, the prior weights.

    Weights multiply terms measured in rescaled px^2 (data), rad^2 (pose prior, limits), logit^2
    (shape) and m^2 (self-penetration).
    """

    name: str
    iterations: int
    free: tuple[str, ...] = PARAM_NAMES
    torso_only: bool = False
    pose_prior: float = 0.0
    shape_prior: float = 0.0
    joint_limits: float = 1e4
    bending: float = 0.0
    self_penetration: float = 0.0


def _default_stages() -> tuple[BodyStage, ...]:
    return (
        BodyStage("torso", 20, free=("global_orient", "transl"), torso_only=True, joint_limits=0.0),
        BodyStage("pose_strong", 30, free=("global_orient", "transl", "body_pose"), pose_prior=300.0,
                  bending=1.0, self_penetration=1e5),
        BodyStage("pose_medium", 30, pose_prior=60.0, shape_prior=20.0, bending=1.0, self_penetration=1e5),
        BodyStage("pose_weak", 30, pose_prior=15.0, shape_prior=10.0, bending=0.5, self_penetration=1e5),
    )


@dataclass(frozen=True)
class BodyFitConfig:
    """Everything that sets the Stage I body fit (saved beside every result).

    Attributes:
        stages: the L-BFGS stages in order.
        rho: Geman-McClure scale (rescaled px); PROX/SMPLify-X use 100 px.
        reference_size_px: the person's keypoint-box diagonal after rescaling.
        modes: starting pose modes, names of ``model.modes``.
        keep_starts: after the first stage that frees the pose, only this many starts (the
            lowest losses) go on: a cheap screen of many starts, then a full fit of a few.
        swap_tolerant: forgive left/right swaps of limb keypoint pairs (elbows, wrists, knees,
            ankles, feet), a common detector failure: each pair costs the cheaper assignment.
        flip_ratio: also try the body turned 180 degrees when 2D shoulder width / 2D torso length
            is below this (or the shoulders are not both visible).
        min_visible: a person needs this many visible keypoints, at least two of them on the
            torso, or it is skipped.
        lbfgs_lr, lbfgs_history: L-BFGS initial step and memory.
        torch_threads: intra-op threads during the fit. The tensors are small, so one thread
            is as fast as two on an idle machine and many times faster on a loaded one (measured:
            6 s vs 30-55 s per body at load 8 on 2 cores); 0 keeps torch's setting.
        default_focal_per_diagonal: None (the default) fits with the detections' intrinsics as
            parsed. A number: when the detections carry no camera (``camera_given`` False), fit
            with f = this x the image diagonal instead of :func:`Intrinsics.default_for_image`'s
            (:data:`holoscene.camera.DEFAULT_FOCAL_PER_DIAGONAL`, 0.6 since 2026-12-25, a phone's
            26 mm equivalent; the diagonal before, a horizontal field of view of 44-47 degrees).
            The depth scales with f, so the default's error is the body's depth error (issue
            17). Stage I only: the scene's camera (Stage II, ``result.json``) keeps the parsed
            intrinsics.
        walking_starts: False (the default): the starts are ``modes`` only. True: two more
            starts, ``walking_left`` and ``walking_right`` (:func:`walking_modes`: standing, arms
            down, one thigh swung forward with its knee bent, the other leg straight), whose
            asymmetric legs no symmetric mode reaches under its pose prior (issue 17: walking
            bodies were fitted standing or sitting). Backends without a table keep ``modes``.
    """

    stages: tuple[BodyStage, ...] = field(default_factory=_default_stages)
    rho: float = 100.0
    reference_size_px: float = 500.0
    modes: tuple[str, ...] = tuple(f"{legs}{arms}" for legs in ("standing", "sitting", "crouching")
                                   for arms in ("", "+reach_left", "+reach_right", "+reach_both"))
    keep_starts: int = 3
    swap_tolerant: bool = True
    flip_ratio: float = 0.4
    min_visible: int = 6
    lbfgs_lr: float = 1.0
    lbfgs_history: int = 20
    torch_threads: int = 1
    default_focal_per_diagonal: float | None = None
    walking_starts: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class PersonFit:
    """One fitted person (the winning start).

    Attributes:
        index: the person's index in the detections.
        params: batch of one.
        vertices: (V, 3) camera frame, metres; faces: (F, 3).
        keypoints3d: (23, 3) camera frame, metres, internal order; keypoints2d: (23, 2) px.
        keypoint_error_px: (23,) reprojection error per keypoint, NaN where the detection is missing.
        stage_losses / stage_seconds: per stage name, the winning start's loss and the time.
        evaluations: closure evaluations over all stages; mode / flipped: the winning start.
        shape_summary: readable shape (e.g. Anny phenotype values).
        others: the other starts that reached the last stage, best first, each as its own
            PersonFit (their ``others`` empty): the scene may prefer one (Stage II's seat test).
    """

    index: int
    params: BodyParams
    vertices: np.ndarray
    faces: np.ndarray
    keypoints3d: np.ndarray
    keypoints2d: np.ndarray
    keypoint_error_px: np.ndarray
    stage_losses: dict[str, float]
    stage_seconds: dict[str, float]
    evaluations: int
    mode: str
    flipped: bool
    start_losses: dict[str, float]
    shape_summary: dict
    others: tuple[PersonFit, ...] = ()


@dataclass(frozen=True)
class SkippedPerson:
    index: int
    reason: str


@dataclass(frozen=True)
class BodyFitResult:
    people: tuple[PersonFit | SkippedPerson, ...]
    config: BodyFitConfig
    seconds: float


@dataclass(frozen=True)
class _Target:
    keypoints: torch.Tensor  # (K, 3)
    torso_weights: torch.Tensor  # (K,)
    all_weights: torch.Tensor  # (K,)
    scale: float


def _skip_reason(kps: np.ndarray, config: BodyFitConfig) -> str | None:
    visible = kps[:, 2] > 0
    torso = sum(bool(visible[INDEX[n]]) for n in TORSO)
    if visible.sum() < config.min_visible:
        return f"too few visible keypoints: {int(visible.sum())} < {config.min_visible}"
    if torso < 2:
        return f"too few visible torso keypoints (shoulders, hips): {torso} < 2"
    return None


def _make_target(kps: np.ndarray, config: BodyFitConfig) -> _Target:
    visible = kps[:, 2] > 0
    pts = kps[visible, :2]
    diag = float(np.linalg.norm(pts.max(0) - pts.min(0)))
    scale = config.reference_size_px / max(diag, 1.0)
    torso = torch.zeros(len(NAMES))
    torso[[INDEX[n] for n in TORSO]] = 1.0
    return _Target(torch.tensor(kps, dtype=torch.float32), torso, torch.ones(len(NAMES)), scale)


def _needs_flip(kps: np.ndarray, config: BodyFitConfig) -> bool:
    ls, rs = kps[INDEX["left_shoulder"]], kps[INDEX["right_shoulder"]]
    if ls[2] <= 0 or rs[2] <= 0:
        return True
    lengths = [np.linalg.norm(kps[INDEX[a], :2] - kps[INDEX[b], :2]) for a, b in _TORSO_EDGES
               if kps[INDEX[a], 2] > 0 and kps[INDEX[b], 2] > 0]
    if not lengths:
        return True
    return float(np.linalg.norm(ls[:2] - rs[:2])) < config.flip_ratio * float(np.mean(lengths))


def _edge_lengths(points: torch.Tensor, kps: np.ndarray) -> tuple[torch.Tensor, float]:
    """Mean length of the visible torso edges: ((B,) for (B, K, D) model points, detection px)."""
    edges = [(INDEX[a], INDEX[b]) for a, b in _TORSO_EDGES if kps[INDEX[a], 2] > 0 and kps[INDEX[b], 2] > 0]
    if not edges:  # no complete shoulder-hip edge: use every pair of visible keypoints
        vis = np.nonzero(kps[:, 2] > 0)[0]
        edges = [(int(i), int(j)) for n, i in enumerate(vis) for j in vis[n + 1:]]
    ia, ib = torch.tensor([a for a, _ in edges]), torch.tensor([b for _, b in edges])
    model_len = (points[:, ia, :2] - points[:, ib, :2]).norm(dim=-1).mean(-1)
    det_len = float(np.mean([np.linalg.norm(kps[a, :2] - kps[b, :2]) for a, b in edges]))
    return model_len, max(det_len, 1.0)


def initial_params(model: BodyModel, kps: np.ndarray, intr: Intrinsics, modes: torch.Tensor,
                   flipped: torch.Tensor) -> BodyParams:
    """Starting parameters for B starts: each mode's pose, mean shape, depth from torso length.

    Args:
        kps: (K, 3) detections (px, confidence); modes: (B, NB, 3); flipped: (B,) bool, turned
            180 degrees about the camera's vertical axis.

    Returns:
        BodyParams (B starts) whose visible torso keypoints project onto the detections' torso
        centre at depth ``f * L3D / L2D``.
    """
    b = modes.shape[0]
    params = model.zero_params(b)
    params.body_pose = modes.clone()
    params.global_orient[flipped, 1] = math.pi
    with torch.no_grad():
        rest = model(params, vertex_ids=torch.zeros(0, dtype=torch.long)).keypoints  # (B, K, 3)
    model_len, det_len = _edge_lengths(rest, kps)
    depth = 0.5 * (intr.fx + intr.fy) * model_len / det_len  # (B,)
    torso = [INDEX[n] for n in TORSO if kps[INDEX[n], 2] > 0]
    c2 = kps[torso, :2].mean(0)
    c3 = rest[:, torso].mean(1)
    centre = torch.stack([(c2[0] - intr.cx) / intr.fx * depth, (c2[1] - intr.cy) / intr.fy * depth, depth], -1)
    params.transl = (centre - c3).to(torch.float32)
    return params


#: An extra objective added to a stage (Stage II's joint terms): (params, posed output) -> (B,).
ExtraTerm = Callable[[BodyParams, BodyOutput], torch.Tensor]


@dataclass(frozen=True)
class BodyProblem:
    """What a stage's objective needs besides the parameters (built by :func:`make_problem`).

    ``vertex_ids`` are the vertices posed in every evaluation and handed to an extra term
    (empty for Stage I, which needs only keypoints and joints).
    """

    model: BodyModel
    target: _Target
    intr: Intrinsics
    modes: torch.Tensor  # (B, NB, 3)
    capsules: tuple[tuple[int, int, float], ...]
    rho: float
    vertex_ids: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    swap_pairs: tuple[tuple[int, int], ...] = ()


def make_problem(model: BodyModel, keypoints: np.ndarray, intr: Intrinsics, config: BodyFitConfig,
                 modes: torch.Tensor, vertex_ids: torch.Tensor | None = None) -> BodyProblem:
    """The objective's fixed data for one person: (K, 3) detections, (B, NB, 3) modes."""
    capsules = tuple((model.joint_names.index(a), model.joint_names.index(b), r) for a, b, r in model.capsules)
    ids = torch.zeros(0, dtype=torch.long) if vertex_ids is None else vertex_ids
    pairs = SWAPPABLE if config.swap_tolerant else ()
    return BodyProblem(model, _make_target(keypoints, config), intr, modes, capsules, config.rho, ids, pairs)


def _rigidly_moved(local: BodyOutput, params: BodyParams) -> BodyOutput:
    """``local`` (posed with zero global rotation and translation) moved by params' global part."""
    rot = axis_angle_to_matrix(params.global_orient)
    move = lambda x: x @ rot.transpose(1, 2) + params.transl[:, None, :]
    return BodyOutput(vertices=move(local.vertices), keypoints=move(local.keypoints), joints=move(local.joints))


def stage_loss(problem: BodyProblem, params: BodyParams, stage: BodyStage,
               extra: ExtraTerm | None = None, local: BodyOutput | None = None) -> torch.Tensor:
    """The within-body objective of one stage for every start, plus ``extra``: (B,).

    ``local``: the body already posed with zero global rotation and translation, for stages
    that free only the global rotation and translation (then the model is not evaluated).
    """
    model, target = problem.model, problem.target
    out = model(params, vertex_ids=problem.vertex_ids) if local is None else _rigidly_moved(local, params)
    px = project(out.keypoints, problem.intr)
    weights = target.torso_weights if stage.torso_only else target.all_weights
    if problem.swap_pairs and not stage.torso_only:
        loss = L.keypoint_reprojection_swap_tolerant(px, target.keypoints, weights, problem.rho,
                                                     target.scale, problem.swap_pairs)
    else:
        loss = L.keypoint_reprojection(px, target.keypoints, weights, problem.rho, target.scale)
    if stage.pose_prior:
        loss = loss + stage.pose_prior * L.pose_mode_prior(params.body_pose, problem.modes)
    if stage.shape_prior:
        loss = loss + stage.shape_prior * L.shape_prior(params.shape)
    if stage.joint_limits:
        loss = loss + stage.joint_limits * L.joint_limits(params.body_pose, model.pose_lower, model.pose_upper)
    if stage.bending:
        loss = loss + stage.bending * L.bending_prior(params.body_pose, model.bending)
    if stage.self_penetration:
        loss = loss + stage.self_penetration * L.self_penetration(out.joints, problem.capsules,
                                                                  model.capsule_pairs)
    if extra is not None:
        loss = loss + extra(params, out)
    return loss


def run_stage(problem: BodyProblem, params: BodyParams, stage: BodyStage, config: BodyFitConfig,
              extra: ExtraTerm | None = None) -> tuple[BodyParams, torch.Tensor, int]:
    """Minimise one stage (+ ``extra``) with L-BFGS (strong Wolfe).

    Returns (params, per-start loss, evaluations). Stage II calls this with the joint terms as
    ``extra`` and a smaller ``config.lbfgs_lr``.
    """
    leaves = {n: t.detach().clone().requires_grad_(n in stage.free)
              for n, t in zip(PARAM_NAMES, params.tensors())}
    current = BodyParams(**leaves)
    local = None
    if set(stage.free) <= {"global_orient", "transl"}:  # rigid stage: pose the body once
        with torch.no_grad():
            zero = current.with_(global_orient=torch.zeros_like(current.global_orient),
                                 transl=torch.zeros_like(current.transl))
            local = problem.model(zero, vertex_ids=problem.vertex_ids)
    opt = torch.optim.LBFGS([leaves[n] for n in stage.free], lr=config.lbfgs_lr, max_iter=stage.iterations,
                            history_size=config.lbfgs_history, line_search_fn="strong_wolfe",
                            tolerance_grad=1e-7, tolerance_change=1e-9)
    evaluations = 0

    def closure() -> torch.Tensor:
        nonlocal evaluations
        evaluations += 1
        opt.zero_grad()
        loss = stage_loss(problem, current, stage, extra, local).sum()
        loss.backward()
        return loss

    try:
        opt.step(closure)
    except RuntimeError as err:  # the line search's step overflowed float (a gradient blew up)
        raise FitError(f"stage {stage.name}: the L-BFGS step diverged ({err})") from err
    with torch.no_grad():
        final = stage_loss(problem, current, stage, extra, local)
    if not torch.isfinite(final).any():
        raise FitError(f"stage {stage.name}: every start diverged (non-finite loss)")
    return current.detach(), final, evaluations


#: Walking starts per backend, a gait's mid-swing (textbook values, not fitted to a benchmark:
#: swing hip flexed 30 degrees, swing knee 60, stance hip extended 10): (swing hip, swing knee,
#: stance hip) bones of the left swing and their xyz rotations (radians) in the backend's axes;
#: the right swing is the mirror image (y, z negated on the other side's bones).
_WALKING: dict[str, tuple[tuple[str, tuple[float, float, float]], ...]] = {
    "anny": (("upperleg01.L", (math.radians(-30.0), 0.0, 0.0)), ("lowerleg01.L", (math.radians(60.0), 0.0, 0.0)),
             ("upperleg01.R", (math.radians(10.0), 0.0, 0.0))),
}


def walking_modes(model: BodyModel) -> dict[str, torch.Tensor]:
    """``{"walking_left": (NB, 3), "walking_right": (NB, 3)}`` poses (radians): the model's
    ``"standing"`` mode with the legs of :data:`_WALKING`; empty for a backend without a table."""
    if model.name not in _WALKING:
        return {}
    out = {}
    for name, mirror in (("walking_left", False), ("walking_right", True)):
        pose = model.modes["standing"].clone()
        for bone, xyz in _WALKING[model.name]:
            value = torch.tensor(xyz, dtype=pose.dtype)
            if mirror:
                bone = bone[:-2] + (".R" if bone.endswith(".L") else ".L")
            if bone.endswith(".R"):
                value = value * torch.tensor([1.0, -1.0, -1.0], dtype=pose.dtype)
            pose[model.free_bones.index(bone)] = value
        out[name] = pose
    return out


def _starts(model: BodyModel, kps: np.ndarray, config: BodyFitConfig) -> tuple[list[str], torch.Tensor, torch.Tensor]:
    unknown = [m for m in config.modes if m not in model.modes]
    if unknown:
        raise ValueError(f"unknown pose modes {unknown}; the {model.name} model has {sorted(model.modes)}")
    table = {**model.modes, **walking_modes(model)} if config.walking_starts else model.modes
    mode_names = tuple(config.modes) + tuple(m for m in table if m not in model.modes)
    orientations = (False, True) if _needs_flip(kps, config) else (False,)
    names = [f"{m}{'+flipped' if f else ''}" for f in orientations for m in mode_names]
    modes = torch.stack([table[m] for _ in orientations for m in mode_names])
    flipped = torch.tensor([f for f in orientations for _ in mode_names])
    return names, modes, flipped


def fit_person(person: PersonDetection, intr: Intrinsics, model: BodyModel,
               config: BodyFitConfig = BodyFitConfig(), progress: Progress | None = None,
               index: int = 0) -> PersonFit | SkippedPerson:
    """Fit ``model`` to one person's keypoints; see the module docstring for the recipe."""
    kps = person.keypoints
    reason = _skip_reason(kps, config)
    if reason is not None:
        logger.info("person %d skipped: %s", index, reason)
        return SkippedPerson(index, reason)
    names, modes, flipped = _starts(model, kps, config)
    problem = make_problem(model, kps, intr, config, modes)
    params = initial_params(model, kps, intr, modes, flipped)
    stage_losses, stage_seconds, evaluations = {}, {}, 0
    per_start = None
    for i, stage in enumerate(config.stages):
        t0 = time.perf_counter()
        params, per_start, n = run_stage(problem, params, stage, config)
        evaluations += n
        if "body_pose" in stage.free and len(names) > config.keep_starts:
            keep = torch.nan_to_num(per_start, nan=math.inf).argsort()[:config.keep_starts]
            names = [names[int(k)] for k in keep]
            flipped, per_start = flipped[keep], per_start[keep]
            params = BodyParams(*(t[keep] for t in params.tensors()))
            problem = replace(problem, modes=problem.modes[keep])
        stage_seconds[stage.name] = time.perf_counter() - t0
        stage_losses[stage.name] = float(torch.nan_to_num(per_start, nan=math.inf).min())
        if progress is not None:
            progress(stage.name, (i + 1) / len(config.stages))
    if per_start is None:
        raise ValueError("config.stages is empty")
    order = torch.nan_to_num(per_start, nan=math.inf).argsort().tolist()
    losses = dict(zip(names, per_start.tolist()))
    others = tuple(_person_result(problem, params.select(k), index, names[k], bool(flipped[k]), losses,
                                  stage_losses, stage_seconds, evaluations)
                   for k in order[1:] if math.isfinite(float(per_start[k])))
    best = order[0]
    return replace(_person_result(problem, params.select(best), index, names[best], bool(flipped[best]),
                                  losses, stage_losses, stage_seconds, evaluations), others=others)


def _person_result(problem: BodyProblem, params: BodyParams, index: int, mode: str, flipped: bool,
                   start_losses: dict[str, float], stage_losses: dict[str, float],
                   stage_seconds: dict[str, float], evaluations: int) -> PersonFit:
    model = problem.model
    with torch.no_grad():
        out = model(params)
        px = project(out.keypoints, problem.intr)[0]
    target = problem.target.keypoints
    err = (px - target[:, :2]).norm(dim=-1).numpy().astype(np.float64)
    err[target[:, 2].numpy() <= 0] = np.nan
    return PersonFit(
        index=index, params=params, vertices=out.vertices[0].numpy().astype(np.float64),
        faces=model.faces.numpy().astype(np.int64), keypoints3d=out.keypoints[0].numpy().astype(np.float64),
        keypoints2d=px.numpy().astype(np.float64), keypoint_error_px=err, stage_losses=stage_losses,
        stage_seconds=stage_seconds, evaluations=evaluations, mode=mode.replace("+flipped", ""),
        flipped=flipped, start_losses=start_losses, shape_summary=model.shape_summary(params.shape[0]))


def fit_people(detections: Detections, model: BodyModel, config: BodyFitConfig = BodyFitConfig(),
               progress: Progress | None = None) -> BodyFitResult:
    """Fit one body per detected person (the paper instantiates one body model per person).

    A person with too few visible keypoints is returned as :class:`SkippedPerson` with the
    reason; the others still fit. ``progress(stage, fraction)`` is called after every stage with
    the overall fraction done.
    """
    t0 = time.perf_counter()
    n = max(len(detections.people), 1)
    intr = fit_intrinsics(detections, config)
    results: list[PersonFit | SkippedPerson] = []
    with torch_threads(config.torch_threads):
        for i, person in enumerate(detections.people):
            def person_progress(stage: str, fraction: float, i: int = i) -> None:
                if progress is not None:
                    progress(f"person {i}: {stage}", (i + fraction) / n)

            results.append(fit_person(person, intr, model, config, person_progress, index=i))
    return BodyFitResult(tuple(results), config, time.perf_counter() - t0)


def fit_intrinsics(detections: Detections, config: BodyFitConfig) -> Intrinsics:
    """The camera Stage I fits with: the detections' intrinsics, or, when they carry no camera
    and ``config.default_focal_per_diagonal`` is set, f = that x the image diagonal (px),
    principal point unchanged."""
    intr = detections.intrinsics
    if config.default_focal_per_diagonal is None or detections.camera_given:
        return intr
    if not config.default_focal_per_diagonal > 0:
        raise ValueError(f"default_focal_per_diagonal must be > 0, got {config.default_focal_per_diagonal}")
    f = config.default_focal_per_diagonal * math.hypot(intr.width, intr.height)
    return replace(intr, fx=f, fy=f)


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Temporarily set torch's intra-op thread count (process-wide); 0 leaves it alone."""
    if n <= 0:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
