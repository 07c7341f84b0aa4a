"""Text-motion feature extractor: the network of the FID / R-precision metrics (Guo et al. 2022).

A motion encoder and a text encoder map a human motion and its description to
one shared embedding space; they are trained contrastively on the synthetic
data (``genhoi_core.training.text_motion``, ``genhoi train textmotion``) and
used by ``genhoi_core.evaluation.text_motion``.

Motion features (:func:`motion_features`), per frame, from the joint positions
only, so generated motions need nothing else, and invariant to the world start
position and heading:

    [ 0:63)  joints 1..21 (the SMPL body joints but the pelvis) relative to the
             pelvis, rotated into the frame's heading frame (x forward, z up), m
    [63:64)  pelvis height above the floor (z = 0), m
    [64:66)  pelvis planar velocity in the heading frame, m/s
    [66:67)  heading rate about z, rad/s

The heading is the body's facing direction from the hips and shoulders, as in
HumanML3D. Velocities are forward differences (the last frame repeats the one
before). Features are standardised by the training set's mean and std, stored
with the weights.

Embeddings are L2-normalised: training scores text-motion pairs by cosine
similarity (symmetric InfoNCE), and on the unit sphere Euclidean distance is a
monotone function of it (``|a - b|^2 = 2 - 2 cos``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from genhoi_core import skeleton
from genhoi_core.errors import ConfigError
from genhoi_core.models.layers import JsonConfig, mlp
from genhoi_core.text import available_text_encoders

BODY_JOINTS = skeleton.NUM_ROTATED_JOINTS  # 22: pelvis..right_wrist (the hands are fixed wrist offsets)
FEATURE_DIM = 3 * (BODY_JOINTS - 1) + 1 + 2 + 1  # 67, see the module docstring
_LEFT_HIP, _RIGHT_HIP = skeleton.joint_index("left_hip"), skeleton.joint_index("right_hip")
_LEFT_SHOULDER, _RIGHT_SHOULDER = skeleton.joint_index("left_shoulder"), skeleton.joint_index("right_shoulder")


@dataclass(kw_only=True)
class TextMotionConfig(JsonConfig):
    """Architecture of the extractor. Saved as JSON beside the weights."""

    hidden_dim: int = 128  # conv channels and GRU width (both directions together)
    embed_dim: int = 64  # shared embedding size; small, so 100-200-sample covariances stay estimable
    conv_layers: int = 2  # strided 1D convolutions, each halving the frame rate before the GRU
    dropout: float = 0.1
    temperature: float = 0.07  # InfoNCE softmax temperature on cosine similarities
    text_encoder: str = "minilm"
    text_dim: int = 384
    fps: float = 30.0  # Hz; motions at other rates are refused (the convolutions see frames, not seconds)

    def __post_init__(self):
        if self.hidden_dim < 2 or self.hidden_dim % 2:
            raise ConfigError(f"hidden_dim must be even and >= 2 (bidirectional GRU), got {self.hidden_dim}")
        if self.embed_dim < 1 or self.conv_layers < 0:
            raise ConfigError("embed_dim must be >= 1 and conv_layers >= 0")
        if not (self.temperature > 0 and self.fps > 0):
            raise ConfigError("temperature and fps must be > 0")
        if self.text_encoder not in available_text_encoders():
            raise ConfigError(f"text_encoder must be one of {available_text_encoders()}, got {self.text_encoder!r}")

    @classmethod
    def small(cls, **overrides) -> "TextMotionConfig":
        """CPU-trainable default (minutes on one core)."""
        return cls(**overrides)


def motion_features(joints: np.ndarray, *, fps: float) -> np.ndarray:
    """(..., T, 24, 3) world joint positions (m) -> (..., T, 67) features (module docstring)."""
    joints = np.asarray(joints, np.float64)
    root = joints[..., 0, :]
    across = (joints[..., _LEFT_HIP, :] - joints[..., _RIGHT_HIP, :]
              + joints[..., _LEFT_SHOULDER, :] - joints[..., _RIGHT_SHOULDER, :])
    yaw = np.arctan2(-across[..., 0], across[..., 1])  # forward = across x up; left is +y when facing +x
    cos, sin = np.cos(yaw)[..., None], np.sin(yaw)[..., None]

    def to_heading(xy):  # rotate world xy vectors by -yaw
        return np.stack([cos * xy[..., 0] + sin * xy[..., 1], -sin * xy[..., 0] + cos * xy[..., 1]], axis=-1)

    rel = joints[..., 1:BODY_JOINTS, :] - root[..., None, :]
    local = np.concatenate([to_heading(rel[..., :2]), rel[..., 2:]], axis=-1)
    step = np.diff(root[..., :2], axis=-2, append=root[..., -1:, :2])
    turn = np.diff(yaw, axis=-1, append=yaw[..., -1:])
    turn = (turn + np.pi) % (2 * np.pi) - np.pi
    if joints.shape[-3] > 1:  # the appended difference is 0: repeat the last real one
        step[..., -1, :] = step[..., -2, :]
        turn[..., -1] = turn[..., -2]
    velocity = to_heading(step[..., None, :])[..., 0, :] * fps
    return np.concatenate([local.reshape(*local.shape[:-2], -1), root[..., 2:], velocity,
                           turn[..., None] * fps], axis=-1).astype(np.float32)


class MotionEncoder(nn.Module):
    """Strided 1D convolutions (local movement) + a bidirectional GRU (order) -> one vector."""

    def __init__(self, *, in_dim: int, hidden_dim: int, out_dim: int, conv_layers: int, dropout: float):
        super().__init__()
        layers, width = [], in_dim
        for _ in range(conv_layers):
            layers += [nn.Conv1d(width, hidden_dim, kernel_size=4, stride=2, padding=1), nn.SiLU(),
                       nn.Dropout(dropout)]
            width = hidden_dim
        self.conv = nn.Sequential(*layers)
        self.gru = nn.GRU(width, hidden_dim // 2, batch_first=True, bidirectional=True)
        self.out = nn.Sequential(nn.LayerNorm(hidden_dim), nn.Linear(hidden_dim, out_dim))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """(B, T, in_dim) -> (B, out_dim)."""
        h = self.conv(features.transpose(1, 2)).transpose(1, 2)
        _, last = self.gru(h)  # (2, B, hidden/2): the final state of each direction
        return self.out(torch.cat([last[0], last[1]], dim=-1))


class TextMotionEncoder(nn.Module):
    """Motion and text encoders into one L2-normalised embedding space."""

    def __init__(self, config: TextMotionConfig | None = None):
        super().__init__()
        self.config = config = config or TextMotionConfig.small()
        self.motion_encoder = MotionEncoder(in_dim=FEATURE_DIM, hidden_dim=config.hidden_dim,
                                            out_dim=config.embed_dim, conv_layers=config.conv_layers,
                                            dropout=config.dropout)
        self.text_encoder = mlp(config.text_dim, 2 * config.hidden_dim, config.embed_dim, dropout=config.dropout)
        self.register_buffer("feature_mean", torch.zeros(FEATURE_DIM))
        self.register_buffer("feature_std", torch.ones(FEATURE_DIM))

    @property
    def min_frames(self) -> int:
        return 2 ** self.config.conv_layers  # each strided convolution halves the frames

    def set_feature_stats(self, features: torch.Tensor) -> None:
        """Standardise by the mean/std over all frames of (N, T, F) training features."""
        flat = features.reshape(-1, FEATURE_DIM).double()
        self.feature_mean.copy_(flat.mean(0))
        self.feature_std.copy_(flat.std(0).clamp_min(1e-4))  # constant channels (none expected) stay finite

    def encode_motion(self, features: torch.Tensor) -> torch.Tensor:
        """(B, T, 67) raw features -> (B, embed_dim) unit vectors."""
        return F.normalize(self.motion_encoder((features - self.feature_mean) / self.feature_std), dim=-1)

    def encode_text(self, text_emb: torch.Tensor) -> torch.Tensor:
        """(B, text_dim) sentence embeddings -> (B, embed_dim) unit vectors."""
        return F.normalize(self.text_encoder(text_emb), dim=-1)

    def contrastive_loss(self, motion_emb: torch.Tensor, text_emb: torch.Tensor, groups: torch.Tensor):
        """Symmetric InfoNCE; pairs of the same ``groups`` id (same description) all count as positives.

        Without that, two sequences of one description in a batch would be pushed
        apart as negatives. Returns ``(loss, logs)``; logs hold the batch's top-1
        motion->text accuracy.
        """
        logits = motion_emb @ text_emb.T / self.config.temperature
        same = (groups[:, None] == groups[None, :]).float()
        target = same / same.sum(dim=1, keepdim=True)  # symmetric: same for rows and columns
        loss = 0.5 * (torch.sum(-target * F.log_softmax(logits, dim=1), dim=1).mean()
                      + torch.sum(-target * F.log_softmax(logits.T, dim=1), dim=1).mean())
        hit = same.gather(1, logits.argmax(dim=1, keepdim=True)).mean()
        return loss, {"top1": float(hit)}
