"""A joint camera + floor solve that diverges falls back to the camera it started from.

Rendered scene 00006 (tests/data/rendered): a bed fills the image's lower-left corner beside a
table and a person; with the person's feet as a floor prior the joint solve sent the camera's
pitch to -2e38 and every box to zero or infinite size, and the reconstruction crashed. Whether
this scene's solve diverges is a numerical accident (with numpy 2.4.6 and scipy 1.17.1 it no
longer does), so the divergence is also forced on it, as it was seen.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from holoscene.body.anny_model import get_anny_body
from holoscene.body.model import root_up
from holoscene.fit_body import BodyFitConfig, fit_people
from holoscene.io import load_detections
from holoscene.scene.categories import resolve_category
from holoscene.scene.init import SceneInitConfig, initialise_scene
from holoscene.scene.templates import stack_outlines, templates_for

SCENE = Path(__file__).resolve().parents[1] / "data" / "rendered" / "00006" / "detections_gt.json"


@pytest.mark.parametrize("forced", [True, False])
def test_diverging_floor_solve_keeps_a_finite_level_camera(caplog, monkeypatch, forced):
    import holoscene.scene.init as init_module

    real = init_module.solve_on_floor

    def diverging(*args, **kwargs):  # the joint solve's output as seen on this scene
        sol = real(*args, **kwargs)
        if not args[9]:  # optimise_camera
            return sol
        return replace(sol, pitch=-2e38, size=np.full_like(sol.size, np.inf))

    if forced:
        monkeypatch.setattr(init_module, "solve_on_floor", diverging)
    det = load_detections(SCENE)
    model = get_anny_body()
    fit = fit_people(det, model, BodyFitConfig()).people[0]
    cats = [resolve_category(o.category) for o in det.objects]
    templates = [templates_for(c.name)[0] for c in cats]
    boxes = np.array([o.bbox for o in det.objects], dtype=np.float64)
    sizes = np.array([c.size_prior for c in cats], dtype=np.float64)
    soles = fit.vertices[model.region_vertex_ids("soles").numpy()]
    with caplog.at_level("WARNING", logger="holoscene.scene.init"):
        init = initialise_scene(boxes, sizes, det.intrinsics, fit.vertices, fit.keypoints3d, soles,
                                SceneInitConfig(), stack_outlines(templates), root_up(model, fit.params))
    assert ("diverged" in caplog.text) or not forced
    assert np.all(np.isfinite(init.centre)) and np.all(init.size > 0.05) and np.all(init.size < 5.0)
    assert abs(init.pitch) < 0.6 and abs(init.roll) < 0.2
    assert -3.0 < init.floor_y < -0.3


def _two_boxes():
    from holoscene.camera import Intrinsics

    intr = Intrinsics.default_for_image(640, 480)
    boxes = np.array([[100.0, 250.0, 220.0, 400.0], [380.0, 220.0, 560.0, 380.0]])
    sizes = np.array([[0.56, 0.84, 0.58], [1.36, 0.70, 0.86]])
    return boxes, sizes, intr


def _nan_candidates(monkeypatch, from_round: int):
    """Make the camera-fixed yaw-candidate solves (many rows) non-finite from the given round on."""
    import holoscene.scene.init as init_module

    real, calls = init_module.solve_on_floor, {"candidates": 0}

    def broken(*args, **kwargs):
        sol = real(*args, **kwargs)
        if not args[9] and len(args[0]) > 2:  # camera fixed, every yaw of every object
            calls["candidates"] += 1
            if calls["candidates"] > from_round:
                return replace(sol, size=np.full_like(sol.size, np.nan))
        return sol

    monkeypatch.setattr(init_module, "solve_on_floor", broken)


def test_no_finite_yaw_candidate_in_the_first_round_is_a_fit_error(monkeypatch):
    from holoscene.errors import FitError

    _nan_candidates(monkeypatch, from_round=0)
    boxes, sizes, intr = _two_boxes()
    with pytest.raises(FitError, match="no yaw candidate of an object stands on the floor"):
        initialise_scene(boxes, sizes, intr, None, None, None, SceneInitConfig())


def test_no_finite_yaw_candidate_in_a_later_round_keeps_the_first_rounds_scene(monkeypatch, caplog):
    boxes, sizes, intr = _two_boxes()
    one_round = initialise_scene(boxes, sizes, intr, None, None, None, replace(SceneInitConfig(), floor_rounds=1))
    _nan_candidates(monkeypatch, from_round=1)
    with caplog.at_level("WARNING", logger="holoscene.scene.init"):
        init = initialise_scene(boxes, sizes, intr, None, None, None, SceneInitConfig())
    assert "no finite yaw candidate" in caplog.text
    assert init.pitch == one_round.pitch and init.floor_y == one_round.floor_y
    np.testing.assert_allclose(init.centre, one_round.centre)
