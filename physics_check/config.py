"""The configuration of a physics check: one frozen dataclass, echoed in every report."""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from physics_check.decompose import CoacdConfig
from physics_check.errors import SceneInputError

ObjectDecomposition = Literal["coacd", "hull", "shell_hulls"]
PictureRenderer = Literal["auto", "pillow", "mujoco"]
OpenMeshDecomposition = Literal["shell_hulls", "coacd"]
BodyDecomposition = Literal["auto", "part_hulls", "coacd", "hull"]


@dataclass(frozen=True)
class CheckConfig:
    """Every threshold and switch of :func:`physics_check.check_scene`.

    Distances in millimetres (``_mm``), densities in kg/m^3, times in seconds.

    Penetration: a pair penetrates when its depth exceeds ``penetration_eps_mm``; the scene is
    implausible when the deepest pair exceeds ``max_penetration_mm``. Contacts count within
    ``contact_tolerance_mm``. Support: contact points whose normal toward the body is within
    ``acos(support_normal_min)`` of vertical, and the vertices of the body's convex parts within
    ``contact_tolerance_mm`` of the floor or of an upward-facing face of another mesh's convex
    part, form the support polygon (MuJoCo reports only 3-4
    contacts per part and plane, a patch of a flat sole: on standing ground-truth bodies whose
    rigid simulation stayed at rest, 0.2 mm drop, the contacts alone put the centre of mass
    86 mm outside). Stability (NOTES.md 5):
    an object is stable if after ``object_sim_s`` it tilted less than ``max_tilt_deg`` and dropped
    less than ``max_drop_mm`` (and, our addition, moved less than ``max_displacement_mm``: an
    object thrown out of a penetration is not at rest); a body is supported if its centre of mass projects inside its
    support polygon and drops less than ``max_body_drop_mm`` in ``body_sim_s``.

    Decomposition: objects by ``coacd`` (cached on disk under ``cache_dir``, default
    ``$PHYSICS_CHECK_CACHE_DIR`` or ``~/.cache/holoscene/coacd``), one convex ``hull``, or
    ``shell_hulls`` (the surface as a shell, below: milliseconds where coacd takes minutes on a
    detailed mesh of 10 000+ faces, e.g. a catalogue sofa; a part deeper than the shell inside an
    object is not seen as deeper); bodies
    by ``part_hulls`` (one hull per labelled part), ``coacd`` or ``hull``; ``auto`` takes
    ``part_hulls`` when the body mesh has part labels and ``coacd`` otherwise. Meshes above
    ``max_faces`` faces, scenes above ``max_total_faces`` or ``max_meshes`` are refused. A mesh that stays open after repair (merging vertices,
    filling small holes) is decomposed as a shell (``shell_hulls``: ``shell_parts`` patches,
    ``shell_thickness_mm`` thick) unless ``open_mesh_decomposition`` is ``coacd`` (which
    remeshes it itself: minutes for small meshes).

    Picture: ``pillow`` draws the meshes with penetrating regions red (always works); ``mujoco``
    renders MuJoCo's convex parts offscreen (needs ``MUJOCO_GL=egl`` or ``osmesa``); ``auto``
    tries MuJoCo when such a platform is configured and falls back to Pillow.
    """

    # Why each threshold has its value (the ground truth of the scene benchmark, true bodies on
    # true furniture, passes 100 % with all of them: docs/benchmarks.md; none was moved so that a
    # reconstruction passes):
    #: a contact or a part vertex within 1 cm supports: what a foot on a floor leaves after the
    #: convex decomposition's rounding (a few mm), and the optimiser's own band
    contact_tolerance_mm: float = 10.0
    #: a pair penetrates from 1 mm (below it: MuJoCo's contact noise between resting hulls)
    penetration_eps_mm: float = 1.0
    #: 2 cm: the synthetic ground truth keeps within 1 cm of its furniture on the exact mesh and
    #: the convex parts add a few mm (a true seated body reached 18 mm on its chair's parts)
    max_penetration_mm: float = 20.0
    #: a support normal within 60 degrees of vertical (a seat's front edge holds, a wall does not)
    support_normal_min: float = 0.5
    #: solid wood furniture, 400-700 kg/m^3; a body about as dense as water (985-1060 kg/m^3)
    object_density: float = 500.0
    body_density: float = 1000.0
    #: objects simulated 1 s (NOTES.md 5's stable ratio: 200 steps at 1/60 s; an unstable object
    #: shows within the first second here), bodies 0.5 s (a fall has begun by then)
    object_sim_s: float = 1.0
    body_sim_s: float = 0.5
    #: stable: tilts under 5 degrees and drops under 5 cm (NOTES.md 5, the stable ratio) ...
    max_tilt_deg: float = 5.0
    max_drop_mm: float = 50.0
    #: ... and (ours) moves under 10 cm: an object thrown out of a penetration is not at rest
    max_displacement_mm: float = 100.0
    #: a body is supported when it also drops under 5 cm and tilts under 10 degrees in its
    #: 0.5 s: a rigid body settling onto its contacts sinks millimetres; one that falls, more
    max_body_drop_mm: float = 50.0
    body_max_tilt_deg: float = 10.0
    #: MuJoCo's default step (2 ms); friction of rubber or wood on wood (0.6-0.9)
    timestep: float = 0.002
    friction: float = 0.8
    simulate: bool = True
    intersection_volumes: bool = True
    object_decomposition: ObjectDecomposition = "coacd"
    body_decomposition: BodyDecomposition = "auto"
    coacd: CoacdConfig = field(default_factory=CoacdConfig)
    body_coacd: CoacdConfig = field(default_factory=lambda: CoacdConfig(
        threshold=0.05, mcts_iterations=50, mcts_nodes=10, resolution=1000, max_input_faces=4000))
    cache_dir: str | None = None
    use_cache: bool = True
    max_faces: int = 300_000
    max_total_faces: int = 1_000_000
    max_meshes: int = 200
    open_mesh_decomposition: OpenMeshDecomposition = "shell_hulls"
    shell_parts: int = 48
    shell_thickness_mm: float = 10.0
    picture_renderer: PictureRenderer = "auto"

    def __post_init__(self) -> None:
        """Refuse values that make no sense or could make a check run for ever."""
        bounds = {"timestep": (1e-4, 0.01), "object_sim_s": (0.0, 10.0), "body_sim_s": (0.0, 10.0),
                  "max_faces": (4, 2_000_000), "max_total_faces": (4, 5_000_000),
                  "max_meshes": (1, 1000), "object_density": (1.0, 1e5),
                  "body_density": (1.0, 1e5), "friction": (0.0, 10.0),
                  "support_normal_min": (0.0, 1.0), "contact_tolerance_mm": (0.0, 1000.0),
                  "shell_parts": (1, 256), "shell_thickness_mm": (0.1, 200.0)}
        for name, (lo, hi) in bounds.items():
            value = getattr(self, name)
            if not lo <= value <= hi:
                raise SceneInputError(f"config.{name}", f"must be in [{lo:g}, {hi:g}], got {value}")
        for name in ("penetration_eps_mm", "max_penetration_mm", "max_tilt_deg", "max_drop_mm",
                     "max_displacement_mm", "max_body_drop_mm", "body_max_tilt_deg"):
            if not getattr(self, name) >= 0.0:
                raise SceneInputError(f"config.{name}", "must be >= 0")

    def to_dict(self) -> dict:
        """The resolved configuration as plain JSON-able values."""
        return asdict(self)

    @staticmethod
    def from_dict(options: Mapping[str, Any], trusted: bool = False) -> CheckConfig:
        """A config from JSON-like options (e.g. an HTTP request's ``config``); every key must be
        a field. Raises :class:`SceneInputError` naming ``config.<key>`` for an unknown key, a
        wrong type, a value outside a choice or its bounds. Unless ``trusted``, the options that
        touch the file system (``cache_dir``, ``use_cache``) are refused."""
        if not trusted:
            for key in ("cache_dir", "use_cache"):
                if isinstance(options, Mapping) and key in options:
                    raise SceneInputError(f"config.{key}", "not settable from this input")
        return _from_dict(CheckConfig, options, "config")


def _from_dict(cls: type, options: Mapping[str, Any], where: str):
    if not isinstance(options, Mapping):
        raise SceneInputError(where, f"expected an object, got {type(options).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    values = {}
    for key, value in options.items():
        if key not in fields:
            raise SceneInputError(f"{where}.{key}", f"unknown option (known: {sorted(fields)})")
        values[key] = _coerce(hints[key], value, f"{where}.{key}")
    return cls(**values)


def _coerce(hint: Any, value: Any, where: str) -> Any:
    """Check one option against its type hint (bool, int, float, str, Literal, None, nested)."""
    if dataclasses.is_dataclass(hint):
        return _from_dict(hint, value, where)
    args = typing.get_args(hint)
    if typing.get_origin(hint) is Literal:
        if value not in args:
            raise SceneInputError(where, f"must be one of {list(args)}, got {value!r}")
        return value
    if type(None) in args:  # Optional
        if value is None:
            return None
        hint = next(a for a in args if a is not type(None))
    ok = {bool: isinstance(value, bool), str: isinstance(value, str),
          int: isinstance(value, int) and not isinstance(value, bool),
          float: isinstance(value, int | float) and not isinstance(value, bool)}.get(hint, True)
    if not ok:
        raise SceneInputError(where, f"expected {getattr(hint, '__name__', hint)}, got {value!r}")
    return float(value) if hint is float else value
