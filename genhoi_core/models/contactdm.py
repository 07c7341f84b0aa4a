"""ContactDM: the contact-aware diffusion denoiser of GenHOI stage 2 (paper Sec. 3.3).

It follows CHOIS: a transformer predicts the clean sequence x0 (217 channels per
frame, see representation.py) from a noisy one. Conditions:

* text: a sentence embedding projected and added to the timestep embedding;
* object geometry: the 1024-point BPS, compressed by an MLP into one token;
* token fusion: [time+text token, object token, 120 motion tokens] in one
  self-attention stack;
* keyframes: (a) the Contact-Aware Encoder, a PointNet++ MSG over 500 FPS object
  points + 1000 KNN human points with a human/object flag, gives one feature per
  keyframe, read by cross-attention in every layer (the Contact-Aware HOI
  Attention), or added to the time token in the "additive" ablation; (b) the
  keyframe poses themselves, given to the denoiser as masked input channels
  (CHOIS's way of conditioning on waypoints), so the model interpolates them.

``contact_aware=False`` is the paper's "w/o CA" model: text + object only. It is
also the text-conditioned human-motion prior of the pipeline.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from genhoi_core import representation as rep
from genhoi_core.data.dataset import CA_HUMAN_POINTS, CA_OBJECT_POINTS, POINT_SAMPLINGS
from genhoi_core.errors import ConfigError
from genhoi_core.models.layers import FusionBlock, JsonConfig, mlp, sinusoidal_embedding
from genhoi_core.nn.pointnet2 import CPU_MSG, PAPER_MSG, SMALL_MSG, PointNet2Encoder

FUSIONS = ("cross_attention", "additive")
POINTNET_CONFIGS = {"cpu": CPU_MSG, "small": SMALL_MSG, "paper": PAPER_MSG}
COND_DIM = rep.HUMAN.stop - rep.HUMAN.start + rep.OBJECT.stop - rep.OBJECT.start  # 213 keyframe pose channels


@dataclass
class ContactDMConfig(JsonConfig):
    """Architecture of the denoiser. Saved as JSON beside the weights."""

    d_model: int = 128
    num_layers: int = 4
    num_heads: int = 4
    ff_mult: int = 2
    dropout: float = 0.1
    window: int = rep.WINDOW_FRAMES  # frames
    text_encoder: str = "minilm"
    text_dim: int = 384
    bps_points: int = 1024
    num_keyframes: int = 5  # K
    contact_aware: bool = True  # False: the paper's "w/o CA" (and the motion prior)
    fusion: str = "cross_attention"  # or "additive" (paper's ablation)
    point_sampling: str = "knn"  # or "uniform" (paper's ablation)
    keyframe_poses: bool = True  # masked keyframe-pose input channels
    pointnet: str = "cpu"  # PointNet++ MSG size: "cpu", "small" or "paper"
    contact_feature_dim: int = 128
    num_timesteps: int = 1000  # diffusion T
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.fusion not in FUSIONS:
            raise ConfigError(f"fusion must be one of {FUSIONS}, got {self.fusion!r}")
        if self.point_sampling not in POINT_SAMPLINGS:
            raise ConfigError(f"point_sampling must be one of {POINT_SAMPLINGS}, got {self.point_sampling!r}")
        if self.pointnet not in POINTNET_CONFIGS:
            raise ConfigError(f"pointnet must be one of {tuple(POINTNET_CONFIGS)}, got {self.pointnet!r}")
        if self.num_heads < 1 or self.d_model < 1 or self.d_model % self.num_heads != 0:
            raise ConfigError(f"d_model ({self.d_model}) must be a positive multiple of num_heads ({self.num_heads})")
        if self.num_keyframes < 1:
            raise ConfigError(f"num_keyframes must be >= 1, got {self.num_keyframes}")

    @classmethod
    def small(cls, **overrides) -> "ContactDMConfig":
        """CPU-trainable default (minutes on 2 cores)."""
        return cls(**overrides)

    @classmethod
    def paper(cls, **overrides) -> "ContactDMConfig":
        """The paper's setting: d 1024 with 4 x 256 attention heads, CHOIS depth, full PointNet++."""
        return cls(**{"d_model": 1024, "num_layers": 4, "num_heads": 4, "pointnet": "paper",
                      "contact_feature_dim": 512, **overrides})

    @classmethod
    def without_contact_awareness(cls, **overrides) -> "ContactDMConfig":
        return cls(**{"contact_aware": False, "keyframe_poses": False, **overrides})



class ContactAwareEncoder(nn.Module):
    """PointNet++ MSG over one keyframe's 1500 x 4 HOI points -> one feature."""

    def __init__(self, *, out_dim: int, pointnet: str):
        super().__init__()
        self.encoder = PointNet2Encoder(in_channels=1, out_dim=out_dim, config=POINTNET_CONFIGS[pointnet])

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, K, 1500, 4) -> (B, K, out_dim)."""
        batch, k, n, c = points.shape
        if not (n == CA_OBJECT_POINTS + CA_HUMAN_POINTS and c == 4):
            raise ValueError(f"contact points must be (B, K, {CA_OBJECT_POINTS + CA_HUMAN_POINTS}, 4), "
                             f"got {tuple(points.shape)}")
        flat = points.reshape(batch * k, n, c)
        return self.encoder(flat[..., :3].contiguous(), flat[..., 3:].contiguous()).reshape(batch, k, -1)


class ContactDM(nn.Module):
    def __init__(self, config: ContactDMConfig):
        super().__init__()
        self.config = config
        d = config.d_model
        in_dim = rep.FEATURE_DIM + (COND_DIM + 1 if config.keyframe_poses else 0)
        self.input_proj = nn.Linear(in_dim, d)
        self.time_mlp = mlp(d, 2 * d, d)
        self.text_proj = nn.Linear(config.text_dim, d)
        self.object_mlp = mlp(config.bps_points * 3, d, d)
        self.positions = nn.Parameter(torch.zeros(1, config.window + 2, d))
        # The checkpoint loader first builds every network on the meta device to check its shapes; normal_
        # there runs a Python decomposition that imports torch._dynamo (1.7 s of a cold CLI run), and a meta
        # tensor has no values to initialise. On a real device the initialisation is unchanged.
        if not self.positions.is_meta:
            nn.init.normal_(self.positions, std=0.02)
        cross = config.contact_aware and config.fusion == "cross_attention"
        self.blocks = nn.ModuleList([
            FusionBlock(dim=d, heads=config.num_heads, ff_mult=config.ff_mult, dropout=config.dropout,
                        cross_attention=cross) for _ in range(config.num_layers)])
        if config.contact_aware:
            self.contact_encoder = ContactAwareEncoder(out_dim=config.contact_feature_dim, pointnet=config.pointnet)
            self.contact_proj = nn.Linear(config.contact_feature_dim, d)
            self.keyframe_time = nn.Embedding(config.window, d, _weight=torch.empty(config.window, d))
            if not self.keyframe_time.weight.is_meta:  # (as for self.positions above)
                nn.init.normal_(self.keyframe_time.weight)  # nn.Embedding's own initialisation
        self.out_norm = nn.LayerNorm(d)
        self.output = nn.Linear(d, rep.FEATURE_DIM)

    def encode_conditions(self, *, text_emb, bps, keyframes=None, contact_points=None, keyframe_x0=None):
        """Everything that does not depend on x_t or t, computed once per sample.

        Args:
            text_emb: (B, text_dim); bps: (B, 1024*3).
            keyframes: (B, K) frame indices; contact_points: (B, K, 1500, 4);
            keyframe_x0: (B, T, 217) normalised features whose keyframe rows hold the
                keyframe poses (other rows are ignored).
        """
        cond = {"text": self.text_proj(text_emb), "object": self.object_mlp(bps)}
        batch = text_emb.shape[0]
        if self.config.contact_aware:
            if not (contact_points is not None and keyframes is not None):
                raise ValueError("a contact-aware ContactDM needs keyframes and contact_points")
            features = self.contact_proj(self.contact_encoder(contact_points)) + self.keyframe_time(keyframes)
            cond["contact"] = features
        if self.config.keyframe_poses:
            if not (keyframe_x0 is not None and keyframes is not None):
                raise ValueError("keyframe_poses needs keyframes and keyframe_x0")
            mask = torch.zeros(batch, self.config.window, 1, device=text_emb.device)
            mask.scatter_(1, keyframes[..., None], 1.0)
            pose = torch.cat([keyframe_x0[..., rep.HUMAN], keyframe_x0[..., rep.OBJECT]], dim=-1) * mask
            cond["pose"] = torch.cat([pose, mask], dim=-1)
        return cond

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, cond: dict[str, torch.Tensor]) -> torch.Tensor:
        """(B, T, 217) noisy features, (B,) timesteps -> (B, T, 217) predicted x0."""
        batch, frames, dim = x_t.shape
        if not (dim == rep.FEATURE_DIM and frames == self.config.window):
            raise ValueError(f"x_t must be (B, {self.config.window}, {rep.FEATURE_DIM}), got {tuple(x_t.shape)}")
        inputs = torch.cat([x_t, cond["pose"]], dim=-1) if self.config.keyframe_poses else x_t
        motion = self.input_proj(inputs)
        # CHOIS adds the text embedding to the timestep embedding.
        time_token = self.time_mlp(sinusoidal_embedding(t, self.config.d_model)) + cond["text"]
        context = cond.get("contact")
        if context is not None and self.config.fusion == "additive":
            time_token = time_token + context.mean(dim=1)  # the paper's additive-fusion ablation
            context = None
        tokens = torch.cat([time_token[:, None], cond["object"][:, None], motion], dim=1) + self.positions
        for block in self.blocks:
            tokens = block(tokens, context)
        return self.output(self.out_norm(tokens[:, 2:]))
