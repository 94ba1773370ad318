"""Boxes standing on one floor: a joint least-squares solve of the camera and the objects.

Every object rests on the floor, so given the camera (pitch, roll and height above the floor)
a box's depth follows from where its bottom meets the floor in the image, and its size need not
be the category's prior. Solved together, the camera height is the one that makes all the
objects' sizes closest to their priors while their boxes reproject onto the detections: each
object's size error then averages out instead of moving that object along its viewing ray.

Unknowns: pitch, roll, log camera height h (floor_y = -h), and per row (an object, or an object
at one yaw candidate) its floor position (x, z) and log size (3,); yaws are given. Residuals,
each divided by its noise scale and passed through a robust loss (soft L1 on the box edges,
Cauchy on the sizes) so that one wrong box or category cannot pull the floor far:

- box edges: (projected box - detected box) / (``box_sigma`` x the box's width or height);
- sizes: log(size / prior) / ``size_sigma``;
- the camera: (pitch - prior pitch) / its sigma and (roll - prior roll) / its sigma for each
  :class:`CameraPrior` (a default; a body's up direction, whose roll is sharp and whose pitch is
  sharp only while it stands);
- a body's feet (optional): log(distance of the fitted foot point / distance where its ray
  meets the floor) / ``foot_sigma``: the Stage I body's depth comes from a height prior too.

Frames: world (+y up, camera at the origin) as in :mod:`holoscene.camera`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from holoscene.camera import Intrinsics, world_from_cam
from holoscene.losses.scene import projected_boxes
from holoscene.scene.boxes import place_points, unit_corners, world_to_cam


@dataclass(frozen=True)
class FloorSolveConfig:
    """Noise scales (dimensionless unless stated) and the solver's budget."""

    #: box edge noise, fraction of the box's width / height: detector jitter (3 % in the benchmark)
    #: plus what the model gets wrong (a template's outline unlike the object's, the yaw on a
    #: 15-degree grid, a truncated object's edge at the border). 0.04 trusted the edges too much:
    #: 0.08 gave 3D IoU 38.75 vs 37.59 and camera height 12.4 vs 14.2 cm on seeds 0-29 (full
    #: pipeline), 31.64 vs 31.55 and 20.3 vs 20.2 cm on held-out seeds 100-159; 0.12: no better.
    box_sigma: float = 0.08
    size_sigma: float = 0.12      #: spread of true sizes about the category prior (log)
    foot_sigma: float = 0.10      #: spread of the Stage I body's depth (log)
    iterations: int = 80          #: L-BFGS iterations
    min_height_m: float = 0.3     #: camera height bounds (metres above the floor)
    max_height_m: float = 4.0
    #: Cauchy scale, in spreads, of a :attr:`CameraPrior.heavy_tailed` prior: quadratic within
    #: it, logarithmic beyond
    heavy_tail_sigmas: float = 1.0


@dataclass(frozen=True)
class CameraPrior:
    """A prior on the camera: pitch and roll (radians) with their spreads (radians; None: no
    information on that angle).

    With ``ray`` (a (3,) camera-frame direction toward what gave the prior: a body), the prior
    is on the up direction u those angles give (:func:`ray_angles`): ``pitch_sigma`` is the
    spread of its elevation toward the ray (a lean toward or away from the camera, which one
    image hardly shows) and ``roll_sigma`` that of its direction seen along the ray (the lean
    the image shows). On the optical axis the two are pitch and roll exactly; a body off to the
    side of a wide view leans along its own ray, and the angles would put that poorly seen lean
    into the roll (stratified tuning seed 8: a body 41 degrees off the axis, its fitted lean of
    16 degrees read as a roll 13 degrees off).
    """

    pitch: float
    roll: float
    pitch_sigma: float | None
    roll_sigma: float | None
    ray: tuple[float, float, float] | None = None
    #: the prior can be grossly wrong (a body fitted in a wrong pose, its torso leaning 30
    #: degrees): a Cauchy loss of scale ``FloorSolveConfig.heavy_tail_sigmas`` instead of soft
    #: L1, so that its pull fades once the boxes disagree with it by several spreads
    heavy_tailed: bool = False


def ray_frame(up_cam: torch.Tensor, ray_cam: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
    """(ray, e1, e2): the unit ray and two unit axes perpendicular to it, e2 along the part of
    the unit ``up_cam`` perpendicular to the ray and e1 = ray x e2 (camera frame); None when
    the ray is parallel to up."""
    ray = ray_cam / ray_cam.norm()
    e2 = up_cam - (up_cam @ ray) * ray
    norm = float(e2.norm())
    if norm < 1e-6:
        return None
    e2 = e2 / norm
    return ray, torch.linalg.cross(ray, e2), e2


def ray_angles(v: torch.Tensor, frame: tuple[torch.Tensor, torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """(seen, elevation) of a unit (3,) vector in a :func:`ray_frame`: its direction as seen
    along the ray (radians from e2, about the ray) and its elevation toward the ray (radians).
    On the optical axis, for world up these are the camera's roll and minus its pitch, up to
    constants."""
    ray, e1, e2 = frame
    return torch.atan2(v @ e1, v @ e2), torch.asin((v @ ray).clamp(-1.0, 1.0))


@dataclass(frozen=True)
class FloorSolution:
    """centre, size: (N, 3) world boxes (bottoms on the floor); cost: (N,) each row's box and size
    cost (the terms of the objective that belong to it); pitch, roll (radians), floor_y (m)."""

    centre: np.ndarray
    size: np.ndarray
    cost: np.ndarray
    pitch: float
    roll: float
    floor_y: float
    #: (3, 3) covariance of (pitch, roll, log camera height) that the evidence supports (the
    #: Laplace approximation at the solution, every box marginalised out; radians, log metres),
    #: or None (camera fixed, or the Hessian not positive definite there)
    camera_cov: np.ndarray | None = None
    #: the objective at the solution (every row's cost and the camera terms; noise units squared)
    objective: float = float("nan")


def camera_covariance(objective: Callable[[torch.Tensor], torch.Tensor], solution: torch.Tensor,
                      camera: slice) -> np.ndarray | None:
    """The covariance of the ``camera`` entries of a least-squares solution: the objective is a
    sum of squared (robust) residuals in noise units, ``2 x`` the negative log-likelihood, so
    the Laplace approximation is ``cov = 2 H^-1`` (H its Hessian at ``solution``, (P,)); the
    other entries are marginalised out by taking the block of the inverse. None when H is not
    positive definite (a parameter at a bound or not determined)."""
    hess = torch.autograd.functional.hessian(objective, solution.detach().clone())
    hess = 0.5 * (hess + hess.T)
    try:
        chol = torch.linalg.cholesky(hess)
    except RuntimeError:
        return None
    cov = 2.0 * torch.cholesky_inverse(chol)
    block = cov[camera, camera].numpy().copy()
    return block if np.all(np.isfinite(block)) else None


def _soft_l1(r: torch.Tensor) -> torch.Tensor:
    """2 (sqrt(1 + r^2) - 1): r^2 for small r, 2|r| for large."""
    return 2.0 * (torch.sqrt(1.0 + r * r) - 1.0)


def _cauchy(r: torch.Tensor, c: float = 1.0) -> torch.Tensor:
    """c^2 log(1 + (r / c)^2): r^2 for |r| well below c, growing only logarithmically beyond (an
    outlier's pull fades)."""
    return c * c * torch.log1p((r / c) ** 2)


def _floor_normal_cam(pitch: torch.Tensor, roll: torch.Tensor) -> torch.Tensor:
    """(3,) world up in the camera frame."""
    return world_from_cam(pitch, roll)[1]


def solve_on_floor(boxes_2d: np.ndarray, prior_size: np.ndarray, yaw: np.ndarray, xz0: np.ndarray,
                   size0: np.ndarray, pitch: float, roll: float, floor_y: float, intr: Intrinsics,
                   optimise_camera: bool, camera_priors: list[CameraPrior],
                   foot_point_cam: np.ndarray | None, config: FloorSolveConfig,
                   outline: np.ndarray | None = None, covariance: bool = False) -> FloorSolution:
    """Least-squares boxes on the floor (and, with ``optimise_camera``, the camera).

    Args:
        boxes_2d: (N, 4) detected boxes (px). prior_size: (N, 3) category priors (m).
        yaw: (N,) fixed yaws (radians). xz0: (N, 2) start floor positions; size0: (N, 3) start
            sizes. pitch, roll, floor_y: the start camera (kept when ``optimise_camera`` is off).
        camera_priors: priors on pitch and roll (used with ``optimise_camera``).
        foot_point_cam: (3,) a body's foot point (camera frame) that should lie on the floor, or
            (F, 3) one per body, or None.
        outline: (N, P, 3) unit-cube points bounding each row's image box (its template's hull);
            None: the box corners.
        covariance: also the camera's covariance (:attr:`FloorSolution.camera_cov`, with
            ``optimise_camera``): one Hessian of the objective, (5 N + 3)^2.

    Returns:
        the solution; with N = 0 only the camera terms act.
    """
    f64 = torch.float64
    n = len(boxes_2d)
    boxes = torch.tensor(np.asarray(boxes_2d, dtype=np.float64).reshape(-1, 4), dtype=f64)
    side = torch.stack([boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]], 1).clamp(min=2.0).repeat(1, 2)
    log_prior = torch.tensor(np.log(np.asarray(prior_size, dtype=np.float64).reshape(-1, 3)), dtype=f64)
    pts = unit_corners().to(f64) if outline is None else torch.tensor(np.asarray(outline, dtype=np.float64))
    yaw_t = torch.tensor(np.asarray(yaw, dtype=np.float64).reshape(-1), dtype=f64)
    xz_np = np.asarray(xz0, dtype=np.float64).reshape(-1, 2)
    x = torch.tensor(xz_np[:, 0].copy(), dtype=f64, requires_grad=True)
    z = torch.tensor(xz_np[:, 1].copy(), dtype=f64, requires_grad=True)
    log_size = torch.tensor(np.log(np.asarray(size0, dtype=np.float64).reshape(-1, 3)), dtype=f64,
                            requires_grad=True)
    cam = torch.tensor([pitch, roll, np.log(max(-floor_y, config.min_height_m))], dtype=f64,
                       requires_grad=optimise_camera)
    angle_priors, up_priors = [], []
    tail = config.heavy_tail_sigmas

    def prior_loss(r: torch.Tensor, heavy: bool) -> torch.Tensor:
        return _cauchy(r, tail) if heavy else _soft_l1(r)

    for pr in camera_priors:
        frame = None
        if pr.ray is not None:
            up = _floor_normal_cam(torch.tensor(pr.pitch, dtype=f64), torch.tensor(pr.roll, dtype=f64))
            frame = ray_frame(up, torch.tensor(pr.ray, dtype=f64))
        if frame is None:
            angle_priors += [(i, value, sigma, pr.heavy_tailed)
                             for i, value, sigma in ((0, pr.pitch, pr.pitch_sigma), (1, pr.roll, pr.roll_sigma))
                             if sigma]
        else:
            target = ray_angles(up, frame)
            up_priors += [(frame, i, float(target[i]), sigma, pr.heavy_tailed)
                          for i, sigma in ((0, pr.roll_sigma), (1, pr.pitch_sigma)) if sigma]
    foot = None if foot_point_cam is None else torch.tensor(np.asarray(foot_point_cam, dtype=np.float64).reshape(-1, 3))
    lo, hi = np.log(config.min_height_m), np.log(config.max_height_m)

    def floor_of(c: torch.Tensor) -> torch.Tensor:
        return -c[2].clamp(lo, hi).exp()

    def centres(c: torch.Tensor, xv: torch.Tensor | None = None, zv: torch.Tensor | None = None,
                ls: torch.Tensor | None = None) -> torch.Tensor:
        size = (log_size if ls is None else ls).exp()
        return torch.stack([x if xv is None else xv, floor_of(c) + size[:, 1] / 2, z if zv is None else zv], 1)

    def row_costs(c: torch.Tensor, xv: torch.Tensor | None = None, zv: torch.Tensor | None = None,
                  ls: torch.Tensor | None = None) -> torch.Tensor:
        if n == 0:
            return torch.zeros(0, dtype=f64)
        ls = log_size if ls is None else ls
        corners = world_to_cam(place_points(pts, centres(c, xv, zv, ls), ls.exp(), yaw_t), c[0], c[1])
        r_box = (projected_boxes(corners, intr) - boxes) / (config.box_sigma * side)
        r_size = (ls - log_prior) / config.size_sigma
        return _soft_l1(r_box).sum(1) + _cauchy(r_size).sum(1)

    def camera_cost(c: torch.Tensor) -> torch.Tensor:
        total = torch.zeros((), dtype=f64)
        if not optimise_camera:
            return total
        for i, value, sigma, heavy in angle_priors:
            total = total + prior_loss((c[i] - value) / sigma, heavy)
        up = _floor_normal_cam(c[0], c[1])
        for frame, i, target, sigma, heavy in up_priors:
            total = total + prior_loss((ray_angles(up, frame)[i] - target) / sigma, heavy)
        if foot is not None:
            # the floor is {x : up . x = floor_y}; a foot's ray meets it at t * foot. A foot at or
            # over the horizon counts as 20 x too near (log 20 = 30 sigmas): dropping its term
            # there let the solve escape to a floor above two people's feet (pitch 30 degrees off)
            floor = floor_of(c)
            t = floor / torch.minimum((foot * up).sum(dim=1), 0.05 * floor)
            total = total + _soft_l1(torch.log(t.clamp(min=1e-3)) / config.foot_sigma).sum()
        return total

    leaves = [x, z, log_size] + ([cam] if optimise_camera else [])
    opt = torch.optim.LBFGS(leaves, lr=1.0, max_iter=config.iterations, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = row_costs(cam).sum() + camera_cost(cam)
        loss.backward()
        return loss

    if leaves and (n or optimise_camera):
        opt.step(closure)
    cov = None
    if covariance and optimise_camera and lo < float(cam[2].detach()) < hi:

        def total(v: torch.Tensor) -> torch.Tensor:
            ls = v[2 * n:5 * n].reshape(n, 3)
            return row_costs(v[5 * n:], v[:n], v[n:2 * n], ls).sum() + camera_cost(v[5 * n:])

        flat = torch.cat([x.detach(), z.detach(), log_size.detach().reshape(-1), cam.detach()])
        cov = camera_covariance(total, flat, slice(5 * n, 5 * n + 3))
    with torch.no_grad():
        cost = row_costs(cam)
        objective = float(cost.sum() + camera_cost(cam))
        return FloorSolution(centres(cam).numpy().copy(), log_size.exp().numpy().copy(), cost.numpy().copy(),
                             float(cam[0]), float(cam[1]), float(floor_of(cam)), cov, objective)
