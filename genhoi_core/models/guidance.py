"""Reconstruction guidance at inference (CHOIS Sec. 3.3, used by GenHOI stage 2).

In the last denoising steps the predicted clean sequence x0 is nudged by
gradient steps on three physical costs, computed in metres on the decoded
features:

* hands: where the predicted contact label exceeds 0.95, the hand joint should
  be within ``hand_hinge_m`` of the object surface (a hinge);
* feet: the lower foot joint of each frame should sit at its standing height;
* floor: no object point below z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from genhoi_core import representation as rep
from genhoi_core import skeleton
from genhoi_core.rotations import rot6d_to_matrix

_TOE_STANDING_HEIGHT = 0.024  # metres: SMPL toe joint above the floor when standing flat


@dataclass
class GuidanceConfig:
    enabled: bool = True
    last_steps: int = 10  # denoising steps at the end in which guidance acts
    iterations: int = 5  # gradient steps on x0 per denoising step
    step_m: float = 0.01  # metres moved per unit gradient per iteration
    contact_threshold: float = 0.95  # predicted contact label above which a hand must touch
    hand_hinge_m: float = 0.02  # metres: allowed hand-to-surface gap during contact
    hand_weight: float = 1.0
    foot_weight: float = 0.5
    floor_weight: float = 1.0


def guidance_costs(features: torch.Tensor, object_points: torch.Tensor, config: GuidanceConfig):
    """Per-term costs (scalars, metres) for decoded (B, T, 217) features.

    ``object_points`` are (M, 3) canonical-mesh points (the FPS surface sample).
    The hand term is a min over the points, whose gradient flows through the argmin
    alone: the nearest point is found without gradient, the hands taken into the
    object's frame (``R^T (h - t)``; the rotation keeps distances), and only it enters
    the graph. The floor term needs the points' heights only, not all three
    coordinates. The values and gradients are those of the direct form (B*T*M points
    moved into the world, every one in the graph), at a fraction of the cost.
    """
    batch, frames, _ = features.shape
    joints = features[..., rep.JOINTS].reshape(batch, frames, 24, 3)

    obj_rot = rot6d_to_matrix(features[..., rep.OBJECT_ROT6D])
    obj_pos = features[..., rep.OBJECT_POS]
    hands = joints[:, :, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]]
    hands_local = torch.einsum("btji,btkj->btki", obj_rot, hands - obj_pos[:, :, None])
    gap = (hands_local - object_points[_nearest(hands_local.detach(), object_points)]).norm(dim=-1)
    in_contact = (features[..., rep.CONTACTS][..., :2].detach() > config.contact_threshold).float()
    hand = (torch.relu(gap - config.hand_hinge_m) * in_contact).sum() / in_contact.sum().clamp_min(1.0)
    toes = joints[:, :, [skeleton.LEFT_FOOT, skeleton.RIGHT_FOOT], 2].min(-1).values
    foot = (toes - _TOE_STANDING_HEIGHT).abs().mean()
    # a canonical point p is at height R[2] . p + t_z; every point stays in the graph here, since amax
    # shares the gradient among tied points (a flat bottom resting level) and an argmin would tilt it
    heights = obj_rot[:, :, 2] @ object_points.T + obj_pos[..., 2:]
    floor = torch.relu(-heights).amax(-1).mean()
    return {"hand": hand, "foot": foot, "floor": floor}


def _nearest(queries: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Index into ``points`` (M, 3) of the nearest to each of ``queries`` (..., 3), by
    |p|^2 - 2 q.p (|q|^2 is the same for every p)."""
    return ((points * points).sum(-1) - 2.0 * queries @ points.T).argmin(-1)


def make_guidance_fn(normalizer: rep.FeatureNormalizer, object_points: torch.Tensor, config: GuidanceConfig,
                     *, on_costs=None):
    """A ``guidance_fn(x0_normalised, t) -> x0_normalised`` for diffusion.sample."""

    def guide(x0: torch.Tensor, t: int) -> torch.Tensor:
        features = normalizer.denormalize(x0).detach()
        for _ in range(config.iterations):
            features.requires_grad_(True)
            costs = guidance_costs(features, object_points.to(features), config)
            total = (config.hand_weight * costs["hand"] + config.foot_weight * costs["foot"]
                     + config.floor_weight * costs["floor"])
            (grad,) = torch.autograd.grad(total, features)
            features = (features - config.step_m * grad / grad.abs().amax().clamp_min(1e-8)).detach()
        if on_costs is not None:
            on_costs(t, {k: float(v.detach()) for k, v in costs.items()})
        return normalizer.normalize(features)

    return guide
