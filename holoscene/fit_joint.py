"""Stage II: the joint human-scene optimisation (paper section 3.3), and the physics it leaves out.

Body and scene alternate for ``outer_iterations`` rounds (the paper's 20 x (3 L-BFGS body
iterations, 10 Adam scene steps)); object yaws and the camera stay fixed, as in the paper:

- body step: the Stage I objective (pulled toward the winning pose mode) + lambda4 body-ground +
  lambda5 contact + lambda6 body-scene penetration, and our physics terms
  (:mod:`holoscene.losses.physics`): no vertex below the floor, the support region (the heel and
  toe halves of both soles, or the seat on the object under it, chosen from the pose:
  :func:`support_kind`) on its surface, the centre of mass over the centre of pressure; the scene
  fixed; lambda5 draws the seat, thighs, back and hands to the objects, not the soles;
- scene step: box centres, sizes and the floor, by lambda1 reprojection, lambda2 object-object
  penetration, our size prior and lambda3 object-ground; every box stands on the floor inside the
  graph, so the boxes' own terms move the floor; penetration moves the objects only in the last
  rounds, and never the floor.

Before the first round the body is rescaled about the camera onto the floor, or a sitting body
onto the object under its seat (Stage I gives every body the mean height, so its depth is off by
the height ratio); after the last, a longer body step
and the same image-invariant rescale settle a body on its feet onto the floor. Every deviation
from the paper is a field of :class:`JointFitConfig`; the measurements behind them are in
``docs/experiments.md``, the current tables in ``docs/benchmarks.md``.
"""

from __future__ import annotations

import logging
import math
import time
import weakref
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

import torch

from holoscene.body.keypoints import INDEX
from holoscene.body.model import (
    CONTACT_REGIONS,
    BodyModel,
    BodyOutput,
    BodyParams,
    axis_angle_to_matrix,
    rescale_body,
    root_up,
    standing_rest,
)
from holoscene.camera import Intrinsics, project, world_from_cam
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
from holoscene.losses import physics as LP
from holoscene.losses import scene as LS
from holoscene.scene.boxes import place_points
from holoscene.scene.categories import CATEGORIES, GENERIC
from holoscene.scene.parts import distance_to_parts
from holoscene.scene.sdf import sdf_and_normal_to_boxes, yaw_matrix

logger = logging.getLogger(__name__)

TERMS = ("reprojection", "object_penetration", "object_overlap", "object_ground", "body_ground", "contact",
         "body_penetration", "size_prior", "below_floor", "foot_support", "sole_flat", "seat_support", "balance")
#: the terms beyond the paper that aim at what the physics check verifies (holoscene.losses.physics)
PHYSICS_TERMS = ("below_floor", "foot_support", "sole_flat", "seat_support", "balance")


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
    #: ours: object surface samples inside other objects (see holoscene.fit_scene.SceneFitConfig)
    object_overlap: float = 100.0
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
    #: which contact regions lambda5 draws toward the objects. Ours: not the soles, whose
    #: support is the floor (``foot_support``): a standing body's foot drawn to a chair leg beside
    #: it stayed 13 mm below the floor and the other 30 mm above it, and contact was 80 % of the
    #: settle's objective (training scene 6 of benchmarks/scene_fit.py; docs/experiments.md).
    contact_regions: tuple[str, ...] = ("seat", "thighs_back", "back", "hands")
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
    #: physics (ours, beyond the paper; :mod:`holoscene.losses.physics`), on the body step only:
    #: squared depth of body vertices below the floor beyond ``floor_tolerance_m`` ...
    below_floor: float = 1e4
    floor_tolerance_m: float = 0.003
    #: ... each foot's lowest sole point on the floor (a body on its feet) ...
    foot_support: float = 1e6
    #: ... the seat region's lowest point on its seat (a seated body) ...
    seat_support: float = 1e6
    #: each sole's heel half and toe half on the floor apart (else the sole as one region): the
    #: lowest points of a whole sole met the floor at the heel alone, so that the support polygon
    #: the check measures (points within 1 cm) was a few square centimetres
    sole_parts: bool = True
    #: ... and each sole flat on the floor: every vertex of a sole's bottom (the sole vertices
    #: within ``sole_bottom_m`` of that sole's lowest in the standing rest pose) at most
    #: ``sole_flat_slack_m`` above the floor beyond its rest height over the sole (m^2, mean): the
    #: lowest points alone let a foot rest on its heel or its edge, and the check's support
    #: polygon (part points within 1 cm) shrank to a few square centimetres. A sitter's feet too
    #: when they are down: on the four seated training scenes 3 pass with it, 1 without (it
    #: pressed one sitter, seed 7, into its chair)
    sole_flat: float = 1e6
    sole_bottom_m: float = 0.008
    sole_flat_slack_m: float = 0.004
    #: a seated body's soles go on the floor too when, before the first round, they are this close
    feet_down_m: float = 0.1
    #: a sitting body's seat: the object under its seat region's centre, the object's footprint
    #: grown by this much (see :func:`_choose_support`); the body is then rescaled onto that seat,
    #: not onto the floor (:func:`seat_depth_factor`)
    seat_search_m: float = 0.1
    #: a sitting body with no object under its seat at its Stage I depth is moved along its
    #: camera ray (rescaled about the camera, its image unchanged; within ``max_rescale``) to the
    #: nearest depth at which one is (:func:`seat_along_ray`): the body's depth comes from an
    #: assumed height and the chair's from its box, and training seeds 67 and 73 sat 0.35 and
    #: 0.8 m from their chairs along the ray, on nothing, 110 and 190 mm off balance. False: off
    seat_along_ray: bool = True
    #: a sitting start whose Stage I loss is within this fraction of a non-sitting winner's is
    #: taken instead when its seat rests on an object (:func:`seated_alternative`); 0: off. 0.05
    #: before 2026-12-25 evening: stratified tuning seeds 16, 43 and 58 (sitters, 4-8 px of noise)
    #: were fitted crouching over their chairs with the sitting start 11-13 % behind; 0.15 took
    #: the stratified tuning seeds 0-59 from 78.3 to 81.7 % passing (sitters 75 -> 85 %) and left
    #: every scene of the scene benchmark's training seeds 0-79 as it was
    sit_switch_ratio: float = 0.15
    #: a body sits only on an object whose category carries a sitter (``Category.supports_sitting``:
    #: a chair, sofa, bed or toilet; the generic box too, which an inferred seat and an unknown
    #: detector class are), not on a table, desk, cabinet, night stand or bookshelf. False: on any
    #: object (the code before 2026-12-25)
    seats_only: bool = True
    #: a sitting winner that rests on no seat but on another object (a person standing at a table,
    #: fitted sitting on it) takes its best non-sitting start instead when that start's Stage I
    #: loss is within this fraction of the winner's (:func:`standing_alternative`); 0: off
    stand_switch_ratio: float = 0.05
    #: False: a seated body too is rescaled onto the floor alone (the code before 2026-12-17)
    rescale_onto_seat: bool = True
    #: after the rounds, rescale a seated body onto its seat again (:func:`_rescale_onto_seat`):
    #: the rounds move the boxes and the floor, not the body's depth, and training seed 118 of the
    #: scene benchmark ended with its chair 18 cm farther down the ray and the floor 6 cm lower,
    #: its seat 21 mm off the chair and 196 mm off balance. Training 0-79, two draws: passing
    #: 78.8 -> 81.2 and 82.5 -> 83.8 %. The log's ``settle_rescale`` of a seated body is this
    #: factor. False: the code before 2026-12-25
    reseat: bool = True
    #: the lean's planting of the feet (:func:`_plant_feet`) on a plane free in height, the
    #: rescale onto the floor after it: on the real floor, ankles left higher than a flat foot
    #: reaches tipped the feet onto their heels or toes (training seed 33: 65-71 % of each sole in
    #: the check's 1 cm band, a support polygon a third of the truth's; seed 27: 0.033 m^2, 18 mm
    #: off balance, planted so 0.052 m^2 and 31 mm inside, PJE 196 -> 140 mm). False: the code
    #: before 2026-12-25
    plant_free_floor: bool = True
    support_target_m: float = 0.002
    #: ... and the centre of mass ``balance_margin_m`` inside the support polygon of the points
    #: within ``support_band_m`` of their surface (m^2)
    balance: float = 1e4
    support_band_m: float = 0.01
    balance_margin_m: float = 0.02
    #: after the last round, rescale a body on its feet about the camera (the image unchanged)
    #: so that its lowest sole point is ``support_target_m`` above the floor
    settle: bool = True
    #: ... lower than ``support_target_m`` when the other foot would be more than this over the
    #: floor, down to ``floor_tolerance_m`` under it (:func:`both_feet_target`): the lean about the
    #: axis across the ray lifts the farther of two feet set apart along the ray, and the check's
    #: support polygon took one foot (training seeds 6 and 18: 12 and 9 mm up). None: off
    both_feet_high_m: float | None = 0.007
    #: ... and, feet further apart in height than that split covers, first the legs turned so
    #: that both feet rest at one height (:func:`_level_feet`), the keypoints' projections held
    #: by ``level_feet_hold`` per px^2 (training 0-79: it acts on 29, 53 and 74; 53, 14 mm
    #: uneven and 91 mm off balance, passes; 2D error 3.53 -> 3.57 px)
    level_feet: bool = True
    level_feet_hold: float = 1.0
    #: ... and a body whose lowest sole point already lies within ``floor_tolerance_m`` under the
    #: floor and ``support_target_m`` over it (both feet within ``both_feet_high_m``) is not
    #: rescaled at all: lifting it those 2-4 mm took the toes out of the check's 10 mm contact
    #: band and its centre of mass out of the polygon (training seeds 60, 62, 74: 1-24 mm off
    #: balance, all three pass without the lift). False: the rescale always runs
    settle_dead_band: bool = True
    #: ... after a last body step of this many L-BFGS iterations (the physics terms converge
    #: slower than the alternation's short steps)
    settle_iterations: int = 60
    #: the physics terms act in the body steps of the last this many rounds only (and in the
    #: settle); the other rounds read the active vertices alone (see :func:`_refresh`), not the
    #: whole subset that the centre of mass needs. 5 made Stage II about 10 % faster and was worse
    #: (training seeds 0-19: 70 % passing against 75 %, PJE 191 against 155 mm)
    physics_rounds: int = 20
    #: before the settle, lean a body on its feet about its support centre around the floor axis
    #: across the camera ray until its centre of mass is over the support along the ray
    #: (:func:`lean_over_support`): the direction one image hardly shows. Off: the settle that
    #: follows undoes most of it (training seeds 0-19: 30 % pass against 40 %; docs/experiments.md)
    lean_before_settle: bool = False
    #: after the settle, a body on its feet whose pose is not a sitting one is leant so about its
    #: feet, by the smallest angle that puts its centre of mass ``lean_margin_m`` inside the
    #: polygon of its sole points within ``support_band_m`` of the floor (:func:`lean_angle`;
    #: None: over the feet's pivot), cut back while it pushes the body into an object
    #: (:func:`_clear_of_objects`), and its ankles then turned so that the soles lie flat again
    #: (:func:`_plant_feet`); ``lean_passes`` times, before the last rescale onto the floor (with
    #: ``settle`` only: the lean is part of it). The
    #: settle's balance term alone left bodies 2-10 degrees off along the ray at any weight (x10
    #: too): the keypoints hardly see that direction, and L-BFGS on the whole pose does not find
    #: the turn about the feet. Training seeds 0-19: pass 40 -> 65 %, PJE 182 -> 165 mm (with
    #: ``sole_flat``; docs/experiments.md)
    lean_after_settle: bool = True
    lean_margin_m: float | None = 0.04
    #: each lean pass starts from, and is judged on, the body as the settle's last moves leave it
    #: (legs levelled, rescaled onto the floor: :func:`_onto_floor`), not the body before them:
    #: a lean that sinks one foot 23 mm reads a polygon the levelled legs then take away
    #: (training seed 29: 28 mm inside before, 92 mm outside after). False: the lean passes
    #: first, the last moves once after them (the code before 2026-12-24)
    lean_from_final: bool = True
    lean_passes: int = 3  #: lean and plant this many times (the planted feet change the polygon)
    #: at most this much lean over the passes (degrees): a true body leans 0.2-1.7 degrees from
    #: where its image puts it, the fits 2-10; training seed 4 (a sitter fitted as crouching, no
    #: seat) went 18 degrees, its 2D error to 12 px, and stayed off balance
    lean_max_deg: float = 10.0
    #: also lean about the camera ray itself (sideways in the image) by up to this much a pass
    #: (degrees), at three times the cost of the lean across the ray (:func:`lean_rotation`);
    #: 0: across the ray only. Off: at 3, training seeds 0-19 kept 75 % passing and the 2D error
    #: rose 3.86 -> 4.42 px (docs/experiments.md)
    lean_side_max_deg: float = 0.0
    #: the lean may take the body this much deeper into an object than it was (metres); the
    #: last step (``clear_iterations``) then slides the object out of the way
    lean_object_allowance_m: float = 0.0
    #: last of all, with the body final: slide the objects along the floor (centre x and z; sizes,
    #: yaws and the floor fixed; a sitter may rest in its seat) out of the body and out of each
    #: other, their boxes still reprojecting onto their detections (:func:`_make_room`), when a body vertex is
    #: deeper than ``clear_trigger_m`` inside an object, an object's surface inside the body, or
    #: one object's surface deeper than it inside another. Nothing moved the objects after the
    #: body's last moves (the settle, the lean, the rescale onto the floor), and the check found
    #: a leg 2-8 cm inside a desk, a bed or a sofa and two objects 3-5 cm into each other.
    #: 0 iterations: off (the code before 2026-12-17)
    clear_iterations: int = 60
    clear_lr_m: float = 0.005       #: Adam, metres per step
    clear_weight: float = 1e5       #: on the squared depths (m^2), against lambda1's pixels
    clear_trigger_m: float = 0.003
    #: steps without a shallower deepest violation: stop. 30 stopped training seed 38 (a thigh
    #: 84 mm in a desk) at 83 mm; at 60 it went on to 2 mm in 45 steps
    clear_patience: int = 60
    #: ... and stop after this many steps when the deepest violation is not yet this much
    #: shallower than before the first (m)
    clear_stall_steps: int = 10
    clear_stall_m: float = 1e-4
    #: the objects' surface samples may lie this deep inside one another (the check's hulls
    #: round a template's corners outward by a few millimetres)
    clear_overlap_m: float = 0.0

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
    support: str = "feet"  # what carries the body: "feet" (the floor) or "seat" (an object)
    mode: str = ""  # the Stage I pose mode ("standing", "sitting_...")
    feet_down: bool = True  # a seated body's feet reach the floor (their lowest point near it)
    subset_foot: torch.Tensor | None = None  # (S,) sole part (see _sole_parts), -1 not a sole
    subset_bottom: torch.Tensor | None = None  # (S,) rest height over its sole's bottom (m), nan off it
    subset_seat: torch.Tensor | None = None  # (S,) bool: seat and back of the thighs
    subset_volume: torch.Tensor | None = None  # (S,) lumped volume (m^3) for the centre of mass
    subset_count: torch.Tensor | None = None  # (S,) vertices each subset vertex stands for
    near: torch.Tensor | None = None  # (len(ids),) bool: within ``active_distance_m`` of an object
    foot: torch.Tensor | None = None  # the subset's arrays restricted to ``ids`` (see _refresh)
    bottom: torch.Tensor | None = None
    seat: torch.Tensor | None = None
    volume: torch.Tensor | None = None
    count: torch.Tensor | None = None


def _uses_physics(config: JointFitConfig) -> bool:
    return any(getattr(config, t) for t in PHYSICS_TERMS)


def _make_body(model: BodyModel, params: BodyParams, terms: BodyTerms, rot: torch.Tensor,
               config: JointFitConfig) -> _Body:
    regions = torch.unique(torch.cat([model.region_vertex_ids(r) for r in CONTACT_REGIONS]))
    sparse = torch.arange(0, model.num_vertices, config.vertex_stride)
    subset = torch.unique(torch.cat([sparse, regions[::config.contact_stride]]))
    contact = torch.isin(subset, torch.cat([model.region_vertex_ids(r) for r in config.contact_regions]
                                           or [torch.zeros(0, dtype=torch.long)]))
    body = _Body(model, params, terms, subset, contact, rot, subset, contact)
    if _uses_physics(config):
        with torch.no_grad():
            out = model(params)
            verts = out.vertices[0].double() @ rot.double().T
        body.subset_volume, body.subset_count = LP.sample_weights(verts, model.faces, subset,
                                                                  _nearest_sample(model, subset))
        body.subset_foot = _sole_parts(model, out, subset, config.sole_parts)
        body.subset_bottom = sole_bottom(model, subset, config.sole_bottom_m)
        seat = torch.cat([model.region_vertex_ids("seat"), model.region_vertex_ids("thighs_back")])
        body.subset_seat = torch.isin(subset, seat)
    return body


#: per body model: (subset, each vertex's nearest subset vertex in the model's rest pose and
#: mean shape). The search over (vertices x subset) took 1-1.5 s a reconstruction; any
#: assignment keeps the lumped volumes' sums exact, and the rest pose's stays local on the
#: surface in every pose. (The rest pose, not the first body seen: a result must not depend on
#: which reconstruction a process ran before it.)
_NEAREST: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _nearest_sample(model: BodyModel, subset: torch.Tensor) -> torch.Tensor:
    cached = _NEAREST.get(model)
    if cached is None or not torch.equal(cached[0], subset):
        with torch.no_grad():
            rest = model(model.zero_params(1)).vertices[0]
        cached = (subset.clone(), LP.nearest_sample(rest, subset))
        _NEAREST[model] = cached
    return cached[1]


def _sole_parts(model: BodyModel, out: BodyOutput, subset: torch.Tensor, halves: bool = True) -> torch.Tensor:
    """(S,) which part of a sole each subset vertex is on, -1 for the rest: 0 / 1 the left /
    right sole (nearer that ankle); with ``halves``, 2 * side + 0 for the heel half and + 1 for
    the toe half (split at the median along the heel-to-big-toe direction of the pose ``out``)."""
    soles = model.region_vertex_ids("soles")
    verts = out.vertices[0, soles]
    ankles = out.keypoints[0, [INDEX["left_ankle"], INDEX["right_ankle"]]]  # (2, 3)
    side = torch.cdist(verts, ankles).argmin(dim=1)
    part = side.clone()
    if halves:
        for k, name in enumerate(("left", "right")):
            on = side == k
            if not bool(on.any()):
                continue
            axis = out.keypoints[0, INDEX[f"{name}_big_toe"]] - out.keypoints[0, INDEX[f"{name}_heel"]]
            along = verts[on] @ axis
            part[on] = 2 * k + (along > along.median()).long()
    full = torch.full((model.num_vertices,), -1, dtype=torch.long)
    full[soles] = part
    return full[subset]


def sole_bottom(model: BodyModel, subset: torch.Tensor, within_m: float) -> torch.Tensor:
    """(S,) for each subset vertex on the bottom of a sole, its height (m) over that sole's lowest
    vertex in the standing rest pose (mean shape; :func:`standing_rest`, up :func:`root_up`);
    NaN for the others. The bottom is the sole vertices within ``within_m`` of the lowest: 8 mm
    takes 182 of Anny's 839 per sole, from the heel to the toes."""
    with torch.no_grad():
        params = standing_rest(model, torch.zeros(model.num_shape))
        out = model(params)
        up = torch.as_tensor(root_up(model, params), dtype=out.vertices.dtype)
        soles = model.region_vertex_ids("soles")
        height = out.vertices[0, soles] @ up
        ankles = out.keypoints[0, [INDEX["left_ankle"], INDEX["right_ankle"]]]
        side = torch.cdist(out.vertices[0, soles], ankles).argmin(dim=1)
        rel = torch.full_like(height, math.nan)
        for k in (0, 1):
            on = side == k
            if bool(on.any()):
                rel[on] = height[on] - height[on].min()
        rel = torch.where(rel <= within_m, rel, torch.full_like(rel, math.nan))
        full = torch.full((model.num_vertices,), math.nan, dtype=rel.dtype)
        full[soles] = rel
    return full[subset].double()


def support_kind(body_mode: str, seat_distance_m: float, seat_height_m: float,
                 max_seat_distance_m: float = 0.15, min_seat_height_m: float = 0.2) -> str:
    """What carries a body: ``"seat"`` when its Stage I pose is a sitting one, its seat region is
    within ``max_seat_distance_m`` of an object and that region is at least ``min_seat_height_m``
    above the floor (a chair, a sofa, a bed); ``"feet"`` (the floor) otherwise: standing,
    crouching, or sitting with nothing under it.
    """
    seated = body_mode.startswith("sitting")
    return "seat" if seated and seat_distance_m < max_seat_distance_m and seat_height_m > min_seat_height_m \
        else "feet"


def _support(mode: str, seat_distance_m: float, seat_height_m: float, config: JointFitConfig) -> str:
    """:func:`support_kind` with Stage II's distance bound: the seat search's growth plus 0.15 m."""
    return support_kind(mode, seat_distance_m, seat_height_m, max_seat_distance_m=config.seat_search_m + 0.15)


def sittable(state: SceneState) -> torch.Tensor:
    """(O,) bool: which of the scene's objects can carry a sitter, by their templates' category
    (``Category.supports_sitting``; the generic box counts: an inferred seat is one)."""
    return torch.tensor([t.category == GENERIC or CATEGORIES[t.category].supports_sitting for t in state.templates],
                        dtype=torch.bool)


def seat_under(seat_world: torch.Tensor, state: SceneState, config: JointFitConfig,
               among: torch.Tensor | None = None) -> tuple[int | None, float, float]:
    """The object under a body's seat region and how close: (its index or None, the seat
    region's distance to it in metres (inf without one), the region's lowest point over the
    floor in metres). Only an object under the region's centre, its footprint grown by
    ``seat_search_m``, counts (not the table the person sits at), and only one of ``among``.

    Args:
        seat_world: (P, 3) the seat and thigh-back vertices (world frame, metres).
        among: (O,) bool, the objects that may count; None: those that can carry a sitter
            (:func:`sittable`) with ``config.seats_only``, else all.
    """
    if among is None and config.seats_only and state.num_objects:
        among = sittable(state)
    seat_object, dist = None, math.inf
    with torch.no_grad():
        if state.num_objects:
            centre, size = state.box_centre(), state.size()
            d, _ = sdf_and_normal_to_boxes(seat_world, state.grids, state.half_extent, centre, size, state.yaw)
            local = torch.einsum("oji,oj->oi", yaw_matrix(state.yaw), seat_world.mean(dim=0) - centre)  # (O, 3)
            under = (local[:, [0, 2]].abs() <= size[:, [0, 2]] / 2 + config.seat_search_m).all(dim=1)
            if among is not None:
                under = under & among
            if bool(under.any()):
                nearest = torch.where(under, d.min(dim=1).values, torch.full_like(d[:, 0], math.inf))
                seat_object = int(nearest.argmin())
                dist = float(nearest[seat_object])
        height = float(seat_world[:, 1].min() - state.floor_y)
    return seat_object, dist, height


def seat_along_ray(seat_world: torch.Tensor, mode: str, state: SceneState, config: JointFitConfig,
                   steps: int = 51) -> tuple[float, int] | None:
    """The depth factor nearest 1 (of ``steps`` on a log scale within ``max_rescale``) at which a
    sitting body's seat region, scaled about the camera (the world origin) by it, is over an
    object that carries it (:func:`seat_under`, :func:`support_kind`), and that object's index;
    None when no factor puts one there or the pose does not sit.

    Args:
        seat_world: (P, 3) the seat and thigh-back vertices (world frame, metres).
        mode: the Stage I pose mode ("sitting..." sits).
    """
    if not mode.startswith("sitting"):
        return None
    logs = torch.linspace(-config.max_rescale, config.max_rescale, steps, dtype=torch.float64)
    for log_factor in logs[torch.argsort(logs.abs(), stable=True)].tolist():
        factor = math.exp(log_factor)
        obj, dist, height = seat_under(seat_world * factor, state, config)
        if _support(mode, dist, height, config) == "seat":
            return factor, obj
    return None


def _seat_region_world(fit: PersonFit, model: BodyModel, state: SceneState) -> torch.Tensor:
    """(P, 3) a Stage I fit's seat and thigh-back vertices in the world frame of ``state``'s camera."""
    ids = torch.cat([model.region_vertex_ids("seat"), model.region_vertex_ids("thighs_back")]).numpy()
    rot = world_from_cam(state.pitch.detach(), state.roll.detach()).to(torch.float32)
    return torch.as_tensor(fit.vertices[ids], dtype=torch.float32) @ rot.T


def _near_starts(fit: PersonFit, ratio: float, sitting: bool):
    """(start, its loss, the winner's loss) for each of ``fit.others``, in order, whose pose sits
    (``sitting``) or does not, and whose Stage I loss is within ``ratio`` of the winner's."""
    def loss_of(start: PersonFit, missing: float) -> float:
        return fit.start_losses.get(start.mode + ("+flipped" if start.flipped else ""), missing)

    best = loss_of(fit, math.nan)
    for other in fit.others:
        loss = loss_of(other, math.inf)
        if other.mode.startswith("sitting") == sitting and loss <= best * (1.0 + ratio):
            yield other, loss, best


def seated_alternative(fit: PersonFit, model: BodyModel, state: SceneState, config: JointFitConfig) -> PersonFit | None:
    """A sitting start of ``fit`` to take instead of its winning pose, or None.

    One image often fits a sitter about as well crouching (training seed 4: crouching 887,
    sitting 896, the crouching body then 183 mm off balance with no seat under it). When the
    winner does not sit, the best of ``fit.others`` that does, whose Stage I loss is within
    ``sit_switch_ratio`` of the winner's and whose seat region rests on an object of the scene
    (:func:`seat_under`, :func:`support_kind`), is returned; 0 turns the test off."""
    if config.sit_switch_ratio <= 0.0 or fit.mode.startswith("sitting"):
        return None
    for other, loss, best in _near_starts(fit, config.sit_switch_ratio, sitting=True):
        _, dist, height = seat_under(_seat_region_world(other, model, state), state, config)
        if _support(other.mode, dist, height, config) == "seat":
            logger.info("the person sits: the %s start (loss %.1f) over the %s one (%.1f), a seat under it",
                        other.mode, loss, fit.mode, best)
            return other
    return None


def standing_alternative(fit: PersonFit, model: BodyModel, state: SceneState, config: JointFitConfig,
                         detected: torch.Tensor | None = None) -> PersonFit | None:
    """A non-sitting start of ``fit`` to take instead of its sitting winner, or None.

    Stratified tuning seed 53 (a person standing with a hand on a table, 8 px of keypoint noise):
    sitting 8159, standing 8335, and the sitting body rested on the table. When the winner sits,
    no detected seat carries it (:func:`seat_under` among the detected objects that can carry a
    sitter) and another detected object would, the best of ``fit.others`` that does not sit,
    whose Stage I loss is within ``stand_switch_ratio`` of the winner's, is returned; 0 turns
    the test off.

    Args:
        detected: (O,) bool, the objects a detector gave (not a seat inferred under the winner);
            None: all.
    """
    if config.stand_switch_ratio <= 0.0 or not config.seats_only or not fit.mode.startswith("sitting") \
            or not state.num_objects:
        return None
    detected = torch.ones(state.num_objects, dtype=torch.bool) if detected is None else detected
    seat = _seat_region_world(fit, model, state)
    _, dist, height = seat_under(seat, state, config, among=detected & sittable(state))
    if _support(fit.mode, dist, height, config) == "seat":
        return None
    _, dist, height = seat_under(seat, state, config, among=detected)
    if _support(fit.mode, dist, height, config) != "seat":
        return None
    for other, loss, best in _near_starts(fit, config.stand_switch_ratio, sitting=False):
        logger.info("the person does not sit: the %s start (loss %.1f) over the %s one (%.1f), which rests "
                    "on no seat", other.mode, loss, fit.mode, best)
        return other
    return None


def _choose_support(body: _Body, state: SceneState, mode: str, config: JointFitConfig) -> int | None:
    """Decide once, from the Stage I body and the scene before the first round, what carries
    the body (``body.support``, ``body.feet_down``); returns the index of the object it sits on,
    or None. The object must lie under the seat region's centre, its footprint grown by
    ``seat_search_m`` (the body and the chair are placed apart, each from its own image evidence:
    a seat 7 cm in front of its chair's box was read as a body sitting on nothing)."""
    if body.subset_seat is None:
        return None
    with torch.no_grad():
        verts = body.model(body.params).vertices[0] @ body.rot.T
        seat = verts[body.subset[body.subset_seat]]
    seat_object, dist, height = seat_under(seat, state, config)
    body.support = _support(mode, dist, height, config)
    logger.debug("stage II: pose %s, seat %.3f m from the object under it, %.3f m above the floor: support %s",
                 mode, dist, height, body.support)
    if body.support == "feet" and config.seat_along_ray:
        found = seat_along_ray(seat, mode, state, config)
        if found is not None:
            factor, seat_object = found
            body.params = rescale_body(body.model, body.params, factor)
            body.support = "seat"
            logger.debug("stage II: body rescaled by %.3f along its ray onto the seat of object %d", factor,
                         seat_object)
    return seat_object if body.support == "seat" else None


def _soles_world(body: _Body) -> torch.Tensor:
    """(S, 3) the subset's sole vertices (world frame) of the body as it is."""
    with torch.no_grad():
        return body.model(body.params, vertex_ids=body.subset[body.subset_foot >= 0]).vertices[0] @ body.rot.T


def _feet_down(soles_world: torch.Tensor, floor_y: float, config: JointFitConfig) -> bool:
    """Whether a body's lowest sole point is within ``feet_down_m`` of the floor."""
    return float(soles_world[:, 1].min()) - floor_y < config.feet_down_m


def seat_depth_factor(seat_points_world: torch.Tensor, signed_distance: Callable[[torch.Tensor], torch.Tensor],
                      max_log: float, target_m: float = 0.0, count: int = 20, steps: int = 61,
                      soles_world: torch.Tensor | None = None, floor_y: float = 0.0,
                      max_below_m: float = 0.03) -> float:
    """How much farther (> 1) or nearer (< 1) a seated body must be, scaled about the camera (at
    the world origin; its image unchanged), for its seat region to rest on the object under it.

    The region's bottom, its ``count`` lowest points (world y), must lie ``target_m`` from the
    object's surface on average. The factors exp(t), t in [-max_log, max_log] on ``steps``
    points, are tried and the nearest to the target wins (the nearest to 1 among equals); with
    ``soles_world``, factors that put a sole more than ``max_below_m`` under the floor are out
    unless every factor does.

    Args:
        seat_points_world: (P, 3) seat-region vertices (world frame, metres).
        signed_distance: (N, 3) world points -> (N,) signed distance to the seat object (metres).
        soles_world: (S, 3) sole vertices (world) or None; floor_y: the floor's height (m).
    """
    logs = torch.linspace(-max_log, max_log, steps, dtype=torch.float64)
    pts = seat_points_world.double()
    bottom = pts[torch.argsort(pts[:, 1])[:count]]
    scaled = (logs.exp()[:, None, None] * bottom[None]).reshape(-1, 3)
    gap = signed_distance(scaled.float()).double().reshape(steps, -1).mean(dim=1)
    cost = (gap - target_m).abs() + 1e-6 * logs.abs()
    if soles_world is not None:
        lowest = float(soles_world.double()[:, 1].min())
        below = floor_y - logs.exp() * lowest > max_below_m  # (steps,) the scaled soles under the floor
        if not bool(below.all()):
            cost = torch.where(below, torch.full_like(cost, math.inf), cost)
    return float(logs[int(cost.argmin())].exp())


def _rescale_onto_seat(body: _Body, state: SceneState, seat_object: int, config: JointFitConfig) -> float:
    """Rescale a seated body about the camera (:func:`rescale_body`) so that its seat rests on
    object ``seat_object`` (:func:`seat_depth_factor`); with its feet down, the geometric mean of
    that factor and the floor's (:func:`floor_depth_factor`): the seat and the floor weigh alike
    (on the seat alone the bundled example came 2.5 % nearer than on the floor, and its body
    then tipped 12 degrees off its chair in the check's simulation). Returns the factor."""
    with torch.no_grad():
        seat = body.model(body.params, vertex_ids=body.subset[body.subset_seat]).vertices[0] @ body.rot.T
        o = slice(seat_object, seat_object + 1)
        centre, size = state.box_centre()[o], state.size()[o]

        def distance(points: torch.Tensor) -> torch.Tensor:
            return sdf_and_normal_to_boxes(points, state.grids[o], state.half_extent, centre, size,
                                           state.yaw[o])[0][0]

        soles = _soles_world(body)
        factor = seat_depth_factor(seat, distance, config.max_rescale, config.support_target_m,
                                   soles_world=soles, floor_y=float(state.floor_y))
        if _feet_down(soles, float(state.floor_y), config):
            floor = floor_depth_factor(soles, float(state.floor_y))
            bound = math.exp(config.max_rescale)
            factor = math.sqrt(factor * min(bound, max(1.0 / bound, floor)))
    if factor != 1.0:
        body.params = rescale_body(body.model, body.params, factor)
    return factor


def floor_depth_factor(sole_points_world: torch.Tensor, floor_y: float, lowest: int = 20,
                       target_m: float = 0.0) -> float:
    """How much farther (> 1) or nearer (< 1) the body must be for its soles to meet the floor.

    The support point is the mean of the ``lowest`` sole points; along its camera ray (the
    camera sits at the world origin) it meets the height ``floor_y + target_m`` at ``factor``
    times its distance.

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
    return (float(floor_y) + target_m) / float(low[1])


def _physics_summary(body: _Body, state: SceneState, config: JointFitConfig) -> dict[str, float]:
    """The physics terms of the final body as distances (millimetres): the root of each term."""
    _refresh(body, state, config)
    with torch.no_grad():
        terms = _joint_terms(state, _posed_world(body, body.params), body, config)
    return {f"{k}_mm": round(1000 * math.sqrt(max(float(terms[k]), 0.0)), 2) for k in PHYSICS_TERMS if k in terms}


def lean_over_support(com_world: torch.Tensor, sole_points_world: torch.Tensor,
                      band_m: float = 0.01) -> tuple[torch.Tensor, torch.Tensor]:
    """The lean that puts a standing body's centre of mass over its support along the camera ray.

    The pivot is the mean of the sole points within ``band_m`` of the lowest; the axis is the
    horizontal one across the ray from the camera (the world origin) to the pivot; the angle
    brings the centre of mass's offset along that ray to zero at its height above the pivot.
    A body turned so about its feet keeps nearly its image: its points move toward or away from
    the camera.

    Args:
        com_world: (3,) centre of mass (world, metres). sole_points_world: (S, 3) sole vertices.

    Returns:
        (3,) the rotation vector (world frame, radians) and (3,) the pivot (world).
    """
    pts = sole_points_world.double()
    pivot = pts[pts[:, 1] <= pts[:, 1].min() + band_m].mean(dim=0)
    ray = pivot.clone()
    ray[1] = 0.0
    if float(ray.norm()) < 1e-9:
        return torch.zeros(3, dtype=torch.float64), pivot
    ray = ray / ray.norm()
    along = float((com_world.double() - pivot) @ ray)
    height = float(com_world[1] - pivot[1])
    axis = torch.linalg.cross(torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), ray)
    return axis * -math.atan2(along, max(height, 1e-3)), pivot


def hull_depth(support_xz: torch.Tensor, points_xz: torch.Tensor) -> torch.Tensor | None:
    """(N,) how far each of the (N, 2) floor points lies inside the convex hull of the (P, 2)
    ``support_xz`` (metres; negative outside: the largest facet violation, a lower bound of the
    distance), or None when the hull is degenerate (fewer than three points, a line)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        eq = torch.as_tensor(ConvexHull(support_xz.double().numpy()).equations)  # n.p + c <= 0 inside
    except (QhullError, ValueError):
        return None
    return -(points_xz.double() @ eq[:, :2].T + eq[:, 2]).max(dim=1).values


def lean_angle(com_world: torch.Tensor, pivot: torch.Tensor, axis: torch.Tensor, support_xz: torch.Tensor,
               margin_m: float, max_rad: float = math.radians(15.0), steps: int = 241) -> float:
    """The smallest turn (radians) about the unit ``axis`` through ``pivot`` (world, horizontal)
    that puts the floor projection of ``com_world`` at least ``margin_m`` inside the convex hull
    of ``support_xz`` (P, 2) (the polygon held fixed: the feet are planted again after the turn);
    when no turn within ``max_rad`` does, the one that puts it deepest (least outside). Searched
    on ``steps`` (odd) angles in [-max_rad, max_rad], zero among them. (The lean to the pivot itself, the first choice,
    took seed 15 of the training scenes from 45 to 187 mm PJE where 28 mm of lean was missing.)"""
    half = max(steps // 2, 1)
    theta = max_rad * torch.arange(-half, half + 1, dtype=torch.float64) / half  # 0 exactly in it
    theta = theta[torch.argsort(theta.abs(), stable=True)]
    k = axis.double() / axis.double().norm()
    turned = pivot.double() + (axis_angle_to_matrix(theta[:, None] * k)
                               @ (com_world.double() - pivot.double())[:, None])[..., 0]  # (T, 3)
    depth = hull_depth(support_xz, turned[:, [0, 2]])
    if depth is None:
        return 0.0
    ok = torch.nonzero(depth >= margin_m).squeeze(1)
    return float(theta[ok[0]] if ok.numel() else theta[depth.argmax()])


def lean_rotation(com_world: torch.Tensor, pivot: torch.Tensor, axis: torch.Tensor, side_axis: torch.Tensor,
                  support_xz: torch.Tensor, margin_m: float, max_rad: float, side_max_rad: float,
                  side_weight: float = 3.0, steps: int = 61, side_steps: int = 21) -> torch.Tensor:
    """:func:`lean_angle` in two directions: the (3,) rotation vector ``a * axis + s * side_axis``
    (world, about ``pivot``) of least ``|a| + side_weight |s|`` that puts the floor projection of
    ``com_world`` ``margin_m`` inside the hull of ``support_xz``, or the deepest when none does;
    ``a`` on ``steps`` angles in [-max_rad, max_rad], ``s`` on ``side_steps`` in
    [-side_max_rad, side_max_rad]. A turn about the ray (``side_axis``) tilts the body sideways in
    the image, hence its weight."""
    a = max_rad * torch.linspace(-1.0, 1.0, steps, dtype=torch.float64)
    b = side_max_rad * torch.linspace(-1.0, 1.0, side_steps, dtype=torch.float64)
    aa, bb = torch.meshgrid(a, b, indexing="ij")
    rotvecs = aa.reshape(-1, 1) * axis.double() + bb.reshape(-1, 1) * side_axis.double()  # (N, 3)
    turned = pivot.double() + (axis_angle_to_matrix(rotvecs) @ (com_world.double() - pivot.double())[:, None])[..., 0]
    depth = hull_depth(support_xz, turned[:, [0, 2]])
    if depth is None:
        return torch.zeros(3, dtype=torch.float64)
    cost = aa.reshape(-1).abs() + side_weight * bb.reshape(-1).abs()
    ok = depth >= margin_m
    pick = int(torch.where(ok, cost, torch.full_like(cost, math.inf)).argmin()) if bool(ok.any()) else int(depth.argmax())
    return rotvecs[pick]


def _lean(body: _Body, state: SceneState, margin_m: float | None = None, band_m: float = 0.01,
          max_rad: float = math.radians(15.0), side_max_rad: float = 0.0, allowance_m: float = 0.0) -> float:
    """Turn the body about its feet (global orientation and translation, camera frame) around
    the floor axis across the camera ray: by :func:`lean_over_support` (the centre of mass over
    the pivot), or with ``margin_m`` by the smallest turn that puts it that far inside the
    polygon of the sole points within ``band_m`` of the floor (of the sole bottoms when fewer
    than three are; :func:`lean_angle`, at most ``max_rad``). Returns the angle (radians)."""
    with torch.no_grad():
        verts = body.model(body.params, vertex_ids=body.subset).vertices[0].double() @ body.rot.double().T
        com = LP.centre_of_mass(verts, body.subset_volume.double(), body.subset_count.double())
        rotvec, pivot = lean_over_support(com, verts[body.subset_foot >= 0])
        if float(rotvec.norm()) > max_rad:
            rotvec = rotvec * (max_rad / float(rotvec.norm()))
        if margin_m is not None:
            axis = rotvec / rotvec.norm() if float(rotvec.norm()) > 1e-9 else None
            soles = verts[body.subset_foot >= 0]
            support = soles[soles[:, 1] - float(state.floor_y) <= band_m]
            if len(support) < 3:
                support = verts[~torch.isnan(body.subset_bottom)]
            if axis is None or len(support) < 3:
                return 0.0
            if side_max_rad > 0.0:  # also about the ray itself (sideways in the image)
                side = torch.tensor([pivot[0], 0.0, pivot[2]], dtype=torch.float64)
                side = side / side.norm()
                turn = lean_rotation(com, pivot, axis, side, support[:, [0, 2]], margin_m, max_rad, side_max_rad)
                angle = float(turn.norm())
                axis = turn / angle if angle > 0.0 else axis
            else:
                angle = lean_angle(com, pivot, axis, support[:, [0, 2]], margin_m, max_rad)
            cleared = _clear_of_objects(state, verts, pivot, axis, angle, allowance_m)
            if logger.isEnabledFor(logging.DEBUG):  # a hull of its own: only when it is printed
                logger.debug("stage II: lean %.1f deg wanted, %.1f deg clear of the objects; centre of mass %.0f mm "
                             "inside the support polygon of %d points (unturned)", math.degrees(angle),
                             math.degrees(cleared), 1e3 * _depth_or_inf(support[:, [0, 2]], com), len(support))
            rotvec = axis * cleared
        rot = body.rot.double()
        turn = rot.T @ axis_angle_to_matrix(rotvec) @ rot  # the same turn in the camera frame
        pivot_cam = rot.T @ pivot
        p = body.params
        orient = turn @ axis_angle_to_matrix(p.global_orient[0].double())
        body.params = p.with_(global_orient=_rotvec(orient).to(p.global_orient.dtype)[None],
                              transl=(turn @ (p.transl[0].double() - pivot_cam) + pivot_cam).to(p.transl.dtype)[None])
    return float(rotvec.norm())


def _depth_or_inf(support_xz: torch.Tensor, com_world: torch.Tensor) -> float:
    """How far (m) the floor projection of (3,) ``com_world`` lies inside the hull of (P, 2)
    ``support_xz`` (:func:`hull_depth`); -inf when the hull is degenerate."""
    depth = hull_depth(support_xz, com_world[None, [0, 2]])
    return -math.inf if depth is None else float(depth[0])


def support_depth(body: _Body, state: SceneState, band_m: float) -> float:
    """How far (m) the floor projection of a body's centre of mass lies inside the polygon of
    its sole points within ``band_m`` of the floor (negative: outside, a lower bound of the
    distance; -inf with fewer than three such points). The planted feet change which points are
    in the band, so the lean's passes are compared by it."""
    with torch.no_grad():
        verts = body.model(body.params, vertex_ids=body.subset).vertices[0].double() @ body.rot.double().T
        com = LP.centre_of_mass(verts, body.subset_volume.double(), body.subset_count.double())
        soles = verts[body.subset_foot >= 0]
        support = soles[soles[:, 1] - float(state.floor_y) <= band_m]
        return _depth_or_inf(support[:, [0, 2]], com) if len(support) >= 3 else -math.inf


def _clear_of_objects(state: SceneState, verts_world: torch.Tensor, pivot: torch.Tensor, axis: torch.Tensor,
                      angle: float, allowance_m: float = 0.0, halvings: int = 4) -> float:
    """``angle`` halved (up to ``halvings`` times, then 0) until the body's (P, 3) points turned
    by it about ``axis`` through ``pivot`` are no deeper inside any object than unturned plus
    ``allowance_m``: a lean must not push a hand into its table (training seed 2)."""
    if not state.num_objects or angle == 0.0:
        return angle
    centre, size = state.box_centre().detach(), state.size().detach()

    def depth(theta: float) -> float:
        turn = axis_angle_to_matrix(axis * theta)
        pts = ((verts_world.double() - pivot) @ turn.T + pivot).float()
        d, _ = sdf_and_normal_to_boxes(pts, state.grids, state.half_extent, centre, size, state.yaw.detach())
        return float(torch.relu(-d).max())

    limit = depth(0.0) + allowance_m
    for _ in range(halvings):
        if depth(angle) <= limit:
            return angle
        angle *= 0.5
    return angle if depth(angle) <= limit else 0.0


def _ankle_rows(model: BodyModel) -> list[int]:
    """The rows of ``body_pose`` that turn the feet: SMPL-X's ankles, Anny's ``foot`` bones."""
    names = [n.lower() for n in model.free_bones]
    rows = [i for i, n in enumerate(names) if "ankle" in n]
    return rows or [i for i, n in enumerate(names) if n.startswith("foot")]


def _leg_rows(model: BodyModel) -> list[int]:
    """The rows of ``body_pose`` of both legs: SMPL-X's hips, knees and ankles, Anny's
    ``upperleg01``, ``lowerleg01`` and ``foot`` bones."""
    names = [n.lower() for n in model.free_bones]
    rows = [i for i, n in enumerate(names) if any(k in n for k in ("hip", "knee", "ankle"))]
    return rows or [i for i, n in enumerate(names) if n.startswith(("upperleg01", "lowerleg01", "foot"))]


def _plant_feet(body: _Body, state: SceneState, config: JointFitConfig, iterations: int = 30,
                rows: list[int] | None = None, floor_y: float | None = None,
                hold: tuple[Intrinsics, float] | None = None, free_floor: bool = False) -> float:
    """Turn the ankles alone (the rest of the body fixed) so that the soles lie flat on the
    floor: L-BFGS on the ankle rotations against the support terms (``sole_flat``,
    ``foot_support``, ``below_floor``) and the ankles' joint limits. Returns the final objective.

    ``rows`` other ``body_pose`` rows to turn instead (e.g. :func:`_leg_rows`); ``floor_y`` another
    floor height (world, m); ``hold`` = (intrinsics, weight per px^2): the keypoints' projections
    kept where they were, so that the turn stays within the image's evidence. ``free_floor``: the
    soles lie flat on a plane at a height of their own (an offset from the floor, optimised
    with the ankles; the rescale onto the floor that follows closes it): ankles higher over the
    floor than a flat foot allows otherwise tip the feet down onto an edge."""
    rows = _ankle_rows(body.model) if rows is None else rows
    on = body.subset_foot >= 0
    if not rows or not bool(on.any()):
        return 0.0
    ids, foot, bottom = body.subset[on], body.subset_foot[on], body.subset_bottom[on].float()
    flat = ~torch.isnan(bottom)
    p = body.params.detach()
    ankles = p.body_pose[0, rows].clone().requires_grad_(True)
    lower, upper = body.model.pose_lower[rows], body.model.pose_upper[rows]
    floor0 = float(state.floor_y) if floor_y is None else floor_y
    offset = torch.zeros((), requires_grad=free_floor)
    opt = torch.optim.LBFGS([ankles, offset] if free_floor else [ankles], lr=1.0, max_iter=iterations,
                            line_search_fn="strong_wolfe")
    if hold is not None:
        with torch.no_grad():
            held = project(body.model(p).keypoints[0], hold[0])

    def objective() -> torch.Tensor:
        pose = p.body_pose.clone()
        pose[0, rows] = ankles
        out = body.model(p.with_(body_pose=pose), vertex_ids=ids)
        verts = out.vertices[0] @ body.rot.T
        h = verts[:, 1] - (floor0 + offset)
        loss = config.below_floor * LP.below_surface(h, config.floor_tolerance_m)
        loss = loss + config.foot_support * sum(LP.support_gap(h[foot == k], config.support_target_m)
                                                for k in range(4) if bool((foot == k).any()))
        if bool(flat.any()):
            loss = loss + config.foot_support * LP.flat_on_surface(
                h[flat], bottom[flat], config.support_target_m + config.sole_flat_slack_m)
        if hold is not None:
            loss = loss + hold[1] * ((project(out.keypoints[0], hold[0]) - held) ** 2).sum(dim=1).mean()
        return loss + 1e3 * ((torch.relu(ankles - upper) + torch.relu(lower - ankles)) ** 2).sum()

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = objective()
        loss.backward()
        return loss

    opt.step(closure)
    with torch.no_grad():
        final = float(objective())
        if math.isfinite(final):
            pose = p.body_pose.clone()
            pose[0, rows] = ankles.detach()
            body.params = p.with_(body_pose=pose)
    return final


def _level_feet(body: _Body, state: SceneState, config: JointFitConfig, intr: Intrinsics) -> float:
    """Bring a standing body's two feet to one height when they are further apart in height than
    the last rescale's split covers (``both_feet_high_m`` + ``floor_tolerance_m``): the legs'
    hips, knees and ankles turned (:func:`_plant_feet` with :func:`_leg_rows`) so that both soles
    rest on a floor at the higher foot's lowest point, the keypoints' projections held
    (``level_feet_hold`` per px^2). The lean across the camera ray lifts the farther of two feet
    set apart along the ray (training seeds 29, 53, 74; 53: 14 mm), and the check's support polygon
    then holds one heel. Returns the spread (m) before, 0 when nothing was done."""
    floor = float(state.floor_y)
    lows = _feet_lowest(body, floor)
    spread = abs(lows[0] - lows[1])
    if not math.isfinite(spread) or spread <= config.both_feet_high_m + config.floor_tolerance_m:
        return 0.0
    _plant_feet(body, state, config, rows=_leg_rows(body.model), floor_y=floor + max(lows),
                hold=(intr, config.level_feet_hold))
    if logger.isEnabledFor(logging.DEBUG):  # one more body evaluation: only when it is printed
        after = _feet_lowest(body, floor)
        logger.debug("stage II: feet levelled, %.1f mm apart in height -> %.1f mm", 1e3 * spread,
                     1e3 * abs(after[0] - after[1]))
    return spread


def _rotvec(matrix: torch.Tensor) -> torch.Tensor:
    """(3, 3) rotation -> (3,) rotation vector."""
    from scipy.spatial.transform import Rotation

    return torch.as_tensor(Rotation.from_matrix(matrix.numpy()).as_rotvec())


def _onto_floor(body: _Body, state: SceneState, config: JointFitConfig, intr: Intrinsics | None) -> float:
    """The settle's last moves of a body on its feet: with ``intr``, its legs levelled
    (:func:`_level_feet`, when ``level_feet``); then rescaled about the camera onto the floor
    (:func:`both_feet_target`, unless :func:`settle_needed` says it rests already). Returns the
    rescale's factor (1 when none)."""
    floor = float(state.floor_y)
    if intr is not None and config.level_feet and config.both_feet_high_m is not None:
        _level_feet(body, state, config, intr)
    target = config.support_target_m
    lows = _feet_lowest(body, floor)
    if config.both_feet_high_m is not None:
        target = both_feet_target(lows, target, config.both_feet_high_m, config.floor_tolerance_m)
    if not settle_needed(lows, target, config):
        return 1.0
    return _rescale_onto_floor(body, floor, config, lowest=1, target_m=target, passes=2)


def both_feet_target(feet_lowest_m: tuple[float, float], target_m: float, high_m: float, below_m: float) -> float:
    """Where to put a standing body's lowest sole point (metres over the floor) so that both
    feet rest on it: ``target_m``, unless the other foot's lowest point, ``feet_lowest_m``'s
    spread higher, would then be more than ``high_m`` over the floor; then lower by the excess,
    down to ``-below_m`` (the foot pressed that far into the floor). A body rescaled about the
    camera keeps the difference between its feet, so this splits it between them."""
    spread = abs(feet_lowest_m[0] - feet_lowest_m[1])
    return max(-below_m, min(target_m, high_m - spread))


def settle_needed(feet_lowest_m: tuple[float, float], target_m: float, config: JointFitConfig) -> bool:
    """Whether the last rescale moves a standing body whose feet's lowest points are
    ``feet_lowest_m`` over the floor (m) to put the lowest at ``target_m``: not when
    ``config.settle_dead_band`` and the lowest already lies between ``floor_tolerance_m`` under
    the floor and ``target_m`` over it, the other within ``both_feet_high_m`` over it."""
    lo, hi = min(feet_lowest_m), max(feet_lowest_m)
    high = config.both_feet_high_m if config.both_feet_high_m is not None else config.support_target_m
    resting = -config.floor_tolerance_m <= lo <= target_m and hi <= high
    return not (config.settle_dead_band and resting)


def _feet_lowest(body: _Body, floor_y: float) -> tuple[float, float]:
    """Each foot's lowest sole point (metres over the floor), left then right (by the nearer
    ankle), of the body as it is."""
    model = body.model
    with torch.no_grad():
        out = model(body.params)
        soles = model.region_vertex_ids("soles")
        side = _sole_parts(model, out, soles, halves=False)
        heights = (out.vertices[0, soles] @ body.rot.T)[:, 1] - floor_y
    return tuple(float(heights[side == k].min()) if bool((side == k).any()) else math.inf for k in (0, 1))


def _rescale_onto_floor(body: _Body, floor_y: float, config: JointFitConfig, lowest: int, target_m: float,
                        passes: int) -> float:
    """Rescale the body about the camera (its image unchanged, :func:`rescale_body`) so that the
    mean of its ``lowest`` sole vertices is ``target_m`` above the floor (:func:`floor_depth_factor`);
    ``passes`` > 1 repeats it (the rescale changes the shape a little too). Returns the total
    factor, bounded by ``max_rescale``."""
    model, total = body.model, 1.0
    for _ in range(passes):
        with torch.no_grad():
            soles = model(body.params).vertices[0][model.region_vertex_ids("soles")] @ body.rot.T
        factor = floor_depth_factor(soles, floor_y, lowest, target_m)
        bound = config.max_rescale - abs(math.log(total))
        factor = math.exp(max(-bound, min(bound, math.log(factor))))
        if factor == 1.0:
            break
        body.params = rescale_body(model, body.params, factor)
        total *= factor
    return total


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
        near = torch.zeros(len(body.subset), dtype=torch.bool)
        if state.num_objects:
            dist, _ = sdf_and_normal_to_boxes(sub, state.grids, state.half_extent, state.box_centre(), state.size(),
                                              state.yaw)
            near = dist.min(dim=0).values < config.active_distance_m  # near, or inside at any depth
            keep |= near
        if body.subset_volume is not None and _uses_physics(config):
            keep[:] = True  # the centre of mass and the support need the whole subset
    body.ids = body.subset[keep]
    body.near = near[keep]
    body.normals = normals[keep]
    body.is_contact = body.subset_contact[keep]
    if body.subset_volume is not None:
        body.foot, body.seat = body.subset_foot[keep], body.subset_seat[keep]
        body.bottom = body.subset_bottom[keep].float()
        body.volume, body.count = body.subset_volume[keep].float(), body.subset_count[keep].float()
    body.problem = body.terms.problem(body.ids)


def _joint_terms(state: SceneState, verts_world: torch.Tensor, body: _Body,
                 config: JointFitConfig) -> dict[str, torch.Tensor]:
    """The joint terms on the vertex subset; the sums over vertices (contact, penetration) are
    scaled by the subsampling stride so that they estimate the paper's sums over all vertices."""
    # the boxes on a floor these terms cannot move: a body in a chair pushes the chair, not the
    # floor under every object (only body-ground, when it may, and the boxes' reprojection move it)
    size, centre = state.size(), state.box_centre(floor_gradient=False)
    out = {"body_ground": LJ.body_ground(verts_world, state.floor_y)}
    seat_distance = None
    if state.num_objects and (config.contact or config.body_penetration or config.seat_support
                              or (config.balance and body.support == "seat")):
        dist, normal = sdf_and_normal_to_boxes(verts_world, state.grids, state.half_extent, centre, size,
                                               state.yaw)
        seat_distance = dist.min(dim=0).values
        out.update(_scene_contact_terms(state, verts_world, body, config, dist, normal, centre, size))
    if body.volume is not None and _uses_physics(config):
        out.update(_physics_terms(verts_world, state.floor_y, body, config, seat_distance))
    return out


def _physics_terms(verts_world: torch.Tensor, floor_y: torch.Tensor, body: _Body, config: JointFitConfig,
                   seat_distance: torch.Tensor | None) -> dict[str, torch.Tensor]:
    """Below-floor, support and balance on the active subset (all of it: see :func:`_refresh`).
    ``seat_distance``: (P,) each vertex's signed distance to the nearest object, or None."""
    heights = verts_world[:, 1] - floor_y.detach()
    out = {"below_floor": LP.below_surface(heights, config.floor_tolerance_m)}
    soles = body.foot >= 0
    if body.support == "seat" and seat_distance is not None:
        out["seat_support"] = LP.support_gap(seat_distance[body.seat], config.support_target_m)
        if body.feet_down:  # the feet rest on the floor too
            out["foot_support"] = LP.support_gap(heights[soles], config.support_target_m)
        points = soles | body.seat
        support_heights = torch.where(body.seat, seat_distance, heights)[points]
    else:
        out["foot_support"] = sum(LP.support_gap(heights[body.foot == k], config.support_target_m)
                                  for k in range(4) if bool((body.foot == k).any()))
        points, support_heights = soles, heights[soles]
    if config.sole_flat and body.bottom is not None and (body.support == "feet" or body.feet_down):
        on = ~torch.isnan(body.bottom)
        if bool(on.any()):
            out["sole_flat"] = LP.flat_on_surface(heights[on], body.bottom[on],
                                                  config.support_target_m + config.sole_flat_slack_m)
    if config.balance and bool(points.any()):
        com = LP.centre_of_mass(verts_world, body.volume, body.count)
        out["balance"] = LP.balance(com[[0, 2]], verts_world[points][:, [0, 2]], support_heights,
                                    config.support_band_m, config.balance_margin_m)
    return out


def _scene_contact_terms(state: SceneState, verts_world: torch.Tensor, body: _Body, config: JointFitConfig,
                         dist: torch.Tensor, normal: torch.Tensor, centre: torch.Tensor,
                         size: torch.Tensor) -> dict[str, torch.Tensor]:
    """Contact and body-scene penetration from the objects' distance fields sampled once."""
    out = {}
    if config.contact:
        mask = body.is_contact
        out["contact"] = config.contact_stride * LJ.contact_from_sdf(
            dist[:, mask], normal[:, mask], body.normals[mask], config.contact_rho, config.contact_max_angle_deg)
    if config.body_penetration:
        out["body_penetration"] = config.vertex_stride * LJ.penetration_from_sdf(dist)
        if config.object_in_body:
            surface = place_points(state.surface, centre, size, state.yaw)
            # the vertices near an object only: the others are farther than any overlap this
            # round (see _refresh), and the (points x vertices) nearest-vertex search was a
            # quarter of Stage II's time over the whole subset
            near = body.near if body.near is not None and body.near.shape[0] == verts_world.shape[0] else slice(None)
            out["body_penetration"] = out["body_penetration"] + LJ.object_in_body(
                surface, verts_world[near], body.normals[near])
    return out


def _object_distance(state: SceneState, points: torch.Tensor, centre: torch.Tensor, size: torch.Tensor,
                     yaw: torch.Tensor) -> torch.Tensor:
    """(O, P) signed distances (metres) of (P, 3) world points to the placed templates: exact from
    their convex parts when every template has them (:mod:`holoscene.scene.parts`), else the
    grids'."""
    if state.parts is not None:
        return distance_to_parts(points, state.parts, centre, size, yaw)
    return sdf_and_normal_to_boxes(points, state.grids, state.half_extent, centre, size, yaw)[0]


def _room_terms(state: SceneState, verts: torch.Tensor | None, normals: torch.Tensor | None,
                overlap_m: float, seat: tuple[int, torch.Tensor] | None = None) -> tuple[dict[str, torch.Tensor], float]:
    """The violations :func:`_make_room` removes, as squared depths (m^2), and the deepest of them
    (metres, detached): body vertices inside objects, object points inside the body (``verts``:
    (V, 3) world-frame body vertices, ``normals`` theirs, or None) and object points more than
    ``overlap_m`` inside other objects. ``seat``: (the object a sitter sits on, (V,) bool: the
    vertices that sit on it): those vertices inside it, and its points inside the body, do not
    count (a sitter rests on its seat; its shins in the seat's front edge do). With the
    templates' convex parts (every built-in one) the distances are exact
    (:mod:`holoscene.scene.parts`); else the grids'."""
    centre, size = state.box_centre(floor_gradient=False), state.size()
    if state.parts is not None:
        overlap, deepest_t = LS.parts_overlap(state.room_points, state.parts, centre, size, state.yaw, overlap_m)
        deepest = float(deepest_t) - overlap_m
    else:
        overlap = LS.object_overlap(state.overlap_surface, state.grids, state.half_extent, centre, size, state.yaw,
                                    overlap_m)
        deepest = math.sqrt(float(overlap.detach()))  # from a sum of squares: at least the deepest point
    terms = {"object_overlap": overlap}
    if verts is not None and verts.shape[0]:
        dist = _object_distance(state, verts, centre, size, state.yaw)
        others = list(range(state.num_objects))
        if seat is not None:
            k, on_seat = seat
            resting = torch.zeros_like(dist, dtype=torch.bool)
            resting[k] = on_seat
            dist = torch.where(resting, torch.ones_like(dist), dist)
            others.remove(k)
        terms["body_in_object"] = LJ.penetration_from_sdf(dist)
        surface = place_points(state.room_points[others], centre[others], size[others], state.yaw[others])
        terms["object_in_body"] = LJ.object_in_body(surface, verts, normals)
        deepest = max(deepest, float(-dist.detach().min()), math.sqrt(float(terms["object_in_body"].detach())))
    return terms, deepest


def _make_room(body: _Body | None, state: SceneState, intr: Intrinsics, config: JointFitConfig,
               seat_object: int | None) -> dict[str, float]:
    """With the body final, slide the objects along the floor out of the body and out of each
    other (Adam on the centres' x and z; sizes, yaws and the floor fixed), while lambda1 keeps
    their boxes on their detections. A sitter's seat (``seat_object``) moves too, but its seat
    and the backs of its thighs may rest in it (:func:`_room_terms`).

    Runs only when a violation is deeper than ``clear_trigger_m``; returns {"steps", "before_mm",
    "after_mm"} (the deepest violation before and after, see :func:`_room_terms`), {} when off.
    """
    if state.num_objects == 0 or not config.clear_iterations:
        return {}
    verts = normals = seat = None
    if body is not None:
        with torch.no_grad():
            full = body.model(body.params).vertices[0] @ body.rot.T
            all_normals = vertex_normals(full, body.model.faces)
            # only vertices an object can reach in the steps allowed (a step moves at most ~lr)
            reach = config.clear_iterations * config.clear_lr_m + 0.05
            # the parts' distance is a lower bound outside: no reachable vertex is left out
            d = _object_distance(state, full, state.box_centre(), state.size(), state.yaw)
            near = d.min(dim=0).values < reach
            verts, normals = full[near], all_normals[near]
            if seat_object is not None:
                sitting = torch.cat([body.model.region_vertex_ids("seat"), body.model.region_vertex_ids("thighs_back")])
                seat = (seat_object, torch.isin(torch.nonzero(near).squeeze(1), sitting))
    with torch.no_grad():
        _, before = _room_terms(state, verts, normals, config.clear_overlap_m, seat)
    if before <= config.clear_trigger_m:
        return {"steps": 0, "before_mm": round(1000 * before, 1), "after_mm": round(1000 * before, 1)}
    state.on_floor = config.objects_on_floor
    state.centre.requires_grad_(True)
    opt = torch.optim.Adam([state.centre], lr=config.clear_lr_m)
    best, since, steps = (before, state.centre.detach().clone()), 0, 0
    for steps in range(1, config.clear_iterations + 1):
        opt.zero_grad()
        terms, deepest = _room_terms(state, verts, normals, config.clear_overlap_m, seat)
        if deepest < best[0]:
            best, since = (deepest, state.centre.detach().clone()), 0
        since += 1
        # done, or stuck (Adam circling a violation it cannot remove), or never moving it at all
        # (a sitter sunk into its seat by vertices other than the seat's: no slide along the floor
        # lifts it; 31 steps of about 0.1 s each went to such seats)
        stalled = steps > config.clear_stall_steps and before - best[0] < config.clear_stall_m
        if deepest <= config.clear_trigger_m or since > config.clear_patience or stalled:
            break
        loss = config.reprojection * LS.box_reprojection(state.outline_cam(), state.boxes_2d, intr,
                                                         config.reprojection_beta_px)
        loss = loss + config.clear_weight * sum(terms.values())
        loss.backward()
        state.centre.grad[:, 1] = 0.0
        opt.step()
        if config.objects_on_floor:
            state.stand_on_floor()
    state.centre.requires_grad_(False)
    with torch.no_grad():
        state.centre.copy_(best[1])
    logger.debug("stage II: objects moved out of the way in %d steps, deepest %.1f -> %.1f mm", steps,
                 1000 * before, 1000 * best[0])
    return {"steps": steps, "before_mm": round(1000 * before, 1), "after_mm": round(1000 * best[0], 1)}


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
    joint = replace(config, contact=weights["contact"], body_penetration=weights["body_penetration"],
                    **{t: 0.0 for t in PHYSICS_TERMS})  # the physics terms move the body only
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
    b, rescale, seat_object = None, 1.0, None
    if body is not None:
        model, fit, terms = body
        rot = world_from_cam(state.pitch.detach(), state.roll.detach()).to(torch.float32)
        b = _make_body(model, fit.params.detach(), terms, rot, config)
        b.mode = fit.mode
        seat_object = _choose_support(b, state, fit.mode, config)
        if config.body_on_floor and config.rescale_onto_seat and seat_object is not None:
            rescale = _rescale_onto_seat(b, state, seat_object, config)
            logger.debug("stage II: body rescaled by %.3f to sit on object %d", rescale, seat_object)
        elif config.body_on_floor:
            rescale = _rescale_onto_floor(b, float(state.floor_y), config, lowest=20, target_m=0.0, passes=1)
            logger.debug("stage II: body rescaled by %.3f to stand on the floor", rescale)
        if b.subset_foot is not None:  # the physics terms' bodies only
            b.feet_down = _feet_down(_soles_world(b), float(state.floor_y), config)
    leaves = [state.centre, state.log_size, state.floor_y]
    state.on_floor = config.objects_on_floor
    for p in leaves:
        p.requires_grad_(True)
    opt = torch.optim.Adam([{"params": [state.centre], "lr": config.lr_centre},
                            {"params": [state.log_size], "lr": config.lr_log_size},
                            {"params": [state.floor_y], "lr": config.lr_floor}])
    evaluations, body_s, scene_s = 0, 0.0, 0.0
    no_physics = replace(config, **{t: 0.0 for t in PHYSICS_TERMS})
    for k in range(config.outer_iterations):
        # the physics terms in the last ``physics_rounds`` rounds only (and in the settle)
        round_config = config if k >= config.outer_iterations - config.physics_rounds else no_physics
        if b is not None:
            _refresh(b, state, round_config)
        if b is not None and config.optimise_body:
            t = time.perf_counter()
            evaluations += _body_step(b, state, round_config)
            body_s += time.perf_counter() - t
        if config.optimise_scene:
            t = time.perf_counter()
            last = k >= config.outer_iterations - config.scene_penetration_rounds
            _scene_step(b, state, intr, opt, config, last)
            scene_s += time.perf_counter() - t
    for p in leaves:
        p.requires_grad_(False)
    settle, lean_deg = 1.0, 0.0
    # seat_object is set only for a seated body (_choose_support), as the first rescale onto it
    if seat_object is not None and config.reseat and config.body_on_floor and config.rescale_onto_seat:
        settle = _rescale_onto_seat(b, state, seat_object, config)
        logger.debug("stage II: body rescaled by %.3f onto its seat again", settle)
    if b is not None and config.settle and config.settle_iterations and config.optimise_body and _uses_physics(config):
        t = time.perf_counter()
        if config.lean_before_settle and b.support == "feet":
            logger.debug("stage II: body leant %.1f deg over its feet", math.degrees(_lean(b, state)))
            logger.debug("stage II: feet planted (objective %.3g)", _plant_feet(b, state, config))
        _refresh(b, state, config)
        evaluations += _body_step(b, state, replace(config, body_iterations=config.settle_iterations))
        body_s += time.perf_counter() - t
    finished = False
    if (b is not None and config.settle and config.lean_after_settle and b.support == "feet" and b.subset_foot is not None
            and not b.mode.startswith("sitting")):  # a sitter with no seat found is not leant onto its feet
        t = time.perf_counter()
        if config.lean_from_final:
            settle = _onto_floor(b, state, config, intr)
            finished = True
        best = (support_depth(b, state, config.support_band_m), b.params, 0.0, settle)
        for _ in range(config.lean_passes):
            budget = math.radians(max(config.lean_max_deg - lean_deg, 0.0))
            angle = _lean(b, state, config.lean_margin_m, config.support_band_m, budget,
                          math.radians(config.lean_side_max_deg), config.lean_object_allowance_m)
            if finished and angle == 0.0:
                break
            lean_deg += math.degrees(angle)
            logger.debug("stage II: body leant %.1f deg over its feet, feet planted (objective %.3g)",
                         math.degrees(angle), _plant_feet(b, state, config, free_floor=config.plant_free_floor))
            if finished:
                settle *= _onto_floor(b, state, config, intr)  # the log's factor: all of them so far
            depth = support_depth(b, state, config.support_band_m)
            if depth > best[0]:
                best = (depth, b.params, lean_deg, settle)
        _, b.params, lean_deg, settle = best  # the pass that left the centre of mass deepest inside
        if not finished and config.level_feet and config.both_feet_high_m is not None:
            _level_feet(b, state, config, intr)
        body_s += time.perf_counter() - t
    if b is not None and config.settle and b.support == "feet" and not finished:
        settle = _onto_floor(b, state, config, None)
    t = time.perf_counter()
    room = _make_room(b, state, intr, config, seat_object if b is not None and b.support == "seat" else None)
    scene_s += time.perf_counter() - t
    physics = {} if b is None or b.volume is None else _physics_summary(b, state, config)
    log = {"seconds": time.perf_counter() - t0, "body_seconds": body_s, "scene_seconds": scene_s,
           "body_evaluations": evaluations, "body_rescale": rescale, "settle_rescale": settle,
           "lean_deg": round(lean_deg, 2), "room": room, "support": None if b is None else b.support, "physics": physics,
           "body_steps_skipped": 0 if b is None else b.diverged}
    return (b.params if b is not None else None), log
