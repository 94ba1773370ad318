"""``check_scene``: decompose, build the MuJoCo scene, measure, simulate, and judge."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import mujoco
import numpy as np

from physics_check import analysis
from physics_check.config import CheckConfig
from physics_check.errors import SimulationError
from physics_check.frames import yup_to_zup, zup_to_yup
from physics_check.mjscene import Contact, SimBody, SimParams, build_model, contacts, simulate
from physics_check.prepare import PreparedMesh, prepare_mesh, resolve_cache_dir
from physics_check.report import ObjectStability, PairReport, Report, SupportReport
from physics_check.scene import FLOOR, Scene, validate_scene

log = logging.getLogger(__name__)


def check_scene(scene: Scene, config: CheckConfig | None = None,
                picture_path: str | Path | None = None) -> Report:
    """Check a scene's physical plausibility; see :class:`CheckConfig` for every threshold.

    Raises :class:`SceneInputError` (field named) for invalid input, :class:`DecompositionError`
    or :class:`SimulationError` if coacd or MuJoCo fail on valid input. With ``picture_path``,
    also draws the scene with its penetrating regions marked as a PNG there.
    """
    config = config or CheckConfig()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    validate_scene(scene, config.max_faces, max_total_faces=config.max_total_faces,
                   max_meshes=config.max_meshes)
    cache_dir = resolve_cache_dir(config)
    prepared = [prepare_mesh(m, config, cache_dir) for m in scene.meshes]
    timings["decompose"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    floor_y = float(scene.floor_y)
    found = static_contacts(prepared, floor_y, config)
    pairs = analysis.pair_reports(found, 1e-3 * config.contact_tolerance_mm,
                                  1e-3 * config.penetration_eps_mm)
    if config.intersection_volumes:
        add_intersection_volumes(pairs, prepared, floor_y)
    timings["contacts"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    objects, obj_warnings = object_stability(prepared, floor_y, config)
    support, body_warnings = [], []
    for body in (p for p in prepared if p.mesh.role == "body"):
        s, w = body_support(body, prepared, found, floor_y, config)
        support.append(s)
        body_warnings += w
    timings["simulate"] = time.perf_counter() - t2
    report = judge(pairs, support, objects, obj_warnings + body_warnings, config, floor_y)
    report.notes = artefact_notes(pairs)
    if not support:
        report.notes.append("no body in the scene: body_supported is vacuously true")
    report.part_contacts = [pc for b in prepared if b.mesh.role == "body"
                            for pc in body_part_contacts(b, found, config)]
    report.meshes = [p.info() for p in prepared]
    if picture_path is not None:
        t3 = time.perf_counter()
        report.picture = str(save_picture(prepared, floor_y, found, picture_path, config,
                                          report.notes))
        timings["picture"] = time.perf_counter() - t3
    timings["total"] = time.perf_counter() - t0
    report.timings_s = timings
    log.info("checked %d meshes in %.2f s: %s", len(scene.meshes), timings["total"],
             "plausible" if report.plausible else "; ".join(report.reasons))
    return report


def save_picture(prepared: list[PreparedMesh], floor_y: float, found: list[Contact],
                 path: str | Path, config: CheckConfig, notes: list[str]) -> Path:
    """Render with MuJoCo when asked or available (``picture_renderer``), else draw with Pillow."""
    from physics_check.picture import draw_scene
    from physics_check.picture_mujoco import mujoco_rendering_available, render_mujoco

    use_mujoco = config.picture_renderer == "mujoco" or (
        config.picture_renderer == "auto" and mujoco_rendering_available())
    if use_mujoco:
        try:
            return render_mujoco(prepared, floor_y, found, path)
        except Exception as exc:  # any OpenGL failure: fall back to the drawing
            if config.picture_renderer == "mujoco":
                raise SimulationError(f"MuJoCo offscreen rendering failed: {exc}") from exc
            notes.append(f"MuJoCo rendering failed ({exc}); drew the picture with Pillow")
    return draw_scene(prepared, floor_y, found, path)


def sim_bodies(prepared: list[PreparedMesh], free_role: str | None, free_name: str | None,
               config: CheckConfig) -> list[SimBody]:
    """MuJoCo bodies (z-up) for every mesh; free if its role is ``free_role`` or its name is
    ``free_name``, static otherwise. Mass = density x the mesh's volume (the parts' volume if the
    mesh is not watertight)."""
    out = []
    for p in prepared:
        density = config.body_density if p.mesh.role == "body" else config.object_density
        density *= p.density_scale()
        free = p.mesh.role == free_role or p.mesh.name == free_name
        out.append(SimBody(p.mesh.name, tuple(yup_to_zup(part) for part in p.decomposition.parts),
                           density, free))
    return out


def static_contacts(prepared: list[PreparedMesh], floor_y: float,
                    config: CheckConfig) -> list[Contact]:
    """Every contact closer than the contact tolerance, in the scene as given (no motion).

    All bodies get free joints here (MuJoCo skips contacts between two static bodies), but the
    model is never stepped.
    """
    params = SimParams(timestep=config.timestep, margin=1e-3 * config.contact_tolerance_mm,
                       friction=config.friction)
    bodies = [SimBody(b.name, b.parts_zup, b.density, True)
              for b in sim_bodies(prepared, None, None, config)]
    model = build_model(bodies, floor_y, params)
    return contacts(model, mujoco.MjData(model))


def add_intersection_volumes(pairs: list[PairReport], prepared: list[PreparedMesh],
                             floor_y: float) -> None:
    """Fill ``intersection_volume_cm3`` of penetrating pairs from the repaired meshes."""
    by_name = {p.mesh.name: p for p in prepared}
    for pair in pairs:
        if not pair.penetrating:
            continue
        a = by_name[pair.a]
        b = by_name.get(pair.b) if pair.b != FLOOR else None
        vol = analysis.intersection_volume(a.vertices, a.faces, None if b is None else b.vertices,
                                           None if b is None else b.faces, floor_y)
        pair.intersection_volume_cm3 = None if vol is None else 1e6 * vol


def artefact_notes(pairs: list[PairReport]) -> list[str]:
    """Notes for pairs whose convex parts overlap while the meshes themselves do not."""
    return [f"{p.a} / {p.b}: convex parts overlap by {p.max_depth_mm:.1f} mm but the meshes do "
            "not intersect (a decomposition artefact)"
            for p in pairs if p.penetrating and p.intersection_volume_cm3 is not None
            and p.intersection_volume_cm3 < 1e-3]


def sim_params(config: CheckConfig) -> SimParams:
    return SimParams(timestep=config.timestep, margin=0.0, friction=config.friction)


def object_stability(prepared: list[PreparedMesh], floor_y: float,
                     config: CheckConfig) -> tuple[list[ObjectStability], list[str]]:
    """Simulate the objects as free bodies (bodies fixed) and summarise each one's motion."""
    if not config.simulate or not any(p.mesh.role == "object" for p in prepared):
        return [], []
    model = build_model(sim_bodies(prepared, "object", None, config), floor_y, sim_params(config))
    motions, warnings = simulate(model, config.object_sim_s)
    out = []
    for name, m in motions.items():
        drop = 1e3 * float(m.com_start[2] - m.com_end[2])
        disp = 1e3 * float(np.linalg.norm(m.com_end - m.com_start))
        tilt = analysis.tilt_deg(m)
        finite = bool(np.all(np.isfinite(m.com_end)))
        stable = (finite and tilt < config.max_tilt_deg and drop < config.max_drop_mm
                  and disp < config.max_displacement_mm)
        out.append(ObjectStability(name=name, mass_kg=m.mass, displacement_mm=disp, drop_mm=drop,
                                   tilt_deg=tilt, stable=stable))
    return out, [f"object simulation: {w}" for w in warnings]


def body_support(body: PreparedMesh, prepared: list[PreparedMesh], found: list[Contact],
                 floor_y: float, config: CheckConfig) -> tuple[SupportReport, list[str]]:
    """Static support (contacts under the body, centre of mass over their polygon) and a rigid
    simulation of the body for ``body_sim_s`` with everything else fixed."""
    name = body.mesh.name
    tol = 1e-3 * config.contact_tolerance_mm
    pts, supporters = analysis.support_points(found, name, tol, config.support_normal_min)
    on_floor = analysis.floor_support_points(body.decomposition.parts, floor_y, tol)
    if len(on_floor):
        pts = np.concatenate([pts, on_floor])
        supporters = sorted(set(supporters) | {FLOOR})
    for other in prepared:
        if other is body:
            continue
        resting = analysis.resting_points(body.decomposition.parts, other.decomposition.parts, tol,
                                          config.support_normal_min)
        if len(resting):
            pts = np.concatenate([pts, resting])
            supporters = sorted(set(supporters) | {other.mesh.name})
    model = build_model(sim_bodies(prepared, None, name, config), floor_y, sim_params(config))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    com = zup_to_yup(data.xipos[model.body(name).id])
    margin, area = analysis.polygon_margin(pts[:, [0, 2]], com[[0, 2]])
    drop, tilt, warnings = 0.0, 0.0, []
    if config.simulate:
        motions, warnings = simulate(model, config.body_sim_s)
        m = motions[name]
        drop, tilt = 1e3 * float(m.com_start[2] - m.com_end[2]), analysis.tilt_deg(m)
    inside = bool(len(pts) > 0 and margin >= 0.0)
    supported = (inside and np.isfinite(drop) and drop < config.max_body_drop_mm
                 and tilt < config.body_max_tilt_deg)
    report = SupportReport(
        body=name, mass_kg=float(model.body_subtreemass[model.body(name).id]),
        lowest_point_above_floor_mm=1e3 * float(body.vertices[:, 1].min() - floor_y),
        com=com.tolist(), support_points=len(pts), support_polygon_area_m2=area,
        com_inside_support_polygon=inside,
        com_margin_mm=1e3 * margin if np.isfinite(margin) else None, supporters=supporters, sim_com_drop_mm=drop, sim_tilt_deg=tilt,
        supported=bool(supported))
    return report, [f"body simulation ({name}): {w}" for w in warnings]


def body_part_contacts(body: PreparedMesh, found: list[Contact], config: CheckConfig) -> list:
    """Which parts of one body touch what, named by the part hulls or the vertex labels."""
    m = body.mesh
    names = None
    if m.part_labels is not None:
        lab = np.asarray(m.part_labels)
        names = np.array([m.part_names[i] if m.part_names else str(i) for i in lab], dtype=object)
    return analysis.part_contacts(found, m.name, body.decomposition.labels, m.world_vertices(),
                                  names, 1e-3 * config.contact_tolerance_mm)


def judge(pairs: list[PairReport], support: list[SupportReport],
          objects: list[ObjectStability], warnings: list[str], config: CheckConfig,
          floor_y: float) -> Report:
    """The verdict: plausible unless some pair penetrates deeper than ``max_penetration_mm``, a
    body is unsupported, an object is unstable, or a simulation raised a warning."""
    reasons = []
    max_pen = max((p.max_depth_mm for p in pairs), default=0.0)
    for p in pairs:
        if p.max_depth_mm > config.max_penetration_mm:
            reasons.append(f"{p.a} penetrates {p.b} by {p.max_depth_mm:.1f} mm "
                           f"(> {config.max_penetration_mm:g} mm)")
    for s in support:
        if not s.supported:
            reasons.append(_unsupported_reason(s, config))
    for o in objects:
        if not o.stable:
            reasons.append(f"{o.name} is unstable: tilt {o.tilt_deg:.1f} deg, "
                           f"{_vertical(o.drop_mm, 'drop', 'rise', '.1f')}, moved {o.displacement_mm:.0f} mm in "
                           f"{config.object_sim_s:g} s")
    reasons += [f"simulation warning: {w}" for w in warnings]
    body_ok = all(s.supported for s in support)
    objects_ok = all(o.stable for o in objects)
    return Report(plausible=not reasons, max_penetration_mm=max_pen, pairs=pairs,
                  body_supported=body_ok, objects_stable=objects_ok, reasons=reasons,
                  support=support, objects=objects, sim_warnings=warnings, floor_y=floor_y,
                  config=config.to_dict())


def _unsupported_reason(s: SupportReport, config: CheckConfig) -> str:
    if s.support_points == 0:
        return (f"{s.body} has no support: lowest point "
                f"{s.lowest_point_above_floor_mm:.0f} mm above the floor, no contact below it")
    if not s.com_inside_support_polygon:
        return f"{s.body}: centre of mass {-s.com_margin_mm:.0f} mm outside its support polygon"
    return (f"{s.body} falls: centre of mass {_vertical(s.sim_com_drop_mm, 'drops', 'rises', '.0f')}, "
            f"tilts {s.sim_tilt_deg:.1f} deg in {config.body_sim_s:g} s")


def _vertical(drop_mm: float, down: str, up: str, fmt: str) -> str:
    """A vertical motion in words: "drops 12 mm", or "rises 12 mm" for a negative drop."""
    return f"{down if drop_mm >= 0 else up} {abs(drop_mm):{fmt}} mm"
