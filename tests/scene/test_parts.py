"""The templates' convex parts: exact depths inside thin parts, where the grids cannot see."""

import numpy as np
import torch
import trimesh

from holoscene.losses.scene import parts_overlap
from holoscene.scene.parts import distance_to_parts, stack_parts
from holoscene.scene.templates import all_builtin_templates, builtin_templates
from holoscene.synth.scene import placed_mesh


def _t(a):
    return torch.tensor(np.asarray(a, dtype=np.float64), dtype=torch.float32)


def test_every_builtin_template_is_the_union_of_its_parts():
    """Each part's half-spaces hold only mesh volume: the union's sign matches the mesh's at
    random points in the unit cube (the slow reference: trimesh's winding test)."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.5, 0.5, (4000, 3))
    for t in all_builtin_templates():
        d = distance_to_parts(_t(pts), stack_parts([t]), _t([[0, 0, 0]]), _t([[1, 1, 1]]), _t([0.0]))[0].numpy()
        inside = t.to_trimesh().contains(pts)
        margin = np.abs(d) > 1e-4  # points on a face: either answer
        assert np.array_equal((d < 0)[margin], inside[margin]), t.name


def test_depths_inside_thin_parts_match_trimesh():
    """A desk's 4 cm side panels and a bookshelf's 2.5 cm shelves, placed with a non-uniform
    scale and a yaw: inside the parts the depth is trimesh's exact distance to the surface,
    except near the junctions of two parts, where it is a lower bound; outside it never
    exceeds the true distance."""
    templates = [builtin_templates("desk")[0], builtin_templates("bookshelf")[0]]
    centre = np.array([[0.1, 0.38, -3.0], [1.0, 0.91, -3.2]])
    size = np.array([[1.37, 0.75, 0.72], [0.92, 1.82, 0.35]])
    yaw = np.array([0.3, -0.8])
    parts = stack_parts(templates)
    rng = np.random.default_rng(1)
    for k, t in enumerate(templates):
        mesh = placed_mesh(t.name, centre[k], size[k], yaw[k])
        pts = mesh.bounds[0] + (mesh.bounds[1] - mesh.bounds[0]) * rng.random((20000, 3))
        d = distance_to_parts(_t(pts), parts[k:k + 1], _t(centre[k:k + 1]), _t(size[k:k + 1]), _t(yaw[k:k + 1]))
        d = d[0].numpy()
        exact = -trimesh.proximity.signed_distance(mesh, pts)  # negative inside, as ours
        inside = exact < 0
        assert inside.sum() > 500
        assert np.array_equal(d < 0, inside)
        err = d[inside] - exact[inside]
        assert np.median(np.abs(err)) < 1e-4
        assert np.quantile(np.abs(err), 0.9) < 2e-3
        assert np.all(err > -1e-4)  # never deeper than the truth
        assert np.all(d[~inside] <= exact[~inside] + 1e-4)


def test_parts_overlap_sees_a_shelf_in_a_desk_and_its_gradient_separates_them():
    """A bookshelf pushed 1 cm into a desk's 4 cm side panel: the deepest point is as deep as the
    slow reference (trimesh's distance of the same points to the other placed mesh) finds, and
    the gradient pulls the two apart along x; 1 cm apart, nothing overlaps."""
    desk, shelf = builtin_templates("desk")[0], builtin_templates("bookshelf")[0]
    size = _t([[1.4, 0.76, 0.7], [0.9, 1.8, 0.35]])
    # the shelf's right side at x = -0.69: 1 cm inside the desk's left face at x = -0.70 (less
    # than half the panel: the way out is back, not through)
    centre = torch.tensor([[0.0, 0.38, 0.0], [-0.69 - 0.45, 0.9, 0.0]], requires_grad=True)
    yaw = _t([0.0, 0.0])
    points = torch.tensor(np.stack([np.concatenate([t.surface_samples, np.resize(t.vertices, (64, 3))])
                                    for t in (desk, shelf)]), dtype=torch.float32)
    loss, deepest = parts_overlap(points, stack_parts([desk, shelf]), centre, size, yaw)
    placed = [placed_mesh(t.name, c, z, 0.0) for t, c, z in zip((desk, shelf), centre.detach().numpy(),
                                                                size.numpy())]
    world = [p.detach().numpy() * z.numpy() + c.detach().numpy() for p, z, c in zip(points, size, centre)]
    exact = max(trimesh.proximity.signed_distance(placed[1], world[0]).max(),
                trimesh.proximity.signed_distance(placed[0], world[1]).max())
    assert 0.008 < exact < 0.02
    assert abs(float(deepest) - exact) < 1e-3
    loss.backward()
    assert float(centre.grad[1, 0]) > 0 and float(centre.grad[0, 0]) < 0  # loss grows as they close in
    apart = torch.tensor([[0.0, 0.38, 0.0], [-0.70 - 0.46, 0.9, 0.0]])
    loss, deepest = parts_overlap(points, stack_parts([desk, shelf]), apart, size, yaw)
    assert float(loss) == 0.0 and float(deepest) <= 0.0
