"""Stage I body-fit benchmark on synthetic ground truth (``holoscene.synth.body``).

    python benchmarks/body_fit.py                 # 50 bodies x noise 0, 3, 8 px, Anny
    python benchmarks/body_fit.py --n 8 --noise 3 # a quick look
    python benchmarks/body_fit.py --smplx-model SMPLX_NEUTRAL.npz   # your own SMPL-X file

``--n`` bodies are drawn once (pose classes standing / sitting / reaching / crouching in turn,
so 50 gives 13/13/12/12) and each is observed at every noise level with the same dropped and
swapped keypoints and the same noise directions (scaled by the level): the levels are a paired
comparison. Noise is the standard deviation of the Gaussian on each pixel coordinate; 5 % of the
keypoints are dropped and 20 % of the bodies have one left/right pair swapped.

Metrics (:mod:`holoscene.metrics`), over the 23 internal keypoints (COCO-17 + feet), camera frame:
PJE and V2V (mm, no alignment), PJE@z (PJE after scaling the fit about the camera centre so that
its pelvis has the true depth: what a perfect depth anchor would leave), p-PJE and p-V2V (mm, after similarity Procrustes), depth (signed
error of the pelvis = hip midpoint, mm; negative = too close to the camera), 2D (px, the fitted
keypoints' projections against the noise-free true projections), height (|fitted - true| standing
height of the shape, cm), time (median wall time of ``fit_people`` per body, s), evals (median
L-BFGS closure evaluations), mode (fraction whose winning start has the class's legs, standing
for reaching, and reaching arms exactly for the reaching class).

Then the sensitivity to the default focal length: a subset at 3 px noise refitted without the
camera in the detections (``Intrinsics.default_for_image``: f = 0.6 x the image diagonal = 960 px
instead of the true 1000 px; 1600 px, the whole diagonal, before 2026-12-25).

Stratified (issue 17): ``--stratified [--first-seed S --n N]`` fits one body per seed drawn by
:func:`holoscene.synth.body.sample_stratified_body` (field of view 40-90 degrees, the camera given
or not, images 640 x 480 to 4000 x 3000, camera 0.6-2.2 m high, pitch -5 to 35, roll +-8 degrees,
people 80-800 px tall, noise 0 / 4 / 8 px, 0-4 missing keypoints, swaps, occluded legs; pose
classes standing, sitting, crouching, reaching, walking; see ``StratifiedConfig``) and prints one
table per stratum dimension (one row per stratum, then all): PJE and p-PJE (mm), depth (signed
error of the pelvis depth, % of the true depth; negative = too near), |depth| (%), 2D (px),
mode (% whose fitted hip and knee angles, both sides, are within 30 degrees of the truth:
:func:`leg_angles_deg`), the median wall time per body (s) and that time as a multiple of a
reference timed in the same run (one full Anny forward + backward, batch 1, median of 20).

    python benchmarks/body_fit.py --stratified                      # held out: seeds 1000-1059
    python benchmarks/body_fit.py --stratified --first-seed 0 --n 60  # tuning: seeds 0-59

**Held-out seeds: 1000 and up (the default ``--first-seed 1000 --n 60``). Tune on seeds 0-999
only; never choose a setting on the held-out range.**
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's holoscene

from machine_info import machine_line  # benchmarks/machine_info.py

from holoscene import metrics
from holoscene.body.keypoints import INDEX
from holoscene.body.model import BodyModel
from holoscene.camera import Intrinsics
from holoscene.fit_body import BodyFitConfig, PersonFit, fit_intrinsics, fit_people
from holoscene.io import parse_detections
from holoscene.synth.body import (
    POSE_CLASSES,
    STRATUM_DIMENSIONS,
    NoiseConfig,
    StratifiedBody,
    StratifiedConfig,
    SynthBody,
    SynthConfig,
    generate_bodies,
    observe,
    sample_stratified_body,
    standing_height_m,
)

logger = logging.getLogger("body_fit")
HIPS = [INDEX["left_hip"], INDEX["right_hip"]]
PELVIS_MASK = np.isin(np.arange(23), HIPS)
EXPECTED_LEGS = {"standing": "standing", "reaching": "standing", "sitting": "sitting",
                 "crouching": "crouching"}


def mode_matches(pose_class: str, mode: str) -> bool:
    """Whether a winning start ``mode`` ("legs" or "legs+reach_...") fits the true pose class:
    the class's legs, and reaching arms exactly for the reaching class."""
    legs, _, arms = mode.partition("+")
    return legs == EXPECTED_LEGS[pose_class] and (arms.startswith("reach") == (pose_class == "reaching"))


@dataclass(frozen=True)
class Record:
    """One fitted body's errors (see the module docstring for units)."""

    index: int
    pose_class: str
    noise_px: float
    focal: str
    pje: float
    pje_at_depth: float
    p_pje: float
    v2v: float
    p_v2v: float
    depth: float
    err2d: float
    height_cm: float
    seconds: float
    cpu_seconds: float
    evaluations: int
    mode_ok: bool
    flipped: bool
    swapped: bool


def evaluate(model: BodyModel, body: SynthBody, fit: PersonFit, noise: float, focal: str,
             seconds: tuple[float, float], swapped: bool) -> Record:
    """Compare one fit against its ground truth. ``seconds``: (wall, process CPU) time."""
    height = standing_height_m(model, fit.params.shape[0])
    return Record(
        index=-1, pose_class=body.pose_class, noise_px=noise, focal=focal,
        pje=metrics.pje_mm(fit.keypoints3d, body.keypoints3d),
        pje_at_depth=metrics.depth_corrected_pje_mm(fit.keypoints3d, body.keypoints3d, PELVIS_MASK),
        p_pje=metrics.p_pje_mm(fit.keypoints3d, body.keypoints3d),
        v2v=metrics.v2v_mm(fit.vertices, body.vertices),
        p_v2v=metrics.p_v2v_mm(fit.vertices, body.vertices),
        depth=metrics.depth_error_mm(fit.keypoints3d[HIPS], body.keypoints3d[HIPS]),
        err2d=metrics.keypoint_error_px(fit.keypoints2d, body.keypoints2d),
        height_cm=abs(height - body.height_m) * 100.0, seconds=seconds[0], cpu_seconds=seconds[1], evaluations=fit.evaluations,
        mode_ok=mode_matches(body.pose_class, fit.mode), flipped=fit.flipped, swapped=swapped)


def fit_one(model: BodyModel, body: SynthBody, noise: float, seed: int, index: int,
            default_focal: bool = False) -> Record | None:
    """Observe ``body`` at ``noise`` px, fit it, evaluate. None when the fit skipped the person."""
    obs = observe(body, NoiseConfig(noise_px=noise), np.random.default_rng([seed, index]))
    document = dict(obs.document)
    if default_focal:
        document.pop("camera")
    detections = parse_detections(document)
    t0, c0 = time.perf_counter(), time.process_time()
    result = fit_people(detections, model, BodyFitConfig())
    seconds = (time.perf_counter() - t0, time.process_time() - c0)
    fit = result.people[0]
    if not isinstance(fit, PersonFit):
        logger.warning("body %d skipped: %s", index, fit.reason)
        return None
    rec = evaluate(model, body, fit, noise, "default" if default_focal else "true", seconds, bool(obs.swapped))
    return Record(**{**rec.__dict__, "index": index})


def _row(label: str, recs: list[Record]) -> str:
    a = lambda name: np.array([getattr(r, name) for r in recs], dtype=float)
    return (f"{label:<22}{len(recs):>4}{a('pje').mean():>8.0f}{a('pje_at_depth').mean():>7.0f}"
            f"{a('p_pje').mean():>8.0f}"
            f"{a('v2v').mean():>8.0f}{a('p_v2v').mean():>8.0f}{a('depth').mean():>+9.0f}"
            f"{np.abs(a('depth')).mean():>8.0f}{a('err2d').mean():>7.1f}{a('height_cm').mean():>7.1f}"
            f"{np.median(a('seconds')):>7.2f}{np.median(a('cpu_seconds')):>7.2f}{np.median(a('evaluations')):>7.0f}{a('mode_ok').mean():>6.2f}")


HEADER = (f"{'noise / class':<22}{'n':>4}{'PJE':>8}{'PJE@z':>7}{'p-PJE':>8}{'V2V':>8}{'p-V2V':>8}{'depth':>9}"
          f"{'|depth|':>8}{'2D px':>7}{'|dh|cm':>7}{'t s':>7}{'cpu s':>7}{'evals':>7}{'mode':>6}")


def print_table(records: list[Record], noise_levels: list[float]) -> None:
    print(HEADER)
    for noise in noise_levels:
        at = [r for r in records if r.noise_px == noise and r.focal == "true"]
        for cls in POSE_CLASSES:
            sub = [r for r in at if r.pose_class == cls]
            if sub:
                print(_row(f"{noise:g} px {cls}", sub))
        if at:
            print(_row(f"{noise:g} px all", at))
            swapped = [r for r in at if r.swapped]
            if swapped:
                print(_row(f"{noise:g} px with a swap", swapped))
        print()


def print_focal(records: list[Record]) -> None:
    true = {r.index: r for r in records if r.focal == "true" and r.noise_px == 3.0}
    default = [r for r in records if r.focal == "default"]
    paired = [true[r.index] for r in default if r.index in true]
    if not default:
        return
    cfg = SynthConfig()
    default_f = Intrinsics.default_for_image(*cfg.image_size).fx
    print(f"focal-length sensitivity (3 px noise, same bodies): true f = {cfg.focal_px:g} px vs "
          f"default f = {default_f:g} px (0.6 x the image diagonal)")
    print(HEADER)
    print(_row("true f", paired))
    print(_row("default f (diagonal)", default))


TARGETS = {"p_pje": 50.0, "pje": 250.0, "err2d": 5.0, "seconds": 2.0}  # issue 2, at 3 px noise


def print_targets(records: list[Record]) -> None:
    at = [r for r in records if r.noise_px == 3.0 and r.focal == "true"]
    if not at:
        return
    values = {"p_pje": np.mean([r.p_pje for r in at]), "pje": np.mean([r.pje for r in at]),
              "err2d": np.mean([r.err2d for r in at]), "seconds": np.median([r.seconds for r in at])}
    parts = [f"{k} {values[k]:.1f} (target <= {t:g}: {'met' if values[k] <= t else 'NOT met'})"
             for k, t in TARGETS.items()]
    cpu = np.median([r.cpu_seconds for r in at])
    print("targets at 3 px: " + "; ".join(parts) + f"; (median process CPU time {cpu:.2f} s)")
    print()


# ---------------------------------------------------------------------------------------------
# Stratified benchmark (issue 17)
# ---------------------------------------------------------------------------------------------

STRATIFIED_FIRST_SEED = 1000  # held out: seeds >= 1000; tuning: seeds 0-999
STRATIFIED_N = 60
MODE_TOLERANCE_DEG = 30.0
_LEG_TRIPLES = tuple((f"{s}_{a}", f"{s}_{b}", f"{s}_{c}") for a, b, c in
                     (("shoulder", "hip", "knee"), ("hip", "knee", "ankle")) for s in ("left", "right"))


def leg_angles_deg(keypoints3d: np.ndarray) -> np.ndarray:
    """(4,) degrees: the left and right hip angles (shoulder-hip-knee) and the left and right knee
    angles (hip-knee-ankle) of (23, 3) keypoints (any frame); 180 = straight, about 90 = sitting."""
    out = []
    for a, b, c in _LEG_TRIPLES:
        u = keypoints3d[INDEX[a]] - keypoints3d[INDEX[b]]
        v = keypoints3d[INDEX[c]] - keypoints3d[INDEX[b]]
        cos = float(u @ v / max(np.linalg.norm(u) * np.linalg.norm(v), 1e-12))
        out.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    return np.array(out)


def pose_mode_right(fit_kp3d: np.ndarray, true_kp3d: np.ndarray, tol_deg: float = MODE_TOLERANCE_DEG) -> bool:
    """Whether every hip and knee angle of the fit is within ``tol_deg`` of the truth (issue 17's
    "pose mode right"). (23, 3) keypoints each."""
    return bool(np.all(np.abs(leg_angles_deg(fit_kp3d) - leg_angles_deg(true_kp3d)) <= tol_deg))


def anny_reference_ms(model: BodyModel, repeats: int = 20) -> float:
    """Median milliseconds of one full forward and backward of ``model`` (batch 1, standing
    mode): the machine reference printed beside the times (machines differ by 2-3x)."""
    params = model.zero_params(1)
    params.body_pose = model.modes["standing"][None].clone().requires_grad_(True)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        model(params).vertices.sum().backward()
        times.append(time.perf_counter() - t)
    return 1000 * float(np.median(times))


@dataclass(frozen=True)
class StratRecord:
    """One stratified fit's errors: mm, signed % of the true pelvis depth, px, s."""

    seed: int
    strata: dict
    pje: float
    p_pje: float
    depth_pct: float
    err2d: float
    mode_ok: bool
    seconds: float
    cpu_seconds: float
    person_px: float
    fit_height_m: float
    true_height_m: float
    fit_mode: str
    fov_deg: float
    focal_ratio: float  # focal length the fit used / the true one
    fit_leg_angles: list
    true_leg_angles: list
    start_losses: dict  # the final loss of each start that went on to the last stage


def fit_stratified(model: BodyModel, sb: StratifiedBody, config: BodyFitConfig,
                   camera_always_given: bool = False) -> StratRecord | None:
    """Fit one stratified body's detections and compare with its truth; None when skipped.
    ``camera_always_given``: put the true camera into every document (a diagnosis: the strata
    then still say whether the sampler gave it)."""
    document = dict(sb.observation.document)
    if camera_always_given:
        intr = sb.body.intrinsics
        document["camera"] = {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy}
    detections = parse_detections(document)
    t0, c0 = time.perf_counter(), time.process_time()
    result = fit_people(detections, model, config)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    fit = result.people[0]
    if not isinstance(fit, PersonFit):
        logger.warning("seed %d skipped: %s", sb.seed, fit.reason)
        return None
    body = sb.body
    true_z = float(body.keypoints3d[HIPS, 2].mean())
    depth_mm = metrics.depth_error_mm(fit.keypoints3d[HIPS], body.keypoints3d[HIPS])
    return StratRecord(
        seed=sb.seed, strata=sb.strata.as_dict(), pje=metrics.pje_mm(fit.keypoints3d, body.keypoints3d),
        p_pje=metrics.p_pje_mm(fit.keypoints3d, body.keypoints3d), depth_pct=100.0 * depth_mm / (1000.0 * true_z),
        err2d=metrics.keypoint_error_px(fit.keypoints2d, body.keypoints2d),
        mode_ok=pose_mode_right(fit.keypoints3d, body.keypoints3d), seconds=seconds, cpu_seconds=cpu,
        person_px=sb.person_height_px, fit_height_m=standing_height_m(model, fit.params.shape[0]),
        true_height_m=body.height_m, fit_mode=fit.mode, fov_deg=sb.fov_deg,
        focal_ratio=fit_intrinsics(detections, config).fx / body.intrinsics.fx,
        fit_leg_angles=leg_angles_deg(fit.keypoints3d).round(1).tolist(),
        true_leg_angles=leg_angles_deg(body.keypoints3d).round(1).tolist(),
        start_losses=dict(fit.start_losses))


STRAT_HEADER = (f"{'stratum':<22}{'n':>4}{'PJE':>8}{'PJE med':>8}{'p-PJE':>8}{'depth%':>8}{'|depth|%':>9}{'2D px':>7}"
                f"{'mode%':>7}{'dh cm':>7}{'t s':>7}{'t/ref':>7}")


def _strat_row(label: str, recs: list[StratRecord], reference_s: float) -> str:
    a = lambda name: np.array([getattr(r, name) for r in recs], dtype=float)
    dh = 100.0 * (a("fit_height_m") - a("true_height_m"))
    t = float(np.median(a("seconds")))
    return (f"{label:<22}{len(recs):>4}{a('pje').mean():>8.0f}{np.median(a('pje')):>8.0f}{a('p_pje').mean():>8.1f}{a('depth_pct').mean():>+8.1f}"
            f"{np.abs(a('depth_pct')).mean():>9.1f}{a('err2d').mean():>7.1f}{100 * a('mode_ok').mean():>7.0f}"
            f"{dh.mean():>+7.1f}{t:>7.2f}{t / reference_s:>6.0f}x")


def print_stratified(records: list[StratRecord], reference_ms: float) -> None:
    """One table per stratum dimension (rows in order of first appearance, then all)."""
    ref = reference_ms / 1000.0
    order = StratifiedConfig().stratum_labels()
    for dim in STRATUM_DIMENSIONS:
        print(f"by {dim}")
        print(STRAT_HEADER)
        for label in order[dim]:
            sub = [r for r in records if r.strata[dim] == label]
            if sub:
                print(_strat_row(label, sub, ref))
        print(_strat_row("all", records, ref))
        print()
    target = [r for r in records if r.person_px >= 150 and r.strata["noise"] == "4px"]
    if target:
        print(_strat_row(">=150px, 4px (targets)", target, ref))
        p, j, m = (np.mean([r.p_pje for r in target]), np.mean([r.pje for r in target]),
                   100 * np.mean([r.mode_ok for r in target]))
        print(f"targets (>= 150 px, 4 px noise, {len(target)} bodies): p-PJE {p:.1f} mm (<= 55: "
              f"{'met' if p <= 55 else 'NOT met'}), PJE {j:.0f} mm (<= 250: {'met' if j <= 250 else 'NOT met'}), "
              f"pose mode right {m:.0f} % (>= 90: {'met' if m >= 90 else 'NOT met'})")


def run_stratified(model: BodyModel, first_seed: int, n: int, config: BodyFitConfig,
                   json_path: str | None, sampler: StratifiedConfig,
                   camera_always_given: bool = False) -> int:
    """The stratified benchmark on seeds ``first_seed`` .. ``first_seed + n - 1``."""
    reference_ms = anny_reference_ms(model)
    held_out = first_seed >= STRATIFIED_FIRST_SEED
    t0 = time.perf_counter()
    records: list[StratRecord] = []
    for k, seed in enumerate(range(first_seed, first_seed + n)):
        rec = fit_stratified(model, sample_stratified_body(model, seed, sampler), config, camera_always_given)
        if rec is not None:
            records.append(rec)
        print(f"\r{k + 1}/{n} fits, {time.perf_counter() - t0:.0f} s", end="", file=sys.stderr)
    print(file=sys.stderr)
    reference_end = anny_reference_ms(model)
    print(f"Stage I body fit, stratified: {model.name} bodies of seeds {first_seed}-{first_seed + n - 1} "
          f"({'HELD OUT' if held_out else 'tuning'}), torch threads {torch.get_num_threads()}, "
          f"{len(records)}/{n} fits, {time.perf_counter() - t0:.0f} s total")
    if config != BodyFitConfig():
        changed = {k: v for k, v in config.to_dict().items() if v != BodyFitConfig().to_dict()[k]}
        print(f"BodyFitConfig changed from the defaults: {changed}")
    if sampler != StratifiedConfig() or camera_always_given:
        print(f"diagnosis: noise levels {sampler.noise_levels_px} px, shape_std {sampler.shape_std:g}"
              f"{', the true camera in every document' if camera_always_given else ''}")
    print(machine_line())
    print(f"reference: one full {model.name} forward + backward {reference_ms:.1f} ms before the fits, "
          f"{reference_end:.1f} ms after (median of 20 each; t/ref uses the first)")
    print()
    print_stratified(records, reference_ms)
    if json_path:
        with open(json_path, "w") as f:
            json.dump([r.__dict__ for r in records], f, indent=1)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=None,
                        help=f"bodies (each fitted at every noise level; default 50, --stratified {STRATIFIED_N})")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 3.0, 8.0], help="noise levels (px)")
    parser.add_argument("--focal-n", type=int, default=12, help="bodies refitted with the default focal")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stratified", action="store_true",
                        help="the stratified benchmark (issue 17), one body per seed; see the docstring")
    parser.add_argument("--first-seed", type=int, default=STRATIFIED_FIRST_SEED,
                        help="--stratified: first seed (>= 1000 is held out; tune on 0-999)")
    parser.add_argument("--strat-noise", type=float, nargs="+",
                        help="--stratified diagnosis: these noise levels (px) instead of 0 4 8 (the same "
                             "bodies, missing keypoints, swaps and noise directions)")
    parser.add_argument("--default-focal-per-diagonal", type=float,
                        help="--stratified: BodyFitConfig.default_focal_per_diagonal (off by default)")
    parser.add_argument("--walking-starts", action="store_true",
                        help="--stratified: BodyFitConfig.walking_starts (off by default)")
    parser.add_argument("--strat-shape-std", type=float,
                        help="--stratified diagnosis: StratifiedConfig.shape_std (default 1: heights sd 0.1 m)")
    parser.add_argument("--camera-always-given", action="store_true",
                        help="--stratified diagnosis: the true camera in every document")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads (0: torch's default; 1 is far faster on a shared machine)")
    parser.add_argument("--json", help="write every record to this file")
    parser.add_argument("--smplx-model", help="benchmark the SMPL-X backend with this .npz file")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.smplx_model:
        from holoscene.body.smplx_model import SmplxBody

        model = SmplxBody(args.smplx_model)
    else:
        from holoscene.body.anny_model import get_anny_body

        model = get_anny_body()
    if args.stratified:
        sampler = StratifiedConfig()
        if args.strat_noise:
            sampler = replace(sampler, noise_levels_px=tuple(args.strat_noise))
        if args.strat_shape_std is not None:
            sampler = replace(sampler, shape_std=args.strat_shape_std)
        config = BodyFitConfig(default_focal_per_diagonal=args.default_focal_per_diagonal,
                               walking_starts=args.walking_starts)
        return run_stratified(model, args.first_seed, args.n or STRATIFIED_N, config, args.json,
                              sampler, args.camera_always_given)
    args.n = 50 if args.n is None else args.n
    bodies = generate_bodies(model, args.n, seed=args.seed)
    records: list[Record] = []
    t0 = time.perf_counter()
    jobs = [(noise, i, False) for noise in args.noise for i in range(args.n)]
    if 3.0 in args.noise:
        jobs += [(3.0, i, True) for i in range(min(args.focal_n, args.n))]
    for k, (noise, i, default_focal) in enumerate(jobs):
        rec = fit_one(model, bodies[i], noise, args.seed, i, default_focal)
        if rec is not None:
            records.append(rec)
        print(f"\r{k + 1}/{len(jobs)} fits, {time.perf_counter() - t0:.0f} s", end="", file=sys.stderr)
    print(file=sys.stderr)
    print(f"Stage I body fit on {args.n} synthetic {model.name} bodies (seed {args.seed}), torch threads "
          f"{torch.get_num_threads()}, {len(records)}/{len(jobs)} fits, {time.perf_counter() - t0:.0f} s total")
    print(machine_line())
    print_table(records, args.noise)
    print_targets(records)
    print_focal(records)
    if args.json:
        with open(args.json, "w") as f:
            json.dump([r.__dict__ for r in records], f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
