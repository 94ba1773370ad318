"""Stage II: the joint human-scene optimisation (paper section 3.3).

Body and scene alternate for ``outer_iterations`` rounds:

- body step (L-BFGS, strong Wolfe, ``body_iterations`` per round) on all body parameters:
  the within-body loss of the Stage I fit's last stage (pulled toward the winning pose mode)
  + lambda4 body-ground + lambda5 contact + lambda6 body-scene penetration, scene held fixed;
- scene step (Adam, ``scene_iterations`` per round) on the box centres and sizes and the floor
  (the layout's bottom): lambda1 box reprojection + lambda2 object-object penetration + our size
  prior + lambda3 object-ground (+ lambda4 body-ground, lambda5 contact, lambda6 body-scene
  penetration where the config lets them move the scene), body held fixed.

Orientations (object yaws) and the camera (pitch, roll) stay fixed, as in the paper. Every
term is switched off by a weight of 0 (:func:`without`). Deviations, each a config field,
chosen on 30 synthetic scenes of ``benchmarks/scene_fit.py`` (numbers in the README; dated
numbers below predate the benchmark's 2026-12-16 session-6 changes, seated feet on the floor
and the winding-number penetration metric, unless they say "current"):

- the schedule is the paper's, 20 rounds of 3 L-BFGS body iterations and 10 Adam scene steps.
  (Before ``body_on_floor`` we ran 5 rounds of 12 and 40, which let the body's depth move
  further per round; with the rescale the paper's short alternations are better: in the
  2026-12-16 ablation mean PJE 221 -> 200 mm, 3D IoU 33.1 -> 34.0 %);
- body-scene penetration acts on the body at lambda6 = 1e5 (the paper: 1e2) and moves the
  objects only in the last ``scene_penetration_rounds`` = 3 rounds, at 1e3, and never the floor.
  The paper lets it move both every round; measured (current, 2026-12-16 session 7, seeds 0-29
  and held-out 100-159): every round at 1e3 both ways a seated body and its chair chase each
  other (contact pulls the body in, the chair is pushed back, the body follows: held-out seed 109
  ended with its chair 27 cm too far) and Stage II lowered 3D IoU (36.8 -> 36.1, 31.6 -> 29.6 %);
  with the objects moved only by their own terms it raised it (38.1, 32.2 %) but left a foot in
  a table leg or a seat a few cm deep (penetration under 2 cm in 83 %); the last three rounds
  clear that (93 % on both sets) for part of the gain (37.6, 31.6 %). lambda6 = 1e6 made a body
  step diverge (such a step is skipped and counted in the log's ``body_steps_skipped``);
- contact attracts only from outside an object (inside is the penetration term's job) and by
  default moves only the body (``contact_moves_scene``);
- body-ground moves only the body (``body_ground_moves_floor`` off). The floor still moves:
  every box stands on it inside the autograd graph
  (:meth:`holoscene.fit_scene.SceneState.box_centre`), so the boxes' reprojection and size
  priors move it, as in the initialiser's floor solve. Before that coupling the floor moved only
  by lambda4 (and by the float rounding of lambda3's |bottom - floor|: up to 27 cm of drift over
  the rounds); with it, lambda4 on the floor cost 1.5 points of 3D IoU for 2 mm of PJE (seeds 0-29);
- body-scene penetration also counts object surface inside the body (``object_in_body``);
- before the first round the body is rescaled about the camera onto the floor
  (``body_on_floor``): Stage I gives every body the mean height, so its depth is off by the
  person's height ratio (on the 30 scenes the Stage I depth error tracked the height error with
  r = 0.93), and lambda4 alone moved the floor to the body rather than the body to the floor;
- every box stands on the floor (``objects_on_floor``, as in Stage I; in the graph, see above):
  lambda3 alone let the penetration term push a chair 7 cm into the floor rather than
  lift its sitter (the physics check flagged it). On the 30 scenes the constraint is within the
  run-to-run spread (2026-12-16: 3D IoU 33.7 -> 34.0 %, PJE 198 -> 200 mm, penetration under
  2 cm 80 -> 77 %); with it, lambda3 has no gradient left (every bottom is on the floor);
- the joint sums over body vertices run on a subsample scaled by its stride, restricted each
  round to vertices near an object or among the lowest.

Body vertices come from the model in the camera frame and are mapped to the world frame with
the fixed camera rotation.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, replace

import torch

from holoscene.body.model import CONTACT_REGIONS, BodyModel, BodyOutput, BodyParams, rescale_body
from holoscene.camera import Intrinsics, world_from_cam
from holoscene.errors import FitError
from holoscene.fit_body import (
    BodyFitConfig,
    BodyProblem,
    BodyStage,
    PersonFit,
    make_problem,
    run_stage,
)
from holoscene.fit_scene import SceneState, scene_losses, weighted_sum
from holoscene.io import PersonDetection
from holoscene.losses import joint as LJ
from holoscene.losses import scene as LS
from holoscene.scene.boxes import place_points
from holoscene.scene.sdf import sdf_and_normal_to_boxes

logger = logging.getLogger(__name__)

TERMS = ("reprojection", "object_penetration", "object_ground", "body_ground", "contact",
         "body_penetration", "size_prior")


@dataclass(frozen=True)
class JointFitConfig:
    """Stage II settings. The lambdas default to the paper's values (lambda1..lambda5; lambda6
    is 1e5 on the body and 1e3 on the objects against the paper's 1e2, see the module docstring)."""

    outer_iterations: int = 20     #: body/scene rounds (the paper's)
    body_iterations: int = 3       #: L-BFGS iterations per round (the paper's)
    scene_iterations: int = 10     #: Adam steps per round (the paper's)
    vertex_stride: int = 6         #: joint terms on every k-th body vertex ...
    contact_stride: int = 3        #: ... and every k-th contact-region vertex
    active_distance_m: float = 0.15  #: per round, only vertices this close to an object ...
    lowest_vertices: int = 30      #: ... and the lowest ones enter the joint terms
    lr_centre: float = 0.01        #: Adam, metres per step
    lr_log_size: float = 0.005
    lr_floor: float = 0.01
    reprojection: float = 1.0      #: lambda1
    reprojection_beta_px: float = 4.0
    object_penetration: float = 0.1  #: lambda2
    object_ground: float = 10.0    #: lambda3
    body_ground: float = 20.0      #: lambda4
    contact: float = 1e3           #: lambda5
    body_penetration: float = 1e5  #: lambda6 of the body step (the paper: 1e2)
    size_prior: float = 100.0      #: ours (see holoscene.fit_scene)
    contact_rho: float = 0.05
    contact_max_angle_deg: float = 45.0
    optimise_body: bool = True
    optimise_scene: bool = True
    #: let the contact term move the objects too. Off by default: with boxes observed in the image,
    #: contact dragging furniture toward the body cost 2D and 3D IoU and pressed objects into the
    #: body (benchmarks/scene_fit.py); PROX, whose term this is, keeps the scene fixed.
    contact_moves_scene: bool = False
    #: let the body-ground term move the floor (in the scene step) as well as the body. It did
    #: while nothing else moved the floor in Stage II; now the boxes' own terms move it (see the
    #: module docstring) and lambda4 on the floor cost 1.5 points of 3D IoU for 2 mm of PJE.
    body_ground_moves_floor: bool = False
    #: count body-scene penetration both ways: body vertices inside objects (the paper's term)
    #: and object surface samples inside the body (a chair back through a torso leaves no body
    #: vertex deeper than half the back's thickness; see holoscene.losses.joint.object_in_body).
    object_in_body: bool = True
    #: let the body-scene penetration term move the objects as well as the body (the paper's
    #: joint step). Off, the body alone stayed inside its chair even at lambda6 = 1e4.
    #: lambda6 of the scene step, and in how many of the last rounds the penetration term moves
    #: the objects at all (their centres and sizes, never the floor); 0: only the body gives way,
    #: ``outer_iterations``: every round, the paper's joint step. Ours: the body side is far
    #: stronger (``body_penetration``) and the objects give way only at the end, to clear what the
    #: body cannot (a foot in a table leg) -- see the module docstring.
    scene_penetration: float = 1e3
    scene_penetration_rounds: int = 3
    #: before the first round, rescale the body about the camera (height and depth together, the
    #: image unchanged: :func:`holoscene.body.model.rescale_body`) so that its soles meet the
    #: floor (:func:`floor_depth_factor`). The Stage I body has the population's mean height, so
    #: its depth is off by the person's height ratio; lambda4 alone moved the floor to the body.
    body_on_floor: bool = True
    max_rescale: float = 0.25       #: bound on |log factor| of that rescale
    #: keep every box standing on the floor after each scene step (as Stage I does). Ours: with
    #: lambda3 alone the penetration term pushed a chair 7 cm into the floor rather than lift
    #: the body sitting in it (the bundled example; the physics check flagged it).
    objects_on_floor: bool = True

    def weights(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in TERMS}

    def to_dict(self) -> dict:
        return asdict(self)


def without(config: JointFitConfig, term: str) -> JointFitConfig:
    """The config with one loss term switched off (weight 0)."""
    if term not in TERMS:
        raise ValueError(f"unknown term {term!r}; expected one of {TERMS}")
    return replace(config, **{term: 0.0})


def vertex_normals(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(V, 3) area-weighted unit vertex normals of a (V, 3) / (F, 3) mesh."""
    tri = vertices[faces]
    fn = torch.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], dim=-1)
    vn = torch.zeros_like(vertices).index_add_(0, faces.reshape(-1), fn.repeat_interleave(3, dim=0))
    return vn / vn.norm(dim=-1, keepdim=True).clamp(min=1e-12)


class BodyTerms:
    """The within-body side of Stage II: the Stage I fit's objective (its last stage's weights,
    pulled toward the winning pose mode), built with :func:`holoscene.fit_body.make_problem` on
    the vertex subset that the joint terms read."""

    def __init__(self, model: BodyModel, person: PersonDetection, fit: PersonFit, intr: Intrinsics,
                 config: BodyFitConfig) -> None:
        self.model, self.person, self.intr, self.config = model, person, intr, config
        self.stage: BodyStage = config.stages[-1]
        self.modes = model.modes[fit.mode][None]

    def problem(self, vertex_ids: torch.Tensor) -> BodyProblem:
        return make_problem(self.model, self.person.keypoints, self.intr, self.config, self.modes, vertex_ids)


@dataclass
class _Body:
    """The body side of Stage II. ``subset``: every ``vertex_stride``-th vertex plus every
    ``contact_stride``-th contact-region vertex; ``ids`` the active part of it this round (see
    :func:`_refresh`), ``is_contact`` the contact candidates among them, ``normals`` their
    world-frame normals (constants within a round)."""

    model: BodyModel
    params: BodyParams
    terms: BodyTerms
    ids: torch.Tensor
    is_contact: torch.Tensor
    rot: torch.Tensor  # (3, 3) world_from_cam
    subset: torch.Tensor  # all candidate vertices (the stride subsample and contact regions)
    subset_contact: torch.Tensor
    problem: BodyProblem | None = None
    normals: torch.Tensor | None = None
    diverged: int = 0  # body steps that ended non-finite and were skipped


def _make_body(model: BodyModel, params: BodyParams, terms: BodyTerms, rot: torch.Tensor,
               config: JointFitConfig) -> _Body:
    contact = torch.unique(torch.cat([model.region_vertex_ids(r) for r in CONTACT_REGIONS]))
    sparse = torch.arange(0, model.num_vertices, config.vertex_stride)
    subset = torch.unique(torch.cat([sparse, contact[::config.contact_stride]]))
    return _Body(model, params, terms, subset, torch.isin(subset, contact), rot, subset, torch.isin(subset, contact))


def floor_depth_factor(sole_points_world: torch.Tensor, floor_y: float, lowest: int = 20) -> float:
    """How much farther (> 1) or nearer (< 1) the body must be for its soles to meet the floor.

    The support point is the mean of the ``lowest`` sole points; along its camera ray (the
    camera sits at the world origin) it meets the floor y = ``floor_y`` at ``factor`` times its
    distance.

    Args:
        sole_points_world: (S, 3) sole vertices (world frame, metres).
        floor_y: the floor's world height (metres, negative: below the camera).

    Returns:
        the factor; 1.0 when the support point is not below the camera.
    """
    pts = sole_points_world.double()
    low = pts[torch.argsort(pts[:, 1])[:lowest]].mean(dim=0)
    if float(low[1]) > -1e-3:
        return 1.0
    return float(floor_y) / float(low[1])


def _refresh(body: _Body, state: SceneState, config: JointFitConfig) -> None:
    """Once per round: the vertex normals (full mesh) and the active subset the joint terms read:
    vertices of ``ids`` within ``active_distance_m`` of an object (contact and penetration are
    local: Geman-McClure with rho = 5 cm is flat beyond a few rho) plus the ``lowest`` lowest ones
    (body-ground)."""
    with torch.no_grad():
        verts = body.model(body.params).vertices[0] @ body.rot.T
        normals = vertex_normals(verts, body.model.faces)[body.subset]
        sub = verts[body.subset]
        keep = torch.zeros(len(body.subset), dtype=torch.bool)
        keep[torch.argsort(sub[:, 1])[:config.lowest_vertices]] = True
        if state.num_objects:
            dist, _ = sdf_and_normal_to_boxes(sub, state.grids, state.half_extent, state.box_centre(), state.size(),
                                              state.yaw)
            keep |= dist.min(dim=0).values < config.active_distance_m  # near, or inside at any depth
    body.ids = body.subset[keep]
    body.normals = normals[keep]
    body.is_contact = body.subset_contact[keep]
    body.problem = body.terms.problem(body.ids)


def _joint_terms(state: SceneState, verts_world: torch.Tensor, body: _Body,
                 config: JointFitConfig) -> dict[str, torch.Tensor]:
    """The joint terms on the vertex subset; the sums over vertices (contact, penetration) are
    scaled by the subsampling stride so that they estimate the paper's sums over all vertices."""
    # the boxes on a floor these terms cannot move: a body in a chair pushes the chair, not the
    # floor under every object (only body-ground, when it may, and the boxes' reprojection move it)
    size, centre = state.size(), state.box_centre(floor_gradient=False)
    out = {"body_ground": LJ.body_ground(verts_world, state.floor_y)}
    if not state.num_objects or not (config.contact or config.body_penetration):
        return out  # contact and penetration are 0 without objects
    # one sampling of the objects' distance fields serves both terms (the contact vertices are
    # most of the active subset)
    dist, normal = sdf_and_normal_to_boxes(verts_world, state.grids, state.half_extent, centre, size,
                                           state.yaw)
    if config.contact:
        mask = body.is_contact
        out["contact"] = config.contact_stride * LJ.contact_from_sdf(
            dist[:, mask], normal[:, mask], body.normals[mask], config.contact_rho, config.contact_max_angle_deg)
    if config.body_penetration:
        out["body_penetration"] = config.vertex_stride * LJ.penetration_from_sdf(dist)
        if config.object_in_body:
            surface = place_points(state.surface, centre, size, state.yaw)
            out["body_penetration"] = out["body_penetration"] + LJ.object_in_body(
                surface, verts_world, body.normals)
    return out


def _posed_world(body: _Body, params: BodyParams) -> torch.Tensor:
    """(len(ids), 3) world-frame vertices of the subset."""
    return body.model(params, vertex_ids=body.ids).vertices[0] @ body.rot.T


def _body_step(body: _Body, state: SceneState, config: JointFitConfig) -> int:
    """L-BFGS on the body: its Stage I objective + the joint terms (scene fixed)."""
    weights = config.weights()

    def extra(params: BodyParams, out: BodyOutput) -> torch.Tensor:
        joint = _joint_terms(state, out.vertices[0] @ body.rot.T, body, config)
        return weighted_sum(joint, weights).reshape(1)

    stage = replace(body.terms.stage, iterations=config.body_iterations)
    try:
        params, _, count = run_stage(body.problem, body.params, stage, body.terms.config, extra)
    except FitError as err:  # a non-finite loss: keep the body of the last round
        logger.warning("stage II: body step skipped (%s)", err)
        body.diverged += 1
        return 0
    body.params = params
    return count


def _scene_step(body: _Body | None, state: SceneState, intr: Intrinsics, opt: torch.optim.Optimizer,
                config: JointFitConfig, moves_objects: bool) -> None:
    """Adam on the boxes and the floor; ``moves_objects``: the body-scene penetration term acts
    (at ``scene_penetration``) this round."""
    weights = config.weights()
    if not config.contact_moves_scene:
        weights["contact"] = 0.0
    if not config.body_ground_moves_floor:
        weights["body_ground"] = 0.0
    if not moves_objects:
        weights["body_penetration"] = 0.0
    elif weights["body_penetration"]:
        weights["body_penetration"] = config.scene_penetration
    # the joint terms this step weighs (the others are not computed: in most rounds none is, and
    # sampling the distance fields for them was most of the scene step's time)
    joint = replace(config, contact=weights["contact"], body_penetration=weights["body_penetration"])
    use_joint = body is not None and any(weights[t] for t in ("body_ground", "contact", "body_penetration"))
    if use_joint:
        with torch.no_grad():
            verts = _posed_world(body, body.params)
    for _ in range(config.scene_iterations):
        opt.zero_grad()
        terms = scene_losses(state, intr, config.reprojection_beta_px)
        terms["object_ground"] = LS.object_ground(state.box_centre(), state.size(), state.floor_y)
        if use_joint:
            terms.update(_joint_terms(state, verts, body, joint))
        weighted_sum(terms, weights).backward()
        opt.step()
        if config.objects_on_floor:
            state.stand_on_floor()


def fit_joint(state: SceneState, intr: Intrinsics, body: tuple[BodyModel, PersonFit, BodyTerms] | None,
              config: JointFitConfig) -> tuple[BodyParams | None, dict]:
    """Stage II in place on ``state``; returns the refined body parameters (or None) and a log.

    Args:
        state: the Stage I scene (modified in place: centres, sizes, floor).
        intr: intrinsics. body: (model, Stage I fit, its within-body objective) or None.
    """
    t0 = time.perf_counter()
    b, rescale = None, 1.0
    if body is not None:
        model, fit, terms = body
        rot = world_from_cam(state.pitch.detach(), state.roll.detach()).to(torch.float32)
        b = _make_body(model, fit.params.detach(), terms, rot, config)
        if config.body_on_floor:
            with torch.no_grad():
                soles = model(b.params).vertices[0][model.region_vertex_ids("soles")] @ rot.T
            factor = floor_depth_factor(soles, float(state.floor_y))
            factor = math.exp(max(-config.max_rescale, min(config.max_rescale, math.log(factor))))
            b.params = rescale_body(model, b.params, factor)
            rescale = factor
            logger.debug("stage II: body rescaled by %.3f to stand on the floor", factor)
    leaves = [state.centre, state.log_size, state.floor_y]
    state.on_floor = config.objects_on_floor
    for p in leaves:
        p.requires_grad_(True)
    opt = torch.optim.Adam([{"params": [state.centre], "lr": config.lr_centre},
                            {"params": [state.log_size], "lr": config.lr_log_size},
                            {"params": [state.floor_y], "lr": config.lr_floor}])
    evaluations, body_s, scene_s = 0, 0.0, 0.0
    for k in range(config.outer_iterations):
        if b is not None:
            _refresh(b, state, config)
        if b is not None and config.optimise_body:
            t = time.perf_counter()
            evaluations += _body_step(b, state, config)
            body_s += time.perf_counter() - t
        if config.optimise_scene:
            t = time.perf_counter()
            last = k >= config.outer_iterations - config.scene_penetration_rounds
            _scene_step(b, state, intr, opt, config, last)
            scene_s += time.perf_counter() - t
    for p in leaves:
        p.requires_grad_(False)
    log = {"seconds": time.perf_counter() - t0, "body_seconds": body_s, "scene_seconds": scene_s,
           "body_evaluations": evaluations, "body_rescale": rescale,
           "body_steps_skipped": 0 if b is None else b.diverged}
    return (b.params if b is not None else None), log
