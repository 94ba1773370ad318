"""The body-model interface that the optimiser uses, and its parameter and output types.

Two backends implement :class:`BodyModel`: Anny (``anny_model.AnnyBody``, the default) and SMPL-X
(``smplx_model.SmplxBody``, optional, user-supplied model files). The optimiser only sees this
interface:

- parameters :class:`BodyParams`: a global rotation and translation in the **camera frame**
  (OpenCV, metres), one axis-angle vector per free bone (radians, in the backend's bone frame),
  and unconstrained shape coefficients (0 = population mean);
- :meth:`BodyModel.forward` gives vertices and the 23 internal keypoints
  (:data:`holoscene.body.keypoints.NAMES`) in the camera frame, and the joint centres used by the
  self-penetration capsules;
- per-bone joint limits and named starting poses ("modes") for the pose prior.

With ``global_orient = 0`` the body stands upright along camera -y and faces the camera
(camera -z).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

#: Contact regions every backend provides (PROX's candidate contact areas).
CONTACT_REGIONS: tuple[str, ...] = ("soles", "seat", "thighs_back", "back", "hands")


@dataclass
class BodyParams:
    """Body parameters for a batch of B bodies (tensors, any float dtype; not frozen: the fit
    owns them as leaf tensors).

    Attributes:
        global_orient: (B, 3) axis-angle (radians) applied in the camera frame after the
            canonical upright, camera-facing orientation.
        transl: (B, 3) translation (metres, camera frame) of the model origin.
        body_pose: (B, NB, 3) axis-angle per free bone, NB = ``len(model.free_bones)``.
        shape: (B, S) unconstrained shape coefficients, 0 = population mean.
    """

    global_orient: torch.Tensor
    transl: torch.Tensor
    body_pose: torch.Tensor
    shape: torch.Tensor

    @property
    def batch_size(self) -> int:
        return int(self.transl.shape[0])

    def detach(self) -> BodyParams:
        return BodyParams(*(t.detach().clone() for t in self.tensors()))

    def tensors(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        return (self.global_orient, self.transl, self.body_pose, self.shape)

    def select(self, index: int) -> BodyParams:
        """The single body ``index`` as a batch of one."""
        return BodyParams(*(t[index:index + 1] for t in self.tensors()))

    def with_(self, **changes: torch.Tensor) -> BodyParams:
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return {"global_orient": self.global_orient.tolist(), "transl": self.transl.tolist(),
                "body_pose": self.body_pose.tolist(), "shape": self.shape.tolist()}


@dataclass(frozen=True)
class BodyOutput:
    """Posed body in the camera frame (metres).

    Attributes:
        vertices: (B, V', 3) the requested vertices (all V, or the subset asked for).
        keypoints: (B, 23, 3) internal keypoints.
        joints: (B, NJ, 3) joint centres named by ``model.joint_names`` (capsule end points).
    """

    vertices: torch.Tensor
    keypoints: torch.Tensor
    joints: torch.Tensor


class BodyModel(torch.nn.Module):
    """Abstract body model. Subclasses fill the attributes below and implement ``forward``.

    Attributes:
        name: backend name ("anny", "smplx").
        free_bones: names of the NB bones whose rotation is optimised.
        num_shape: S, the number of shape coefficients.
        joint_names: names of the NJ joints returned in ``BodyOutput.joints``.
        faces: (F, 3) long tensor of triangle indices (buffer).
        pose_lower, pose_upper: (NB, 3) per-component joint limits (radians, buffers).
        modes: name -> (NB, 3) starting pose (radians); must contain "standing".
        capsules: (joint_a, joint_b, radius_m) triples used by the self-penetration term.
        capsule_pairs: index pairs into ``capsules`` that must not overlap.
    """

    name: str
    free_bones: tuple[str, ...]
    num_shape: int
    joint_names: tuple[str, ...]
    modes: dict[str, torch.Tensor]
    capsules: tuple[tuple[str, str, float], ...]
    capsule_pairs: tuple[tuple[int, int], ...]

    @property
    def num_vertices(self) -> int:
        raise NotImplementedError

    def forward(self, params: BodyParams, vertex_ids: torch.Tensor | None = None) -> BodyOutput:
        raise NotImplementedError

    def zero_params(self, batch_size: int, dtype: torch.dtype = torch.float32) -> BodyParams:
        """Rest pose at the origin, mean shape: a batch of ``batch_size``."""
        nb = len(self.free_bones)
        return BodyParams(
            global_orient=torch.zeros(batch_size, 3, dtype=dtype),
            transl=torch.zeros(batch_size, 3, dtype=dtype),
            body_pose=torch.zeros(batch_size, nb, 3, dtype=dtype),
            shape=torch.zeros(batch_size, self.num_shape, dtype=dtype),
        )

    def region_vertex_ids(self, region: str) -> torch.Tensor:
        """Vertex indices (long, (N,)) of a contact region, one of :data:`CONTACT_REGIONS`,
        computed once per model from the backend's :meth:`_region_mask`."""
        if region not in CONTACT_REGIONS:
            raise ValueError(f"unknown contact region {region!r}; expected one of {', '.join(CONTACT_REGIONS)}")
        cache = self.__dict__.setdefault("_region_cache", {})
        if region not in cache:
            cache[region] = torch.nonzero(self._region_mask(region)).squeeze(1)
        return cache[region]

    def _region_mask(self, region: str) -> torch.Tensor:
        """(V,) bool mask of a contact region (a known name). Backends implement it."""
        raise NotImplementedError

    def shape_summary(self, shape: torch.Tensor) -> dict:
        """A readable description of shape coefficients (S,) (e.g. phenotype values)."""
        return {"shape": shape.tolist()}


def axis_angle_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula, smooth at zero. (..., 3) axis-angle (radians) -> (..., 3, 3).

    Uses the Taylor expansions of sin(t)/t and (1 - cos(t))/t^2 below t = 1e-3 so that value and
    gradient are exact and finite at the identity (where L-BFGS starts).
    """
    theta2 = (rotvec * rotvec).sum(-1, keepdim=True)
    small = theta2 < 1e-6
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = torch.sqrt(theta2_safe)
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2_safe)
    x, y, z = rotvec.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*rotvec.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device).expand_as(k)
    return eye + a[..., None] * k + b[..., None] * (k @ k)


def standing_rest(model: BodyModel, shape: torch.Tensor) -> BodyParams:
    """A batch of one: the ``"standing"`` mode at zero root orientation and translation with
    (S,) shape coefficients (float32; the shape keeps its autograd graph)."""
    return BodyParams(global_orient=torch.zeros(1, 3), transl=torch.zeros(1, 3),
                      body_pose=model.modes["standing"][None].to(torch.float32),
                      shape=shape.reshape(1, -1).to(torch.float32))


def root_up(model: BodyModel, params: BodyParams) -> np.ndarray:
    """(3,) unit up axis of the body's root frame in the camera frame (batch entry 0).

    The rest frame's up is the ankle-to-shoulder direction of the ``"standing"`` mode at zero root
    orientation (with the body's shape); the root orientation turns it. For a body that does not
    stand (sitting, crouching) this is a better guess of the world's up than its hip-to-shoulder
    axis, whose lean the pose prior does not hold to a mode.
    """
    from holoscene.body.keypoints import INDEX

    with torch.no_grad():
        kp = model(standing_rest(model, params.shape[0].detach())).keypoints[0].double()
        rot = axis_angle_to_matrix(params.global_orient[0].detach().double())
    up = (kp[INDEX["left_shoulder"]] + kp[INDEX["right_shoulder"]] - kp[INDEX["left_ankle"]]
          - kp[INDEX["right_ankle"]])
    up = rot @ (up / up.norm())
    return up.numpy()


def rest_height(model: BodyModel, shape: torch.Tensor) -> torch.Tensor:
    """Standing height (m, scalar tensor, differentiable in ``shape``): the vertical extent of the
    ``"standing"`` mode at zero root orientation for (S,) shape coefficients."""
    y = model(standing_rest(model, shape)).vertices[0, :, 1]
    return y.max() - y.min()


def rescale_body(model: BodyModel, params: BodyParams, factor: float, iterations: int = 3) -> BodyParams:
    """The body (batch entry 0) made ``factor`` times as tall and moved ``factor`` times as far
    from the camera: what a scaled copy about the camera centre would be, which projects to the
    same image. From 2D keypoints alone a body's size and depth are one unknown (its fit takes
    the mean height); a floor or a seat seen in the scene can fix it.

    The shape moves along the gradient of :func:`rest_height` (the smallest change of the shape
    coefficients, whose prior is isotropic, that gives the height; a few Newton steps); the
    translation then puts the vertex centroid at ``factor`` times its old position (camera frame).
    Pose and orientation are kept.

    Args:
        params: the body (camera frame). factor: height and depth ratio (> 0).

    Returns:
        new detached parameters (batch of one).
    """
    if not factor > 0:
        raise ValueError(f"factor must be positive, got {factor}")
    one = params.select(0).detach()
    shape0 = one.shape[0].to(torch.float32)
    target = float(rest_height(model, shape0).detach()) * factor
    shape = shape0.clone()
    for _ in range(iterations):
        s = shape.clone().requires_grad_(True)
        h = rest_height(model, s)
        (grad,) = torch.autograd.grad(h, s)
        step = (target - float(h.detach())) / max(float(grad.pow(2).sum()), 1e-12)
        shape = (shape + step * grad).detach()
    with torch.no_grad():
        before = model(one).vertices[0].mean(dim=0)
        moved = one.with_(shape=shape[None].to(one.shape.dtype))
        after = model(moved).vertices[0].mean(dim=0)
    return moved.with_(transl=(one.transl + (factor * before - after).to(one.transl.dtype)[None]).detach())
