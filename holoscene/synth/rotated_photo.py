"""A photo seen by the same camera turned about its centre: exact ground truth for a camera's tilt.

A pure rotation of a pinhole camera maps its image by the homography ``K R K^-1``: every pixel
of the rotated view is a pixel of the original, so a real photo warped by it is a real photo
whose change of pitch and roll is known exactly (up to resampling). Frames and conventions of
:mod:`holoscene.camera`; ``rot`` takes camera-frame vectors of the original view to the
rotated view's frame (``x_new = rot @ x_old``).
"""

from __future__ import annotations

import numpy as np
from PIL import Image
from scipy import ndimage

from holoscene.camera import Intrinsics, pitch_roll_from_up, world_from_cam
from holoscene.detect.lines import Segments
from holoscene.errors import InputError


def tilt_rotation(d_pitch: float, d_roll: float) -> np.ndarray:
    """(3, 3) camera rotation that adds ``d_pitch`` and ``d_roll`` (radians) to a level camera:
    ``world_from_cam(d_pitch, d_roll).T @ world_from_cam(0, 0)``."""
    return world_from_cam(float(d_pitch), float(d_roll)).numpy().T @ world_from_cam(0.0, 0.0).numpy()


def rotated_tilt(pitch: float, roll: float, rot: np.ndarray) -> tuple[float, float]:
    """Pitch and roll (radians) of a camera at (pitch, roll) after the rotation ``rot`` (3, 3)."""
    up_old = world_from_cam(float(pitch), float(roll)).numpy().T @ np.array([0.0, 1.0, 0.0])
    return pitch_roll_from_up(np.asarray(rot, dtype=np.float64) @ up_old)


def rotate_photo(rgb: np.ndarray, intr: Intrinsics, rot: np.ndarray, border_px: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The view of the same camera turned by ``rot``.

    Args:
        rgb: (H, W, 3) uint8 image. intr: its intrinsics (the warp uses them; the estimator
            under test must use the same). rot: (3, 3) rotation, ``x_new = rot @ x_old``.
        border_px: the valid mask is shrunk by this much (resampling blurs the edge).

    Returns:
        (H, W, 3) uint8 rotated view (grey outside the original) and its (H, W) bool mask of
        pixels that come from inside the original.
    """
    rot = np.asarray(rot, dtype=np.float64)
    if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-9):
        raise InputError("rot", f"expected a (3, 3) rotation matrix, got shape {rot.shape}")
    k = intr.matrix()
    # PIL maps each output pixel (continuous coordinates) to an input pixel: the inverse homography
    back = k @ rot.T @ np.linalg.inv(k)
    back = back / back[2, 2]
    coeffs = tuple(back.ravel()[:8])
    image = Image.fromarray(rgb)
    grey = tuple(int(v) for v in rgb.reshape(-1, 3).mean(0))
    warped = image.transform(image.size, Image.PERSPECTIVE, coeffs, Image.BILINEAR, fillcolor=grey)
    ones = Image.new("L", image.size, 255).transform(image.size, Image.PERSPECTIVE, coeffs, Image.NEAREST, fillcolor=0)
    valid = ndimage.binary_erosion(np.asarray(ones) > 0, iterations=border_px) if border_px else np.asarray(ones) > 0
    return np.asarray(warped), valid


def segments_inside(segments: Segments, valid: np.ndarray) -> Segments:
    """The segments whose both ends and midpoint fall on valid pixels (``valid``: (H, W) bool):
    the border of the warped original is a straight edge of no scene."""
    h, w = valid.shape
    e = segments.endpoints
    ok = np.ones(len(e), dtype=bool)
    for t in (0.0, 0.5, 1.0):
        u = (1 - t) * e[:, 0] + t * e[:, 2]
        v = (1 - t) * e[:, 1] + t * e[:, 3]
        i = np.clip(v.astype(np.int64), 0, h - 1)
        j = np.clip(u.astype(np.int64), 0, w - 1)
        ok &= valid[i, j] & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    return Segments(e[ok], segments.strength[ok])
