"""Anny backend of :class:`~holoscene.body.model.BodyModel` (Apache-2.0 code, CC0 assets).

Anny's model frame is z up, the body facing -y, +x the body's left side, metres, origin near the
pelvis. We use its ``local-ref`` pose parametrisation, whose per-bone rotation axes are the model
axes at rest: for every bone, component x is flexion/extension (rotation about the left-right
axis), y is rotation about the front-back axis and z about the vertical axis. Right-side bones are
the mirror images of left-side ones, so their y and z limits are negated.

Free bones: 3 spine bones, neck and head, clavicles, shoulders (upperarm01), elbows (lowerarm01),
wrists, hips (upperleg01), knees (lowerleg01) and ankles (foot): 21 bones. Fingers, toes, twist
bones and eyes stay at rest. Shape: the six phenotype values (gender, age, muscle, weight, height,
proportions) as ``sigmoid(shape)``, so ``shape = 0`` is Anny's mean phenotype 0.5.

Speed: ``forward`` skins only the vertices it is asked for (the keypoint regressor's support
by default), which is what makes the fit fast; ``vertex_ids="all"`` skins the whole mesh.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from functools import lru_cache

import torch

from holoscene.body.model import BodyModel, BodyOutput, BodyParams, axis_angle_to_matrix
from holoscene.errors import ModelUnavailableError

logger = logging.getLogger(__name__)

PHENOTYPES: tuple[str, ...] = ("gender", "age", "muscle", "weight", "height", "proportions")

# (bone, lower xyz, upper xyz) for the left side and the midline, radians, local-ref axes.
_D = math.radians
_LIMITS_LEFT: tuple[tuple[str, tuple[float, float, float], tuple[float, float, float]], ...] = (
    ("spine05", (_D(-25), _D(-20), _D(-25)), (_D(40), _D(20), _D(25))),
    ("spine03", (_D(-25), _D(-20), _D(-25)), (_D(40), _D(20), _D(25))),
    ("spine01", (_D(-25), _D(-20), _D(-25)), (_D(40), _D(20), _D(25))),
    ("neck01", (_D(-40), _D(-35), _D(-60)), (_D(50), _D(35), _D(60))),
    ("head", (_D(-30), _D(-25), _D(-30)), (_D(30), _D(25), _D(30))),
    ("clavicle.L", (_D(-15), _D(-20), _D(-20)), (_D(15), _D(20), _D(20))),
    ("upperarm01.L", (_D(-90), _D(-90), _D(-110)), (_D(90), _D(95), _D(60))),
    ("lowerarm01.L", (_D(-90), _D(-10), _D(-150)), (_D(90), _D(10), _D(3))),
    ("wrist.L", (_D(-60), _D(-40), _D(-60)), (_D(60), _D(40), _D(60))),
    ("upperleg01.L", (_D(-130), _D(-50), _D(-45)), (_D(30), _D(25), _D(45))),
    ("lowerleg01.L", (_D(-2), _D(-8), _D(-20)), (_D(150), _D(8), _D(20))),
    ("foot.L", (_D(-45), _D(-25), _D(-25)), (_D(35), _D(25), _D(25))),
)

#: Bones flexing the elbow and knee, with the sign of flexion (for the bending prior).
BENDING = {"lowerarm01.L": (2, -1.0), "lowerarm01.R": (2, 1.0),
           "lowerleg01.L": (0, 1.0), "lowerleg01.R": (0, 1.0)}


def _mirror(name: str) -> str:
    return name[:-2] + ".R" if name.endswith(".L") else name


def _limit_table() -> tuple[tuple[str, ...], torch.Tensor, torch.Tensor]:
    names, lo, hi = [], [], []
    for bone, lower, upper in _LIMITS_LEFT:
        names.append(bone)
        lo.append(lower)
        hi.append(upper)
        if bone.endswith(".L"):
            names.append(_mirror(bone))
            # mirror across x = 0: (x, y, z) -> (x, -y, -z); bounds swap for y and z
            lo.append((lower[0], -upper[1], -upper[2]))
            hi.append((upper[0], -lower[1], -lower[2]))
    return tuple(names), torch.tensor(lo), torch.tensor(hi)


def _mode_table(names: tuple[str, ...]) -> dict[str, torch.Tensor]:
    """Starting poses: a leg-and-trunk mode (standing, sitting 90/90, crouching) combined with an
    arm mode (down along the body, the left, the right or both arms reaching forward at shoulder
    height). Names: ``"sitting"`` (arms down) or ``"sitting+reach_left"`` and so on."""

    def pose(values: dict[str, tuple[float, float, float]]) -> torch.Tensor:
        out = torch.zeros(len(names), 3)
        for bone, xyz in values.items():
            out[names.index(bone)] = torch.tensor(xyz)
        return out

    def both(bone: str, xyz: tuple[float, float, float]) -> dict[str, tuple[float, float, float]]:
        return {bone: xyz, _mirror(bone): (xyz[0], -xyz[1], -xyz[2])}

    down = {**both("upperarm01.L", (0.0, _D(45), 0.0)), **both("lowerarm01.L", (0.0, 0.0, _D(-15)))}
    reach_l = {"upperarm01.L": (_D(-20), _D(-50), _D(-75)), "lowerarm01.L": (0.0, 0.0, _D(-15))}
    reach_r = {_mirror(b): (x, -y, -z) for b, (x, y, z) in reach_l.items()}
    arms = {"": down, "+reach_left": {**down, **reach_l}, "+reach_right": {**down, **reach_r},
            "+reach_both": {**down, **reach_l, **reach_r}}
    legs = {
        "standing": {},
        "sitting": {**both("upperleg01.L", (_D(-90), 0.0, 0.0)), **both("lowerleg01.L", (_D(90), 0.0, 0.0))},
        "crouching": {**both("upperleg01.L", (_D(-115), _D(-10), 0.0)),
                      **both("lowerleg01.L", (_D(130), 0.0, 0.0)), **both("foot.L", (_D(-25), 0.0, 0.0)),
                      "spine03": (_D(20), 0.0, 0.0)},
    }
    return {leg + arm: pose({**arm_values, **leg_values})
            for leg, leg_values in legs.items() for arm, arm_values in arms.items()}


# Capsules: (joint, joint, radius m). Joint names are Anny bone heads (and "*_tail" for ends).
_CAPSULES = (
    ("pelvis_mid", "neck01", 0.13),          # 0 torso
    ("upperleg01.L", "lowerleg01.L", 0.075),  # 1 left thigh
    ("upperleg01.R", "lowerleg01.R", 0.075),  # 2 right thigh
    ("lowerleg01.L", "foot.L", 0.05),         # 3 left shin
    ("lowerleg01.R", "foot.R", 0.05),         # 4 right shin
    ("upperarm01.L", "lowerarm01.L", 0.045),  # 5 left upper arm
    ("upperarm01.R", "lowerarm01.R", 0.045),  # 6 right upper arm
    ("lowerarm01.L", "wrist.L", 0.035),       # 7 left forearm
    ("lowerarm01.R", "wrist.R", 0.035),       # 8 right forearm
    ("neck01", "head_top", 0.09),             # 9 head
)
_CAPSULE_PAIRS = (
    (1, 2), (3, 4), (1, 4), (2, 3),           # legs through each other
    (0, 7), (0, 8), (0, 5), (0, 6),           # arms through the torso
    (7, 8), (7, 1), (7, 2), (8, 1), (8, 2),   # forearms through thighs and each other
    (9, 7), (9, 8),                           # hands through the head
)

_LOCK = threading.Lock()


def _skin(rest: torch.Tensor, transforms: torch.Tensor, bone_index: torch.Tensor,
          bone_weight: torch.Tensor) -> torch.Tensor:
    """Linear blend skinning of a vertex subset.

    Args:
        rest: (B, P, 3) rest-pose vertices (model frame).
        transforms: (B, J, 4, 4) skinning transforms (posed bone @ inverse rest bone).
        bone_index: (P, W) long, the bones influencing each vertex; bone_weight: (P, W).

    Returns:
        (B, P, 3) posed vertices.
    """
    t = transforms[:, bone_index]  # (B, P, W, 4, 4)
    blended = (bone_weight.to(rest.dtype)[None, :, :, None, None] * t).sum(2)  # (B, P, 4, 4)
    return (blended[..., :3, :3] @ rest[..., None]).squeeze(-1) + blended[..., :3, 3]


@lru_cache(maxsize=2)
def _load_anny(topology: str):
    try:
        import anny
    except ImportError as exc:  # pragma: no cover - anny is a core dependency
        raise ModelUnavailableError("the Anny body model is not installed: pip install anny==0.6.2") from exc
    with _LOCK:
        t0 = time.perf_counter()
        model = anny.Anny(topology=topology, skinning_method="lbs")
        model = model.to(torch.float32)
        logger.info("Anny model (%s) loaded in %.1f s", topology, time.perf_counter() - t0)
        regressor = anny.KeypointsRegressor.coco(model)
    return model, regressor


def warm_cache() -> float:
    """Build (first run: about 4 minutes, nearly all on one core; writes ~790 MB under
    ``ANNY_CACHE_DIR``) or load (seconds) the Anny model. Returns the seconds it took."""
    t0 = time.perf_counter()
    get_anny_body()
    return time.perf_counter() - t0


@lru_cache(maxsize=1)
def get_anny_body() -> AnnyBody:
    """The process-wide default Anny body (loaded once; about 4 s once the cache exists)."""
    return AnnyBody()


class AnnyBody(BodyModel):
    """Anny as a :class:`BodyModel` (float32). Load it with :func:`get_anny_body`."""

    name = "anny"
    num_shape = len(PHENOTYPES)

    def __init__(self, topology: str = "anny") -> None:
        super().__init__()
        from anny.utils import kinematics

        self._kinematics = kinematics
        model, regressor = _load_anny(topology)
        self._anny = model
        labels = list(model.bone_labels)
        self.free_bones, lower, upper = _limit_table()
        self.register_buffer("pose_lower", lower)
        self.register_buffer("pose_upper", upper)
        self.register_buffer("_free_index", torch.tensor([labels.index(b) for b in self.free_bones]))
        self.modes = _mode_table(self.free_bones)
        self.bending = tuple((self.free_bones.index(b), axis, sign) for b, (axis, sign) in BENDING.items())
        self._build_keypoint_operator(regressor.regression_weights.to(torch.float32))
        self.register_buffer("faces", model.get_triangular_faces().long())
        self.register_buffer("_canonical", torch.tensor([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]))
        head_bones = sorted(({a for a, _, _ in _CAPSULES} | {b for _, b, _ in _CAPSULES})
                            - {"pelvis_mid", "head_top"})
        self.joint_names = tuple(head_bones) + ("pelvis_mid", "head_top")
        self.register_buffer("_joint_bones", torch.tensor([labels.index(b) for b in head_bones]))
        self._pelvis = (labels.index("upperleg01.L"), labels.index("upperleg01.R"))
        self.capsules = _CAPSULES
        self.capsule_pairs = _CAPSULE_PAIRS
        dominant = model.vertex_bone_indices.gather(
            1, model.vertex_bone_weights.argmax(1, keepdim=True)).squeeze(1)
        self.register_buffer("vertex_bone", dominant.long())
        # vertex-major blend shapes (V*3, A): a vertex subset is then a cheap row gather and its
        # rest positions one (B, A) @ (A, V'*3) product (the (A, V, 3) layout gathers strided
        # columns: 2.7 ms forward and 2.7 ms backward for 1.7k vertices, against 0.6 / 0.9)
        self.register_buffer("_shapes_vm", model.blendshapes.to(torch.float32).permute(1, 2, 0)
                             .reshape(-1, model.blendshapes.shape[0]).contiguous())
        self._labels = labels
        self._phenotype_operator = self._build_phenotype_operator()
        self._shape_memo: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None

    @property
    def num_vertices(self) -> int:
        return int(self._anny.template_vertices.shape[0])

    def _build_keypoint_operator(self, weights: torch.Tensor) -> None:
        """Precompute S (K*J, V) sparse with S[(k, j), v] = W[k, v] * w[v, j] (regressor weight
        times skinning weight) and its row sums (K, J)."""
        m = self._anny
        k_idx, v_idx = torch.nonzero(weights, as_tuple=True)
        bones = m.vertex_bone_indices[v_idx]  # (N, W)
        values = weights[k_idx, v_idx][:, None] * m.vertex_bone_weights[v_idx].to(torch.float32)
        keep = values.reshape(-1) != 0
        rows = (k_idx[:, None] * m.bone_count + bones).reshape(-1)[keep]
        cols = v_idx[:, None].expand_as(bones).reshape(-1)[keep]
        vals = values.reshape(-1)[keep]
        n_rows = weights.shape[0] * m.bone_count
        op = torch.sparse_coo_tensor(torch.stack([rows, cols]), vals, (n_rows, weights.shape[1]),
                                     check_invariants=False).coalesce()
        # S @ template (K*J*3,) and S @ each blend shape (A, K*J*3)
        v = m.template_vertices.shape[0]
        self.register_buffer("_kp_rest0", torch.sparse.mm(op, m.template_vertices.to(torch.float32)).reshape(-1))
        shapes = m.blendshapes.to(torch.float32).permute(1, 0, 2).reshape(v, -1)  # (V, A*3)
        n_shapes = m.blendshapes.shape[0]
        rest_shapes = torch.sparse.mm(op, shapes).reshape(n_rows, n_shapes, 3).permute(1, 0, 2)
        self.register_buffer("_kp_rest_shapes", rest_shapes.reshape(n_shapes, -1).contiguous())
        mass = torch.zeros(n_rows).index_add_(0, rows, vals)
        self.register_buffer("_kp_mass", mass.reshape(weights.shape[0], m.bone_count))

    def _build_phenotype_operator(self) -> dict[str, torch.Tensor] | None:
        """Precompute Anny's phenotype -> blend-shape coefficient map for our six phenotypes.

        Anny's coefficient of phenotype blend shape k is the product of the interpolation
        weights of the variations it combines (mask row k of the 26 variations), projected
        onto the compact basis. Race, cup size and firmness are fixed here (Anny's defaults:
        race 1/3 each, the others 0.5), so their factors are constants folded into one number
        per blend shape, and blend shapes whose constant is 0 drop out. Anny builds this with
        a few hundred tensor operations per call (3.3 ms forward and backward for one body);
        this is about 25. None (use Anny's own function) for a configuration it does not cover.
        """
        from anny.models.phenotype import PHENOTYPE_VARIATIONS
        from anny.utils.interpolation import linear_interpolation_coefficients

        m = self._anny
        if (m.extrapolate_phenotypes or m.local_change_labels or m.facial_action_labels
                or tuple(m.phenotype_labels) != PHENOTYPES):
            return None
        start, column = {}, 0
        for feature, keys in PHENOTYPE_VARIATIONS.items():
            start[feature], column = column, column + len(keys)
        constant = torch.ones(column, dtype=torch.float64)
        variable = torch.zeros(column, dtype=torch.bool)
        for feature, keys in PHENOTYPE_VARIATIONS.items():
            cols = slice(start[feature], start[feature] + len(keys))
            if feature in PHENOTYPES:
                variable[cols] = True
            elif feature == "race":
                constant[cols] = 1.0 / len(keys)
            else:
                constant[cols] = linear_interpolation_coefficients(
                    torch.tensor([0.5]), m.anchors[feature].double())[0]
        mask = m.stacked_phenotype_blend_shapes_mask.bool()  # (K, 26)
        factor = torch.where(mask & ~variable, constant, torch.ones_like(constant)).prod(dim=1)
        keep = factor != 0
        var_cols = torch.nonzero(variable).squeeze(1)  # the variable columns, in order
        position = torch.full((column,), -1, dtype=torch.long)
        position[var_cols] = torch.arange(len(var_cols))
        rows = mask[keep] & variable
        width = int(rows.sum(dim=1).max())
        gather = torch.full((int(keep.sum()), width), len(var_cols), dtype=torch.long)  # pad: a 1.0 column
        for r, row in enumerate(rows):
            cols = position[torch.nonzero(row).squeeze(1)]
            gather[r, :len(cols)] = cols
        proj = m.phenotype_blendshape_projection
        proj = torch.eye(mask.shape[0]) if proj is None else proj
        anchors = [m.anchors[f].to(torch.float32) for f in PHENOTYPES]
        n = torch.tensor([len(a) for a in anchors])
        padded = torch.stack([torch.cat([a, a[-1] + 1.0 + torch.arange(int(n.max()) - len(a))]) for a in anchors])
        offsets = torch.tensor([int(position[start[f]]) for f in PHENOTYPES])
        return {"anchors": padded, "last": n - 1, "offsets": offsets, "gather": gather,
                "factor": factor[keep].to(torch.float32), "projection": proj[keep].to(torch.float32).contiguous(),
                "width": torch.tensor(len(var_cols) + 1)}

    @property
    def bone_labels(self) -> tuple[str, ...]:
        return tuple(self._labels)

    def phenotype(self, shape: torch.Tensor) -> torch.Tensor:
        """(B, 6) shape coefficients -> (B, 6) Anny phenotype values in (0, 1)."""
        return torch.sigmoid(shape)

    def shape_summary(self, shape: torch.Tensor) -> dict:
        values = self.phenotype(shape.reshape(1, -1))[0]
        return {name: float(v) for name, v in zip(PHENOTYPES, values)}

    def _coefficients(self, shape: torch.Tensor) -> torch.Tensor:
        """(B, 6) shape -> (B, A) Anny blend-shape coefficients (see
        :meth:`_build_phenotype_operator`; Anny's own function where that does not apply)."""
        op = self._phenotype_operator
        phen = self.phenotype(shape)
        if op is not None:
            b = phen.shape[0]
            anchors = op["anchors"].to(phen.dtype)  # (6, N) per phenotype, padded above
            lo, hi = anchors[:, 0], anchors.gather(1, op["last"][:, None])[:, 0]
            v = torch.where(phen < lo, lo, phen)  # Anny's clamp: the gradient follows the branch
            v = torch.where(v > hi, hi, v).T.contiguous()  # (6, B)
            idx = torch.minimum(torch.searchsorted(anchors, v, side="left").clamp(min=1), op["last"][:, None])
            lower, upper = anchors.gather(1, idx - 1), anchors.gather(1, idx)
            alpha = ((v - lower) / (upper - lower)).T  # (B, 6)
            weights = phen.new_zeros(b, int(op["width"]))
            weights[:, -1] = 1.0
            col = (op["offsets"][:, None] + idx - 1).T  # (B, 6) the lower anchor's column
            weights = weights.scatter(1, col, 1.0 - alpha).scatter(1, col + 1, alpha)
            per_shape = weights[:, op["gather"]].prod(dim=-1) * op["factor"].to(phen.dtype)
            return per_shape @ op["projection"].to(phen.dtype)
        m = self._anny
        kwargs = {name: phen[:, i] for i, name in enumerate(PHENOTYPES)}
        _, phenotype_parameters, local_changes, facial = m.get_tensor_inputs(None, kwargs, None, None)
        return m._get_phenotype_blendshape_coefficients(phenotype_parameters, local_changes, facial)

    def _rest_bone_poses(self, coeffs: torch.Tensor) -> torch.Tensor:
        """(B, A) coefficients -> (B, J, 4, 4) rest bone poses, as Anny's "cached" rest model
        computes them but without the 13.7k rest vertices it would blend on the way."""
        m = self._anny
        if m.bone_orientation != "cached":
            return m.get_rest_model(coeffs)["rest_bone_poses"]
        import roma

        heads = m.template_bone_heads[None] + torch.einsum("ba,akd->bkd", coeffs, m.bone_heads_blendshapes)
        cov = m.bone_template_orientation_matrices[None] + torch.einsum(
            "ba,akij->bkij", coeffs, m.bone_orientation_blendshapes)
        orientation = roma.special_procrustes(cov)
        if m.rest_orientation_refiner is not None:
            orientation = m.rest_orientation_refiner(orientation, heads)
        poses = roma.Rigid(linear=orientation, translation=heads).to_homogeneous()
        if m.root_identity_orientation:
            root = poses[:, 0].clone()
            root[:, :3, :3] = torch.eye(3, dtype=poses.dtype)
            poses = torch.cat([root[:, None], poses[:, 1:]], dim=1)
        return poses

    def _shape_terms(self, shape: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, A) blend-shape coefficients and (B, J, 4, 4) rest bone poses of ``shape``.

        They depend on the shape alone, and the fit's early stages (and every evaluation without
        gradients) pose many times with one fixed shape: then the last result is reused (a
        third of a forward pass and more of its backward). A shape that needs gradients is
        always recomputed.
        """
        if shape.requires_grad:
            coeffs = self._coefficients(shape)
            return coeffs, self._rest_bone_poses(coeffs)
        memo = self._shape_memo
        if memo is not None and memo[0].shape == shape.shape and torch.equal(memo[0], shape):
            return memo[1], memo[2]
        with torch.no_grad():
            coeffs = self._coefficients(shape)
            bones = self._rest_bone_poses(coeffs)
        self._shape_memo = (shape.detach().clone(), coeffs, bones)  # one tuple: safe across threads
        return coeffs, bones

    def _rest_vertices(self, coeffs: torch.Tensor, vertex_ids: torch.Tensor | None) -> torch.Tensor:
        """(B, A) coefficients -> (B, V', 3) rest vertices (all, or ``vertex_ids``)."""
        template, shapes = self._anny.template_vertices, self._shapes_vm.view(-1, 3, self._shapes_vm.shape[1])
        if vertex_ids is not None:
            template, shapes = template[vertex_ids], shapes[vertex_ids]
        offsets = coeffs @ shapes.reshape(-1, shapes.shape[-1]).T  # (B, V'*3)
        return template[None] + offsets.reshape(coeffs.shape[0], -1, 3)

    def forward(self, params: BodyParams, vertex_ids: torch.Tensor | None = None) -> BodyOutput:
        """Pose the body.

        Args:
            params: a batch of B bodies.
            vertex_ids: (V',) long indices of the vertices to return, or None for all V.

        Returns:
            :class:`BodyOutput`, camera frame, metres.
        """
        b = params.batch_size
        coeffs, rest_bones = self._shape_terms(params.shape)
        delta = torch.eye(4, dtype=params.transl.dtype).repeat(b, self._anny.bone_count, 1, 1)
        delta[:, self._free_index, :3, :3] = axis_angle_to_matrix(params.body_pose)
        transforms, bone_poses = self._anny.get_bone_transforms(delta, rest_bones)
        # keypoint_k = sum_v W_kv sum_j w_vj T_j [v; 1] = sum_j T_j (S @ [v; 1])_kj with the
        # rest vertices v linear in the coefficients, so S @ v is a small precomputed product:
        # exact, and it never blends or skins the thousands of vertices the regressor reads.
        agg = (self._kp_rest0 + coeffs @ self._kp_rest_shapes).reshape(b, -1, self._anny.bone_count, 3)
        keypoints = torch.einsum("bjxy,bkjy->bkx", transforms[:, :, :3, :3], agg) + torch.einsum(
            "bjx,kj->bkx", transforms[:, :, :3, 3], self._kp_mass)
        ids = vertex_ids
        bone_index = self._anny.vertex_bone_indices if ids is None else self._anny.vertex_bone_indices[ids]
        bone_weight = self._anny.vertex_bone_weights if ids is None else self._anny.vertex_bone_weights[ids]
        skinned = _skin(self._rest_vertices(coeffs, ids), transforms, bone_index, bone_weight)
        heads = bone_poses[:, :, :3, 3]
        pelvis = 0.5 * (heads[:, self._pelvis[0]] + heads[:, self._pelvis[1]])
        head_top = 0.5 * (keypoints[:, 3] + keypoints[:, 4])  # between the ears
        joints = torch.cat([heads[:, self._joint_bones], pelvis[:, None], head_top[:, None]], dim=1)
        rot = axis_angle_to_matrix(params.global_orient) @ self._canonical
        to_cam = lambda x: x @ rot.transpose(1, 2) + params.transl[:, None, :]
        return BodyOutput(vertices=to_cam(skinned), keypoints=to_cam(keypoints),
                          joints=to_cam(joints))

    def _region_mask(self, region: str) -> torch.Tensor:
        """Contact-region vertices from Anny's skinning segmentation (dominant bone per vertex)
        and the rest pose (model frame: z up, body facing -y, so +y is the body's back).

        Regions: ``soles`` (foot and toe vertices within 2.5 cm of the sole), ``hands`` (wrist,
        metacarpal and finger vertices), ``seat`` (pelvis and upper thigh, back half, below the
        hip joints), ``thighs_back`` (thigh, back half), ``back`` (spine, back half).
        """
        rest = self._rest_vertices(self._coefficients(torch.zeros(1, self.num_shape)), None)[0]
        bone = [self._labels[i] for i in self.vertex_bone.tolist()]
        prefix = lambda *names: torch.tensor([b.startswith(names) for b in bone])
        _, y, z = rest.unbind(1)
        hip_z = float(self._anny.template_bone_heads[self._pelvis[0], 2])
        if region == "soles":
            feet = prefix("foot", "toe")
            mask = feet & (z < z[feet].min() + 0.025)
        elif region == "hands":
            mask = prefix("wrist", "finger", "metacarpal")
        elif region == "seat":
            legs = prefix("pelvis", "root", "upperleg01")
            mask = legs & (y > y[legs].median()) & (z < hip_z)
        elif region == "thighs_back":
            thighs = prefix("upperleg")
            mask = thighs & (y > y[thighs].median())
        else:  # back
            spine = prefix("spine")
            mask = spine & (y > y[spine].median())
        return mask
