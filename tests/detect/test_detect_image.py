"""load_image: every kind of real-photo encoding decodes upright to RGB; bad files fail clearly."""

from __future__ import annotations

import io

import numpy as np
import pytest
from detect_helpers import encode, png16_rgb, png_bytes
from PIL import Image

from holoscene.detect import image_size, load_image
from holoscene.detect.image import MAX_PIXELS, as_rgb_array
from holoscene.errors import InputError


def test_rgb_png_round_trip_is_exact(astronaut, tmp_path):
    data = encode(astronaut, "PNG")
    assert np.array_equal(load_image(data), astronaut)
    path = tmp_path / "a.png"
    path.write_bytes(data)
    assert np.array_equal(load_image(path), astronaut)
    assert np.array_equal(load_image(str(path)), astronaut)


def test_grayscale_gives_three_equal_channels(astronaut):
    grey = np.asarray(Image.fromarray(astronaut).convert("L"))
    out = load_image(encode(grey, "PNG"))
    assert out.shape == (512, 512, 3) and out.dtype == np.uint8
    for c in range(3):
        assert np.array_equal(out[..., c], grey)


def test_rgba_composites_over_white(astronaut):
    alpha = np.full(astronaut.shape[:2], 255, np.uint8)
    alpha[:, :100] = 0
    alpha[:, 100:200] = 128
    out = load_image(encode(np.dstack([astronaut, alpha]), "PNG"))
    assert np.array_equal(out[:, 200:], astronaut[:, 200:])
    assert np.all(out[:, :100] == 255)
    expected = (astronaut[:, 100:200].astype(float) * 128 + 255 * 127) / 255
    assert np.abs(out[:, 100:200] - expected).max() <= 1.0


def test_palette_and_palette_with_transparency(astronaut):
    pal = Image.fromarray(astronaut).quantize(64)
    reference = np.asarray(pal.convert("RGB"))
    assert np.array_equal(load_image(encode(pal, "PNG")), reference)
    assert np.array_equal(load_image(encode(pal, "GIF")), reference)
    pal.info["transparency"] = int(np.asarray(pal)[0, 0])
    out = load_image(encode(pal, "PNG", transparency=pal.info["transparency"]))
    assert np.all(out[0, 0] == 255)  # the transparent colour became white


def test_16bit_grey_png_scales_to_8bit(astronaut):
    grey8 = np.asarray(Image.fromarray(astronaut).convert("L")).astype(np.uint16)
    grey16 = (grey8 * 257 + (grey8 < 255) * 100).astype(np.uint16)  # low-byte noise must not change the 8-bit value
    out = load_image(encode(Image.fromarray(grey16), "PNG"))
    assert np.array_equal(out[..., 0], grey8.astype(np.uint8))


def test_16bit_rgb_png_keeps_colour(astronaut):
    rgb16 = astronaut.astype(np.uint16) * 257
    out = load_image(png16_rgb(rgb16))
    assert out.shape == astronaut.shape
    assert np.abs(out.astype(int) - astronaut).max() <= 1


# EXIF orientation -> the transform that turns the stored pixels upright.
_ORIENT = {
    2: lambda a: a[:, ::-1], 3: lambda a: a[::-1, ::-1], 6: lambda a: np.rot90(a, -1),
    8: lambda a: np.rot90(a, 1),
}
_STORE = {2: lambda a: a[:, ::-1], 3: lambda a: a[::-1, ::-1], 6: lambda a: np.rot90(a, 1),
          8: lambda a: np.rot90(a, -1)}


@pytest.mark.parametrize("orientation", [2, 3, 6, 8])
def test_exif_rotated_jpeg_comes_out_upright(astronaut, orientation):
    stored = np.ascontiguousarray(_STORE[orientation](astronaut))
    assert np.array_equal(_ORIENT[orientation](stored), astronaut)  # the table is consistent
    exif = Image.Exif()
    exif[0x0112] = orientation
    out = load_image(encode(stored, "JPEG", quality=95, exif=exif))
    assert out.shape == astronaut.shape
    assert np.abs(out.astype(float) - astronaut).mean() < 3.0  # JPEG noise only
    plain = load_image(encode(stored, "JPEG", quality=95))
    assert plain.shape == stored.shape  # without the tag nothing is turned


def test_image_size_reads_the_header_and_the_orientation(astronaut):
    wide = np.ascontiguousarray(astronaut[:300])  # 512 wide, 300 high
    exif = Image.Exif()
    for orientation, expected in ((1, (512, 300)), (3, (512, 300)), (6, (300, 512)), (8, (300, 512))):
        exif[0x0112] = orientation
        data = encode(wide, "JPEG", exif=exif)
        assert image_size(data) == expected
        assert load_image(data).shape[1::-1] == expected
    assert image_size(encode(wide, "PNG")) == (512, 300)
    with pytest.raises(InputError, match="pixels"):
        image_size(png_bytes(30000, 30000, 8, 0, None))
    with pytest.raises(InputError, match="not a readable image"):
        image_size(b"nope")


def test_multi_picture_jpeg_and_multi_page_tiff_give_the_first_picture(astronaut):
    def pages():  # fresh Pillow images for every save (saving MPO leaves state on them)
        return Image.fromarray(astronaut), [Image.fromarray(astronaut[::-1].copy())]

    first, rest = pages()
    mpo = encode(first, "MPO", save_all=True, append_images=rest)
    assert Image.open(io.BytesIO(mpo)).format == "MPO"
    assert np.abs(load_image(mpo).astype(float) - astronaut).mean() < 4  # JPEG quality 75
    first, rest = pages()
    tiff = encode(first, "TIFF", save_all=True, append_images=rest)
    assert np.array_equal(load_image(tiff), astronaut)


def test_cmyk_jpeg_and_webp(astronaut):
    cmyk = Image.fromarray(astronaut).convert("CMYK")
    assert np.abs(load_image(encode(cmyk, "JPEG", quality=95)).astype(float) - astronaut).mean() < 4
    assert np.abs(load_image(encode(astronaut, "WEBP", quality=95)).astype(float) - astronaut).mean() < 4


@pytest.mark.parametrize("data, match, reason", [
    (b"", "empty", "empty"),
    (b"not an image at all", "not a readable image", "unsupported"),
    (b'{"image_size": [1, 1]}', "not a readable image", "unsupported"),
    (b"%PDF-1.4\n", "not a readable image", "unsupported"),
    (b"\x89PNG\r\n\x1a\n" + b"\0" * 50, "corrupt", "unreadable"),
])
def test_wrong_format_is_an_input_error(data, match, reason):
    with pytest.raises(InputError, match=match) as info:
        load_image(data)
    assert info.value.field == "image" and info.value.reason == reason


@pytest.mark.parametrize("fmt", ["PNG", "JPEG"])
def test_truncated_file_is_an_input_error(astronaut, fmt):
    data = encode(astronaut, fmt)
    with pytest.raises(InputError, match="truncated|corrupt") as info:
        load_image(data[: len(data) // 2])
    assert info.value.field == "image"


def test_missing_file_and_wrong_type():
    with pytest.raises(InputError, match="file not found"):
        load_image("/nonexistent/photo.jpg")
    with pytest.raises(InputError, match="expected bytes or a file path"):
        load_image(12345)  # type: ignore[arg-type]


@pytest.mark.parametrize("width, height", [(8000, 6000), (30000, 30000), (25000, 10)])
def test_decompression_bomb_is_refused_before_decoding(width, height):
    data = png_bytes(width, height, 8, 0, None)  # a header promising a huge picture
    assert len(data) < 200
    with pytest.raises(InputError, match="pixels") as info:
        load_image(data)
    assert info.value.field == "image"


def test_pixel_limit_is_a_parameter(astronaut):
    data = encode(astronaut, "PNG")
    with pytest.raises(InputError, match="exceeds the limit of 100000 pixels"):
        load_image(data, max_pixels=100_000)
    assert load_image(data, max_pixels=512 * 512).shape == (512, 512, 3)
    assert MAX_PIXELS >= 4000 * 3000  # a 12-megapixel phone photo is accepted


def test_as_rgb_array_validates_arrays(astronaut):
    assert as_rgb_array(astronaut) is not None
    with pytest.raises(InputError, match="uint8"):
        as_rgb_array(astronaut.astype(np.float32))
    with pytest.raises(InputError, match=r"\(H, W, 3\)"):
        as_rgb_array(astronaut[..., 0])


def test_exif_35mm_focal_length_gives_the_focal_length_in_pixels(astronaut):
    """f_px = f_35 / 43.27 mm x the picture's diagonal: a quarter-turned picture has the same."""
    from holoscene.detect.image import exif_focal_px

    exif = Image.Exif()
    exif.get_ifd(0x8769)[0xA405] = 26
    exif[0x0112] = 6
    data = encode(astronaut[:300], "JPEG", quality=90, exif=exif)
    assert image_size(data) == (300, 512)
    assert exif_focal_px(data, 300, 512) == pytest.approx(26 / 43.2666 * np.hypot(300, 512), rel=1e-9)
    zero = Image.Exif()
    zero.get_ifd(0x8769)[0xA405] = 0  # "unknown"
    assert exif_focal_px(encode(astronaut, "JPEG", exif=zero), 512, 512) is None
    assert exif_focal_px(encode(astronaut, "JPEG"), 512, 512) is None
    assert exif_focal_px(encode(astronaut, "PNG"), 512, 512) is None
    assert exif_focal_px(b"not an image", 512, 512) is None
