"""Pinhole camera, projection and the camera/world frames.

Conventions (stated once, used everywhere in holoscene):

- Camera frame: OpenCV. x right, y down, z forward (the optical axis). Metres.
- World frame: glTF's. Right-handed, +y up, metres, origin at the camera centre. With
  pitch = roll = 0 the camera looks along world -z, with its x axis along world +x.
- ``pitch`` (radians): positive when the optical axis points below the horizon (camera tilted
  down). ``roll`` (radians): rotation of the camera about its optical axis; positive turns the
  camera's x axis toward world -y (clockwise as seen from behind the camera).
- ``world_from_cam(pitch, roll) = Rx(-pitch) @ Rz(-roll) @ diag(1, -1, -1)``, so that
  ``x_world = R @ x_cam``. The floor is the plane ``y_world = floor_y`` (negative: the camera is
  above the floor, at height ``-floor_y``).
- Pixels: (u, v) with u to the right and v down, origin at the top-left corner of the image;
  the centre of the top-left pixel is (0.5, 0.5) in the continuous convention used here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from holoscene.errors import InputError

#: Default focal length as a multiple of the image diagonal, for an image whose camera is not
#: known: 0.6, a phone's 26 mm-equivalent main camera (26 / 43.27 mm; a horizontal field of view
#: of 68 degrees at 4:3), the camera most photos come from. Until 2026-12-25 it was 1.0 (44
#: degrees at 4:3, a 43 mm "normal" lens), which put bodies and rooms of wider views 1.6-2.5
#: times too deep (docs/benchmarks.md, "Bodies: stratified"; the fixed synthetic scenes keep
#: their own camera, :data:`holoscene.synth.scene.BENCHMARK_FOCAL_PER_DIAGONAL`). SMPLify-X's
#: fixed 5000 px makes thin, far bodies.
DEFAULT_FOCAL_PER_DIAGONAL = 0.6


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels, with the image size.

    Attributes:
        fx, fy: focal lengths (px), > 0.
        cx, cy: principal point (px).
        width, height: image size (px), > 0.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise InputError(f"camera.{name}", f"must be a finite number, got {value!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise InputError("camera.fx", f"focal lengths must be > 0, got {self.fx}, {self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise InputError("image_size", f"must be positive, got {self.width}x{self.height}")

    @classmethod
    def centred(cls, width: int, height: int, focal_px: float) -> Intrinsics:
        """Square pixels of focal length ``focal_px``, principal point at the image centre."""
        return cls(fx=focal_px, fy=focal_px, cx=width / 2.0, cy=height / 2.0, width=int(width), height=int(height))

    @classmethod
    def default_for_image(cls, width: int, height: int) -> Intrinsics:
        """Intrinsics for an image of unknown camera: f = :data:`DEFAULT_FOCAL_PER_DIAGONAL` x the
        diagonal, principal point centred."""
        return cls.centred(width, height, DEFAULT_FOCAL_PER_DIAGONAL * math.hypot(width, height))

    def matrix(self) -> np.ndarray:
        """The 3x3 calibration matrix K, float64."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "width": self.width, "height": self.height}


def project(points_cam: torch.Tensor, intr: Intrinsics, min_depth: float = 1e-3) -> torch.Tensor:
    """Project camera-frame points to pixels.

    Args:
        points_cam: (..., 3) points in the camera frame (metres).
        intr: the intrinsics.
        min_depth: depths below this are clamped (metres) so that points behind the camera do
            not produce infinities; the result for them is meaningless but finite.

    Returns:
        (..., 2) pixel coordinates (u, v).
    """
    z = points_cam[..., 2].clamp(min=min_depth)
    u = intr.fx * points_cam[..., 0] / z + intr.cx
    v = intr.fy * points_cam[..., 1] / z + intr.cy
    return torch.stack([u, v], dim=-1)


def backproject(pixels: np.ndarray, depth_m: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Inverse of :func:`project`: (..., 2) pixels and (...) depths -> (..., 3) camera points."""
    pixels = np.asarray(pixels, dtype=np.float64)
    depth_m = np.asarray(depth_m, dtype=np.float64)
    x = (pixels[..., 0] - intr.cx) / intr.fx * depth_m
    y = (pixels[..., 1] - intr.cy) / intr.fy * depth_m
    return np.stack([x, y, depth_m], axis=-1)


def _rx(a: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(a), torch.sin(a)
    o, z = torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([o, z, z, z, c, -s, z, s, c], dim=-1).reshape(*a.shape, 3, 3)


def _rz(a: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(a), torch.sin(a)
    o, z = torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([c, -s, z, s, c, z, z, z, o], dim=-1).reshape(*a.shape, 3, 3)


_FLIP = torch.tensor([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]], dtype=torch.float64)


def world_from_cam(pitch: torch.Tensor | float, roll: torch.Tensor | float) -> torch.Tensor:
    """Rotation taking camera-frame vectors to the world frame: ``x_world = R @ x_cam``.

    Args:
        pitch, roll: radians, scalars or tensors of any batch shape (...).

    Returns:
        (..., 3, 3) rotation matrices, dtype of the inputs (float64 for Python floats).
    """
    pitch_t = torch.as_tensor(pitch, dtype=torch.float64 if isinstance(pitch, float) else None)
    roll_t = torch.as_tensor(roll, dtype=pitch_t.dtype)
    flip = _FLIP.to(dtype=pitch_t.dtype, device=pitch_t.device)
    return _rx(-pitch_t) @ _rz(-roll_t) @ flip


def pitch_roll_from_up(up_cam: np.ndarray) -> tuple[float, float]:
    """Pitch and roll (radians) of a camera whose frame sees world up as ``up_cam`` (3,).

    Inverse of ``world_from_cam(pitch, roll).T @ [0, 1, 0]``. ``up_cam`` need not be unit length.
    """
    up = np.asarray(up_cam, dtype=np.float64)
    norm = np.linalg.norm(up)
    if not np.isfinite(norm) or norm < 1e-12:
        raise InputError("up", f"cannot take pitch and roll from vector {up.tolist()}")
    ux, uy, uz = up / norm
    # up_cam = (-sin(roll) cos(pitch)?) derived from R^T e_y, see tests/test_camera.py:
    # R^T e_y = (-cos(p) sin(r), -cos(p) cos(r), -sin(p))  =>
    pitch = math.asin(max(-1.0, min(1.0, -uz)))
    roll = math.atan2(-ux, -uy)
    return pitch, roll


def floor_in_camera(pitch: float, roll: float, floor_y: float) -> tuple[np.ndarray, float]:
    """The floor plane in the camera frame as (normal (3,), offset): ``normal . x + offset = 0``.

    ``normal`` is the unit world-up vector expressed in the camera frame; ``offset = -floor_y``
    is the camera height above the floor (metres, positive when the camera is above it).
    """
    rot = world_from_cam(float(pitch), float(roll)).numpy()
    normal = rot.T @ np.array([0.0, 1.0, 0.0])
    return normal, -float(floor_y)
