"""The initialiser's overlap of candidate boxes against a mesh reference, and the joint yaw pick
against brute force."""

import itertools

import numpy as np
import pytest
import torch
import trimesh

from holoscene.scene import sdf
from holoscene.scene.overlap import (
    OverlapConfig,
    TemplateSolids,
    candidate_overlaps,
    pick_yaws,
    total_cost,
)
from holoscene.scene.templates import builtin_templates, stack_surface_samples

#: small grids, as the other scene tests (built into the tests' private cache); the product's are
#: finer (sdf.DEFAULT_RESOLUTION), so these bounds hold there with room to spare
RESOLUTION = 24


def _solids(templates):
    grids, half = sdf.stack_grids([sdf.load_or_build(t, RESOLUTION) for t in templates])
    return TemplateSolids(torch.tensor(stack_surface_samples(templates), dtype=torch.float32), grids, half)


def _placed(template, centre, size, yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return trimesh.Trimesh(template.vertices * size @ rot.T + centre, template.faces, process=False)


def _reference_depth(ta, box_a, tb, box_b, samples=1500):
    """Deepest surface sample of either mesh inside the other (trimesh's exact signed distance)."""
    ma, mb = _placed(ta, *box_a), _placed(tb, *box_b)
    deepest = 0.0
    for src, dst in ((ma, mb), (mb, ma)):
        pts = trimesh.sample.sample_surface(src, samples, seed=0)[0]
        deepest = max(deepest, float(np.max(trimesh.proximity.signed_distance(dst, pts), initial=0.0)))
    return deepest


@pytest.mark.parametrize("shift", [0.25, 0.45, 0.5, 0.9])
def test_overlap_of_two_cabinets_matches_the_mesh_reference(shift):
    (cab, _), bed = builtin_templates("cabinet"), builtin_templates("bed")[0]
    size_a, size_b = np.array([0.8, 1.0, 0.5]), np.array([1.6, 0.6, 2.0])
    centre_a = np.array([0.0, 0.5, -3.0])
    centre_b = np.array([shift + 0.8, 0.3, -3.2])  # the bed's -x side reaches into the cabinet
    yaw_a, yaw_b = 0.3, -0.2
    got = candidate_overlaps(_solids([cab, bed]), torch.tensor(np.stack([centre_a, centre_b]))[:, None],
                             torch.tensor(np.stack([size_a, size_b]))[:, None], torch.tensor([[yaw_a], [yaw_b]]),
                             samples=2400)
    ref = _reference_depth(cab, (centre_a, size_a, yaw_a), bed, (centre_b, size_b, yaw_b))
    assert got.shape == (2, 1, 2, 1)
    assert float(got[0, 0, 1, 0]) == pytest.approx(float(got[1, 0, 0, 0]))
    assert float(got[0, 0, 0, 0]) == 0.0
    assert (ref > 0.02) == (shift < 0.6)
    depth = float(got[0, 0, 1, 0])
    if ref < 0.1:  # shallow: the scaled grid's distance within 1.5 cm of the exact one
        assert depth == pytest.approx(ref, abs=0.015)
    else:  # deep: a unit grid scaled unevenly measures depth toward the face nearest in unit
        # coordinates, not in metres: deeper than exact, by 28 % here (0.24 against 0.19 m)
        assert ref < depth < 1.4 * ref


def test_chair_tucked_under_a_table_does_not_overlap_though_its_box_does():
    chair, table = builtin_templates("chair")[0], builtin_templates("table")[0]
    table_box = (np.array([0.0, 0.375, -3.0]), np.array([1.4, 0.75, 0.9]), 0.0)
    # the chair's seat under the table top, its back outside; boxes overlap by 25 cm in depth
    chair_box = (np.array([0.0, 0.45, -3.0 + 0.45 + 0.20]), np.array([0.45, 0.9, 0.5]), 0.0)
    centres = torch.tensor(np.stack([table_box[0], chair_box[0]]))[:, None]
    sizes = torch.tensor(np.stack([table_box[1], chair_box[1]]))[:, None]
    got = float(candidate_overlaps(_solids([table, chair]), centres, sizes, torch.zeros(2, 1))[0, 0, 1, 0])
    ref = _reference_depth(table, table_box, chair, chair_box)
    assert got == pytest.approx(ref, abs=0.02)
    assert got < OverlapConfig().tolerance_m + 0.01


def test_pick_yaws_separates_what_each_best_alone_overlaps():
    cost = np.array([[0.0, 0.4, 2.0], [0.0, 0.3, 2.0]])
    overlap = np.zeros((2, 3, 2, 3))
    overlap[0, 0, 1, 0] = overlap[1, 0, 0, 0] = 0.5  # both best candidates: half a metre deep
    overlap[0, 0, 1, 1] = overlap[1, 1, 0, 0] = 0.3
    overlap[0, 1, 1, 0] = overlap[1, 0, 0, 1] = 0.0  # object 0's second with object 1's first: clear
    pick = pick_yaws(cost, overlap)
    assert pick.tolist() == [1, 0]
    assert total_cost(cost, overlap, pick) == pytest.approx(0.4)


@pytest.mark.parametrize("o, k, search", [(3, 4, "exhaustive"), (7, 3, "descent")])
def test_pick_yaws_against_brute_force(o, k, search):
    rng = np.random.default_rng(3)
    exact = 0
    for _ in range(20):
        cost = rng.uniform(0, 3, (o, k))
        overlap = np.where(rng.random((o, k, o, k)) < 0.4, rng.uniform(0, 0.4, (o, k, o, k)), 0.0)
        overlap = np.maximum(overlap, overlap.transpose(2, 3, 0, 1))
        for i in range(o):
            overlap[i, :, i, :] = 0.0
        pick = pick_yaws(cost, overlap)
        alone = total_cost(cost, overlap, cost.argmin(axis=1))
        best = min(total_cost(cost, overlap, np.array(c)) for c in itertools.product(range(k), repeat=o))
        got = total_cost(cost, overlap, pick)
        assert best - 1e-9 <= got <= alone + 1e-9
        exact += got <= best + 1e-9
    if search == "exhaustive":  # few enough combinations: every one is tried
        assert exact == 20
    else:  # 3^7 > max_combinations: coordinate descent, never worse than each alone
        assert exact >= 5


def test_pick_yaws_rejects_a_misshapen_overlap():
    with pytest.raises(ValueError, match="overlap must be"):
        pick_yaws(np.zeros((2, 3)), np.zeros((2, 3, 2, 2)))


def _overlap_loss_reference(ta, box_a, tb, box_b, samples_a, samples_b, tol):
    """Stage I's overlap term by exact mesh distances, one point at a time."""
    total = 0.0
    for samples, box, other, other_box in ((samples_a, box_a, tb, box_b), (samples_b, box_b, ta, box_a)):
        centre, size, yaw = box
        c, s = np.cos(yaw), np.sin(yaw)
        rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        pts = samples * size @ rot.T + centre
        depth = trimesh.proximity.signed_distance(_placed(other, *other_box), pts)  # > 0 inside
        total += float(sum(max(d - tol, 0.0) ** 2 for d in depth))
    return total


def test_object_overlap_loss_matches_exact_distances_and_pushes_apart():
    from holoscene.losses.scene import object_overlap

    (cab,) = builtin_templates("cabinet")[:1]
    bed = builtin_templates("bed")[0]
    solids = _solids([cab, bed])
    surface = solids.surface[:, ::6]
    boxes = [(np.array([0.0, 0.5, -3.0]), np.array([0.8, 1.0, 0.5]), 0.3),
             (np.array([1.25, 0.3, -3.2]), np.array([1.6, 0.6, 2.0]), -0.2)]  # 7 cm deep
    centre = torch.tensor(np.stack([b[0] for b in boxes]), dtype=torch.float32, requires_grad=True)
    size = torch.tensor(np.stack([b[1] for b in boxes]), dtype=torch.float32)
    yaw = torch.tensor([b[2] for b in boxes], dtype=torch.float32)
    got = object_overlap(surface, solids.grids, solids.half_extent, centre, size, yaw, 0.01)
    ref = _overlap_loss_reference(cab, boxes[0], bed, boxes[1], surface[0].numpy(), surface[1].numpy(), 0.01)
    assert ref > 1e-3
    assert float(got) == pytest.approx(ref, rel=0.35)  # the grid's distance against the exact one
    got.backward()
    assert float(centre.grad[0, 0]) > 0 > float(centre.grad[1, 0])  # descent moves the cabinet -x, the bed +x
    far = centre.detach().clone()
    far[1, 0] += 2.0
    assert float(object_overlap(surface, solids.grids, solids.half_extent, far, size, yaw, 0.01)) == 0.0
