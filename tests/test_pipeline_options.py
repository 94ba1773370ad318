"""Request options: the measured camera tilt reaches the detections once, and bad values name
their field (the CLI and the service share these checks)."""

import json

import pytest

from holoscene.cli import main
from holoscene.errors import InputError
from holoscene.pipeline import JobRequest, ReconstructOptions, resolve_detections, validate_request

DOC = {"image_size": [640, 480], "people": [{"format": "coco17",
                                            "keypoints": [[100.0 + i, 50.0 + 10 * i, 0.9] for i in range(17)]}]}
TILT = {"pitch": 0.26, "roll": -0.02}


def test_options_tilt_goes_into_the_detections():
    det = resolve_detections(JobRequest(detections=DOC, image=None, options={"camera_tilt": TILT}))
    assert (det.camera_tilt.pitch, det.camera_tilt.roll) == (0.26, -0.02)
    assert resolve_detections(JobRequest(detections=DOC, image=None, options={})).camera_tilt is None
    assert DOC.get("camera_tilt") is None  # the caller's document is not changed


def test_a_tilt_given_twice_or_wrong_names_the_option():
    twice = JobRequest(detections={**DOC, "camera_tilt": TILT}, image=None, options={"camera_tilt": TILT})
    with pytest.raises(InputError) as info:
        validate_request(twice)
    assert info.value.field == "options.camera_tilt"
    for bad, field in (({"pitch": 15, "roll": 0}, "options.camera_tilt.pitch"),
                       ({"pitch": 0.2}, "options.camera_tilt.roll"),
                       ([0.2, 0.0], "options.camera_tilt")):
        with pytest.raises(InputError) as info:
            ReconstructOptions.from_dict({"camera_tilt": bad})
        assert info.value.field == field


def test_cli_camera_tilt_flag_is_checked_before_any_fit(tmp_path, capsys):
    path = tmp_path / "d.json"
    path.write_text(json.dumps(DOC))
    code = main(["reconstruct", "--detections", str(path), "--camera-tilt", "15", "0", "--out", str(tmp_path / "o")])
    assert code == 2
    assert "options.camera_tilt.pitch" in capsys.readouterr().err and not (tmp_path / "o").exists()
    code = main(["reconstruct", "--detections", str(path), "--camera-tilt", "0.2", "--out", str(tmp_path / "o")])
    assert code == 2 and "PITCH ROLL [SIGMA]" in capsys.readouterr().err


def test_options_tilt_reaches_the_detections_of_a_photo_alone(monkeypatch):
    from holoscene import detect

    monkeypatch.setattr(detect, "load_image", lambda data: data)
    monkeypatch.setattr(detect, "detections_from_image", lambda image: dict(DOC))
    det = resolve_detections(JobRequest(detections=None, image=b"photo", options={"camera_tilt": TILT}))
    assert det.camera_tilt.pitch == 0.26 and det.camera_tilt.sigma == pytest.approx(0.017453, abs=1e-6)


def test_an_image_beside_detections_gives_the_camera_from_its_lines():
    """Rendered scene 00002 (true pitch 23.5 deg, roll -4.1): its true detections with the image
    get pitch and roll from the lines; without the option, or with a tilt in the detections,
    the lines are not read; a detections document with no camera gets the focal length too."""
    import math
    from pathlib import Path

    scene = Path(__file__).parent / "data" / "rendered" / "00002"
    doc = json.loads((scene / "detections_gt.json").read_text())
    truth = json.loads((scene / "gt.json").read_text())["camera"]
    image = (scene / "image.jpg").read_bytes()
    det = resolve_detections(JobRequest(detections=doc, image=image, options={}))
    assert det.camera_tilt.source == "lines" and det.intrinsics_source == "given"
    assert abs(math.degrees(det.camera_tilt.pitch - truth["pitch"])) < 1.0  # measured: 0.1
    assert abs(math.degrees(det.camera_tilt.roll - truth["roll"])) < 1.0  # measured: 0.3
    off = resolve_detections(JobRequest(detections=doc, image=image, options={"camera_from_lines": False}))
    assert off.camera_tilt is None
    tilted = resolve_detections(JobRequest(detections=doc, image=image, options={"camera_tilt": TILT}))
    assert (tilted.camera_tilt.pitch, tilted.camera_tilt.source) == (0.26, "tilt")
    no_camera = {k: v for k, v in doc.items() if k != "camera"}
    found = resolve_detections(JobRequest(detections=no_camera, image=image, options={}))
    assert found.camera_tilt.source == "lines"
    if found.intrinsics_source == "lines":  # the focal length seen in the lines
        assert found.intrinsics.fx == pytest.approx(truth["fx"], rel=0.15)
    with pytest.raises(InputError) as info:
        ReconstructOptions.from_dict({"camera_from_lines": "yes"})
    assert info.value.field == "options.camera_from_lines"


def test_a_photo_s_exif_focal_length_is_the_camera_the_detections_lack(tmp_path):
    """Rendered scene 00002 (true f 566.1 px on 640 x 480) saved with an EXIF 35 mm equivalent
    of 31 mm (f = 31 / 43.27 x 800 px = 573.19 px): its detections without a camera get that
    camera (source "exif") and the lines read the tilt with it; the detector's own document says
    the same."""
    import io
    import math
    from pathlib import Path

    import numpy as np
    from PIL import Image

    from holoscene.detect import detections_from_image

    scene = Path(__file__).parent / "data" / "rendered" / "00002"
    doc = json.loads((scene / "detections_gt.json").read_text())
    truth = json.loads((scene / "gt.json").read_text())["camera"]
    exif = Image.Exif()
    exif.get_ifd(0x8769)[0xA405] = 31
    buf = io.BytesIO()
    Image.open(scene / "image.jpg").save(buf, "JPEG", quality=95, exif=exif)
    image = buf.getvalue()
    no_camera = {k: v for k, v in doc.items() if k != "camera"}
    det = resolve_detections(JobRequest(detections=no_camera, image=image, options={}))
    assert det.intrinsics_source == "exif"
    assert det.intrinsics.fx == pytest.approx(31 / 43.2666 * 800.0, abs=0.01)
    assert det.camera_tilt.source == "lines"
    assert abs(math.degrees(det.camera_tilt.pitch - truth["pitch"])) < 1.0
    # a camera in the detections wins over the EXIF one
    assert resolve_detections(JobRequest(detections=doc, image=image, options={})).intrinsics_source == "given"
    found = detections_from_image(image)
    assert found["camera"]["source"] == "exif" and found["camera"]["fx"] == pytest.approx(31 / 43.2666 * 800.0, abs=0.01)
    path = tmp_path / "photo.jpg"
    path.write_bytes(image)
    assert detections_from_image(path)["camera"]["source"] == "exif"
    from_array = detections_from_image(np.asarray(Image.open(path).convert("RGB")))  # no EXIF in an array
    assert from_array.get("camera", {}).get("source") != "exif"
