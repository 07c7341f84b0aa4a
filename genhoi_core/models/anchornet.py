"""Object-AnchorNet: the object's pose at one human keyframe (paper Sec. 3.2 + appendix).

Object Pop-up (Petrov et al. 2023) without its class encoder, with geometric and
text encodings:

1. PointNet++ over the human point cloud, fused with an encoding of the object
   template and the text, regresses the object centre, as a residual from the
   midpoint of the two hand joints (a deviation from Object Pop-up: with CPU
   training budgets of minutes, starting from the hands converges much faster;
   the hand joints come from the same body pose as the point cloud).
2. The 3000 human points nearest that centre are re-encoded relative to it.
3. An MLP predicts, for each of 1500 canonical object keypoints, the offset that
   moves it (placed at the centre) to its final position.
4. A differentiable Kabsch fit turns moved keypoints into R, t.

All coordinates are in the keyframe's pose frame (pelvis above the origin,
facing +x, z up), metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from genhoi_core.errors import ConfigError, GenHOIError
from genhoi_core.geometry.pointops import index_points, knn
from genhoi_core.models.layers import JsonConfig, mlp
from genhoi_core.nn.kabsch import kabsch
from genhoi_core.nn.pointnet2 import CPU_MSG, PAPER_MSG, SMALL_MSG, PointNet2Encoder

POINTNET_CONFIGS = {"cpu": CPU_MSG, "small": SMALL_MSG, "paper": PAPER_MSG}


@dataclass
class AnchorNetConfig(JsonConfig):
    """Architecture and loss weights. Saved as JSON beside the weights."""

    feature_dim: int = 128
    hidden_dim: int = 256
    pointnet: str = "cpu"
    text_encoder: str = "minilm"
    text_dim: int = 384
    local_points: int = 3000  # KNN neighbourhood around the predicted centre
    object_keypoints: int = 1500
    center_loss_weight: float = 10.0  # Object Pop-up's weights
    offset_loss_weight: float = 1000.0
    center_jitter_m: float = 0.05  # training: KNN around the true centre plus this noise (metres, std)
    # Keypoint loss against the closest of the ground truth's symmetric equivalents (the batch's
    # ``object_symmetries``): a box turned by 180 degrees poses the same surface, and a plain L2
    # pulls the keypoints to the mean of the equivalents, a shrunken object with no definite turn.
    symmetric_keypoint_loss: bool = True

    LOSS_FIELDS = ("center_loss_weight", "offset_loss_weight", "center_jitter_m", "symmetric_keypoint_loss")

    def __post_init__(self):
        if self.pointnet not in POINTNET_CONFIGS:
            raise ConfigError(f"pointnet must be one of {tuple(POINTNET_CONFIGS)}, got {self.pointnet!r}")

    @classmethod
    def small(cls, **overrides) -> "AnchorNetConfig":
        return cls(**overrides)

    @classmethod
    def paper(cls, **overrides) -> "AnchorNetConfig":
        return cls(**{"feature_dim": 512, "hidden_dim": 512, "pointnet": "paper", **overrides})



class AnchorNet(nn.Module):
    def __init__(self, config: AnchorNetConfig):
        super().__init__()
        self.config = config
        f = config.feature_dim
        pointnet = POINTNET_CONFIGS[config.pointnet]
        self.human_encoder = PointNet2Encoder(in_channels=0, out_dim=f, config=pointnet)
        self.object_encoder = PointNet2Encoder(in_channels=0, out_dim=f, config=pointnet)
        self.local_encoder = PointNet2Encoder(in_channels=0, out_dim=f, config=pointnet)
        self.text_proj = nn.Linear(config.text_dim, f)
        self.center_head = mlp(3 * f + 6, config.hidden_dim, 3)
        self.offset_head = nn.Sequential(
            nn.Linear(3 + 3 * f, config.hidden_dim), nn.SiLU(),
            nn.Linear(config.hidden_dim, config.hidden_dim), nn.SiLU(),
            nn.Linear(config.hidden_dim, 3))

    @staticmethod
    def validate_inputs(human_points, object_keypoints, text_emb) -> None:
        for name, value, trailing in (("human_points", human_points, 3), ("object_keypoints", object_keypoints, 3)):
            if not isinstance(value, torch.Tensor) or value.dim() != 3 or value.shape[-1] != trailing:
                shape = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
                raise GenHOIError(f"{name} must be a (B, N, 3) tensor, got {shape}")
            if not torch.isfinite(value).all():
                raise GenHOIError(f"{name} has NaN/inf values")
            if value.shape[1] == 0:
                raise GenHOIError(f"{name} is empty (N = 0)")
        if not isinstance(text_emb, torch.Tensor) or text_emb.dim() != 2:
            raise GenHOIError("text_emb must be a (B, D) tensor of sentence embeddings")

    def forward(self, human_points, object_keypoints, text_emb, hand_joints, *, center=None) -> dict[str, torch.Tensor]:
        """Predict the object pose.

        Args:
            human_points: (B, N, 3) human surface points, N >= local_points.
            object_keypoints: (B, M, 3) canonical object keypoints (centred template).
            text_emb: (B, text_dim).
            hand_joints: (B, 2, 3) left and right hand joint positions.
            center: optional (B, 3) centre used for the neighbourhood and the
                offsets (teacher forcing in training); default the prediction.

        Returns:
            dict with ``center`` (B, 3) predicted centre, ``keypoints`` (B, M, 3)
            moved keypoints, ``rotation`` (B, 3, 3) and ``translation`` (B, 3).
        """
        self.validate_inputs(human_points, object_keypoints, text_emb)
        if human_points.shape[1] < self.config.local_points:
            raise GenHOIError(f"human_points needs >= {self.config.local_points} points, got {human_points.shape[1]}")
        g_human = self.human_encoder(human_points)
        g_object = self.object_encoder(object_keypoints)
        g_text = self.text_proj(text_emb)
        if not isinstance(hand_joints, torch.Tensor) or hand_joints.shape[1:] != (2, 3):
            raise GenHOIError("hand_joints must be a (B, 2, 3) tensor (left, right hand joint positions)")
        hand_mid = hand_joints.mean(dim=1)
        features = torch.cat([g_human, g_object, g_text, (hand_joints - hand_mid[:, None]).flatten(1)], dim=-1)
        pred_center = hand_mid + self.center_head(features)
        anchor = pred_center if center is None else center
        _, idx = knn(anchor[:, None], human_points, self.config.local_points)
        local = index_points(human_points, idx[:, 0]) - anchor[:, None]
        g_local = self.local_encoder(local)
        m = object_keypoints.shape[1]
        context = torch.cat([g_local, g_object, g_text], dim=-1)[:, None].expand(-1, m, -1)
        offsets = self.offset_head(torch.cat([object_keypoints, context], dim=-1))
        moved = anchor[:, None] + object_keypoints + offsets
        rotation, translation = kabsch(object_keypoints, moved)
        return {"center": pred_center, "keypoints": moved, "rotation": rotation, "translation": translation}

    def loss(self, batch: dict[str, torch.Tensor], *, generator: torch.Generator | None = None):
        """Object Pop-up loss: 10 x centre L2 + 1000 x keypoint L2 (metres^2).

        With ``symmetric_keypoint_loss`` and ``object_symmetries`` in the batch ((B, G, 3, 3),
        object frame, padded with identities) the keypoint term of each item is the minimum over
        its symmetry group S of ``mean_i ||moved_i - (R S k_i + t)||^2``.
        """
        kp = batch["object_keypoints"]
        rot = batch["object_rot"]
        symmetries = batch.get("object_symmetries") if self.config.symmetric_keypoint_loss else None
        if symmetries is None:
            symmetries = torch.eye(3, dtype=rot.dtype, device=rot.device).expand(len(rot), 1, 3, 3)
        else:  # drop the padding columns that are the identity for every item (the identity itself stays first)
            eye = torch.eye(3, dtype=symmetries.dtype, device=symmetries.device)
            used = (symmetries - eye).abs().amax(dim=(0, 2, 3)) > 0
            symmetries = symmetries[:, :int(used.nonzero().max()) + 1] if used.any() else symmetries[:, :1]
        posed = rot[:, None] @ symmetries  # (B, G, 3, 3): R S, every equivalent ground-truth rotation
        targets = torch.einsum("bmj,bgij->bgmi", kp, posed) + batch["object_pos"][:, None, None]
        jitter = torch.randn(batch["object_pos"].shape, generator=generator) * self.config.center_jitter_m
        out = self(batch["human_points"], kp, batch["text_emb"], batch["hand_joints"],
                   center=batch["object_pos"] + jitter.to(kp))
        center_loss = ((out["center"] - batch["object_pos"]) ** 2).sum(-1).mean()
        per_equivalent = ((out["keypoints"][:, None] - targets) ** 2).sum(-1).mean(-1)  # (B, G)
        offset_loss = per_equivalent.min(dim=1).values.mean()
        total = self.config.center_loss_weight * center_loss + self.config.offset_loss_weight * offset_loss
        return total, {"center_m2": float(center_loss.detach()), "keypoints_m2": float(offset_loss.detach())}
