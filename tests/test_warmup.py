"""``holoscene warmup``'s cache building in parallel processes gives the grids a serial build
gives, builds only what is missing, and names the tasks it ran."""

from __future__ import annotations

import numpy as np

from holoscene.scene.sdf import build_grid, grid_path
from holoscene.scene.templates import all_builtin_templates
from holoscene.warmup import ANNY, missing_grids, warm_caches

RESOLUTION = 8  # a coarse lattice: the same code path in a fraction of the time


def test_parallel_warmup_builds_every_grid_once(tmp_path, monkeypatch):
    monkeypatch.setenv("HOLOSCENE_CACHE_DIR", str(tmp_path))  # spawned workers inherit it
    templates = all_builtin_templates()
    assert missing_grids(RESOLUTION) == ([t.name for t in templates], len(templates))

    done = []
    first = warm_caches(processes=2, resolution=RESOLUTION, on_done=done.append)
    assert (first.grids, first.grids_built, first.processes) == (len(templates), len(templates), 2)
    assert sorted(d.name for d in done) == sorted([ANNY, *(t.name for t in templates)])
    assert missing_grids(RESOLUTION) == ([], len(templates))
    for template in (templates[0], templates[-1]):  # a worker's grid is the serial build's
        cached = np.load(grid_path(template, RESOLUTION))
        np.testing.assert_allclose(cached, build_grid(template, RESOLUTION).values, atol=1e-6)
    assert not list((tmp_path / "sdf").glob("*.tmp*"))

    again = warm_caches(processes=2, resolution=RESOLUTION)
    assert (again.grids_built, again.processes) == (0, 0)  # all cached: nothing spawned
