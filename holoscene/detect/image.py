"""Decode an uploaded image into an upright (H, W, 3) uint8 RGB array, or fail clearly.

Handles what real photos come as: 8-bit grey, grey + alpha, palette (with or without a
transparent colour), RGB, RGBA, CMYK, 16-bit grey and 16-bit RGB PNG, and JPEGs whose EXIF
orientation tag asks for a rotation or a flip (the pixels are turned upright, as a viewer shows
them). Transparent pixels are composited over white. Multi-frame files give their first frame.

Every failure is an :class:`ImageInputError` (an :class:`~holoscene.errors.InputError` on the
field ``image``) whose ``reason`` says which: ``empty`` (0 bytes), ``unsupported`` (not one of
the accepted formats), ``unreadable`` (a truncated or corrupt file) and ``too_large`` (a picture
whose decoded size exceeds ``max_pixels``, checked from the header before decoding:
decompression bombs). The CLI and the service read images through this module alone, so they
accept the same files with the same limits.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from holoscene.errors import InputError

#: Largest decoded picture accepted by default (width x height).
MAX_PIXELS = 40_000_000
#: Largest side accepted (the detections format's limit, see holoscene.io.MAX_IMAGE_SIDE).
MAX_SIDE = 20_000
FORMATS = ("JPEG", "PNG", "WEBP", "BMP", "TIFF", "GIF")  # JPEG includes MPO (multi-picture phone JPEGs)
FIELD = "image"
REASONS = ("empty", "unsupported", "unreadable", "too_large")


class ImageInputError(InputError):
    """An unusable image (field ``image``); ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, message: str) -> None:
        if reason not in REASONS:
            raise ValueError(f"reason must be one of {REASONS}, got {reason!r}")
        super().__init__(FIELD, message)
        self.reason = reason


#: Leading bytes of the accepted formats, to tell a corrupt file from a file of another kind.
_MAGIC = ((b"\x89PNG\r\n\x1a\n", "PNG"), (b"\xff\xd8\xff", "JPEG"), (b"GIF8", "GIF"), (b"BM", "BMP"),
          (b"II*\x00", "TIFF"), (b"MM\x00*", "TIFF"))


def _claimed_format(data: bytes | str | Path) -> str | None:
    """The accepted format whose signature the data start with (WebP: RIFF....WEBP), else None."""
    if isinstance(data, (str, Path)):
        with open(data, "rb") as f:
            head = f.read(16)
    else:
        head = bytes(data[:16])
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "WEBP"
    return next((name for magic, name in _MAGIC if head.startswith(magic)), None)


def _open(data: bytes | str | Path) -> Image.Image:
    if isinstance(data, (bytes, bytearray, memoryview)):
        if len(data) == 0:
            raise ImageInputError("empty", "is empty (0 bytes)")
        source: io.BytesIO | Path = io.BytesIO(bytes(data))
    elif isinstance(data, (str, Path)):
        source = Path(data)
        if not source.is_file():
            raise InputError(FIELD, f"file not found: {source}")
        if source.stat().st_size == 0:
            raise ImageInputError("empty", f"is empty (0 bytes): {source}")
    else:
        raise InputError(FIELD, f"expected bytes or a file path, got {type(data).__name__}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            return Image.open(source, formats=list(FORMATS))
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
        raise ImageInputError("too_large", f"too many pixels to decode safely ({exc})") from None
    except UnidentifiedImageError:
        claimed = _claimed_format(data)
        if claimed is not None:
            raise ImageInputError("unreadable", f"starts like a {claimed} file but its header is corrupt") from None
        raise ImageInputError("unsupported", f"not a readable image; accepted formats: {', '.join(FORMATS)}") from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise ImageInputError("unreadable", f"corrupt image header: {exc}") from None


def _check_size(img: Image.Image, max_pixels: int) -> None:
    w, h = img.size
    if w < 1 or h < 1:
        raise ImageInputError("unreadable", f"has an empty size {w}x{h}")
    if w * h > max_pixels or max(w, h) > MAX_SIDE:
        raise ImageInputError(
            "too_large", f"{w}x{h} = {w * h} pixels exceeds the limit of {max_pixels} pixels "
                   f"(and {MAX_SIDE} px per side); downscale it first")


def _high_bit_to_uint8(arr: np.ndarray) -> np.ndarray:
    """Scale a 16-bit (0..65535) array to 0..255 with rounding."""
    return np.clip((arr.astype(np.float64) / 257.0).round(), 0, 255).astype(np.uint8)


def _to_rgb(img: Image.Image) -> np.ndarray:
    mode = img.mode
    if mode.startswith("I;16") or mode == "I":
        grey = _high_bit_to_uint8(np.asarray(img, dtype=np.int64).clip(0, 65535))
        return np.repeat(grey[..., None], 3, axis=2)
    if mode == "F":
        grey = np.asarray(img, dtype=np.float64)
        scale = 255.0 if np.nanmax(grey, initial=0.0) <= 1.0 else 1.0
        grey = np.nan_to_num(grey * scale).clip(0, 255).round().astype(np.uint8)
        return np.repeat(grey[..., None], 3, axis=2)
    if mode == "P" and "transparency" in img.info:
        img = img.convert("RGBA")
    if img.mode in ("RGBA", "LA", "PA", "RGBa", "La"):
        rgba = img.convert("RGBA")
        background = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
        return np.asarray(Image.alpha_composite(background, rgba).convert("RGB"))
    return np.asarray(img.convert("RGB"))


def load_image(data: bytes | str | Path, max_pixels: int = MAX_PIXELS) -> np.ndarray:
    """Decode an image (bytes or a file path) into an upright RGB array.

    Args:
        data: the encoded file (JPEG, PNG, WebP, BMP, TIFF or GIF) or its path.
        max_pixels: largest accepted width x height, checked before decoding.

    Returns:
        (H, W, 3) uint8 RGB, rotated/flipped as the EXIF orientation says.

    Raises:
        InputError: field "image": unreadable, truncated, wrong format or too large.
    """
    img = _open(data)
    try:
        _check_size(img, max_pixels)
        try:
            img.load()
            upright = ImageOps.exif_transpose(img)
            arr = _to_rgb(upright)
        except (OSError, SyntaxError, ValueError, EOFError, IndexError) as exc:
            raise ImageInputError("unreadable", f"truncated or corrupt image data: {exc}") from None
    finally:
        img.close()
    return np.ascontiguousarray(arr, dtype=np.uint8)


def probe_image(data: bytes | str | Path, max_pixels: int = MAX_PIXELS) -> tuple[str, int, int]:
    """(format, width, height) of the image as :func:`load_image` returns it, from the header only.

    ``format`` is Pillow's name (one of :data:`FORMATS`; a multi-picture JPEG says ``MPO``).
    EXIF orientations 5-8 (a quarter turn) swap the stored width and height.

    Raises:
        ImageInputError: empty, not an accepted format, a corrupt header or too large.
    """
    img = _open(data)
    try:
        _check_size(img, max_pixels)
        try:
            orientation = img.getexif().get(0x0112, 1)
        except (OSError, SyntaxError, ValueError, EOFError) as exc:
            raise ImageInputError("unreadable", f"corrupt image metadata: {exc}") from None
        w, h = img.size
        kind = str(img.format)
    finally:
        img.close()
    return (kind, h, w) if orientation in (5, 6, 7, 8) else (kind, w, h)


#: EXIF tags: the Exif sub-IFD, and in it the focal length in 35 mm film terms (mm)
_EXIF_IFD, _FOCAL_35MM = 0x8769, 0xA405
#: the diagonal of a 36 x 24 mm frame (mm): what a 35 mm-equivalent focal length is measured on
FULL_FRAME_DIAGONAL_MM = 43.2666


def exif_focal_px(data: bytes | str | Path, width: int, height: int) -> float | None:
    """The focal length in pixels of the upright (width x height) picture from its EXIF
    ``FocalLengthIn35mmFilm`` (what phones and most cameras write): f_px = f_35 / 43.27 mm x the
    picture's diagonal in pixels (the 35 mm equivalent is defined on the frame's diagonal, so
    the picture's aspect and an EXIF rotation do not change it). None when the tag is missing,
    zero or unreadable; a digital crop the camera did not record is not seen.

    Args:
        data: the encoded file or its path. width, height: the upright picture's size (px).
    """
    try:
        img = _open(data)
    except InputError:
        return None
    try:
        value = img.getexif().get_ifd(_EXIF_IFD).get(_FOCAL_35MM)
    except (OSError, SyntaxError, ValueError, EOFError, KeyError, TypeError):
        return None
    finally:
        img.close()
    try:
        focal_35 = float(value)
    except (TypeError, ValueError):
        return None
    if not 1.0 <= focal_35 <= 2000.0:  # 0 means "unknown"; beyond, not a lens
        return None
    return focal_35 / FULL_FRAME_DIAGONAL_MM * float(np.hypot(width, height))


def image_size(data: bytes | str | Path, max_pixels: int = MAX_PIXELS) -> tuple[int, int]:
    """(width, height) of the image as :func:`load_image` returns it, read from the header only.

    Raises:
        ImageInputError: see :func:`probe_image`.
    """
    return probe_image(data, max_pixels)[1:]


def as_rgb_array(image: np.ndarray | bytes | str | Path) -> np.ndarray:
    """An (H, W, 3) uint8 RGB array from an array of that shape or an encoded image/path.

    Raises:
        InputError: field "image" for a wrong dtype/shape or an unreadable file.
    """
    if not isinstance(image, np.ndarray):
        return load_image(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise InputError(FIELD, f"expected an (H, W, 3) uint8 RGB array, got {image.dtype} {image.shape}")
    if image.shape[0] < 1 or image.shape[1] < 1 or image.shape[0] * image.shape[1] > MAX_PIXELS:
        raise InputError(FIELD, f"array of {image.shape[1]}x{image.shape[0]} pixels is empty or too large")
    return np.ascontiguousarray(image)
