"""Small transformer building blocks shared by the networks."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, fields, replace
from typing import ClassVar

import torch
from torch import nn

from genhoi_core.errors import ConfigError


def sinusoidal_embedding(positions: torch.Tensor, dim: int, *, max_period: float = 10000.0) -> torch.Tensor:
    """(B,) integer positions -> (B, dim) sin/cos features (Vaswani et al. 2017, Sec. 3.5)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=positions.device) / half)
    angles = positions.float()[:, None] * freqs[None]
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=-1)


def mlp(in_dim: int, hidden: int, out_dim: int, *, dropout: float = 0.0) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.SiLU(), nn.Dropout(dropout), nn.Linear(hidden, out_dim))


class FusionBlock(nn.Module):
    """Pre-norm self-attention over all tokens, optional cross-attention, feed-forward.

    The cross-attention is the paper's Contact-Aware HOI Attention: queries are
    the motion tokens, keys/values the K keyframe contact features.
    """

    def __init__(self, *, dim: int, heads: int, ff_mult: int = 2, dropout: float = 0.1, cross_attention: bool):
        super().__init__()
        self.norm_self = nn.LayerNorm(dim)
        self.self_attn = nn.MultiheadAttention(dim, heads, dropout=dropout, batch_first=True)
        self.cross_attn = None
        if cross_attention:
            self.norm_cross = nn.LayerNorm(dim)
            self.norm_context = nn.LayerNorm(dim)
            self.cross_attn = nn.MultiheadAttention(dim, heads, dropout=dropout, batch_first=True)
        self.norm_ff = nn.LayerNorm(dim)
        self.ff = mlp(dim, ff_mult * dim, dim, dropout=dropout)
        self.dropout = nn.Dropout(dropout)

    def forward(self, tokens: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        h = self.norm_self(tokens)
        tokens = tokens + self.dropout(self.self_attn(h, h, h, need_weights=False)[0])
        if self.cross_attn is not None:
            if context is None:
                raise ValueError("this block was built with cross-attention: pass the keyframe features")
            q = self.norm_cross(tokens)
            kv = self.norm_context(context)
            tokens = tokens + self.dropout(self.cross_attn(q, kv, kv, need_weights=False)[0])
        return tokens + self.dropout(self.ff(self.norm_ff(tokens)))


_JSON_TYPES = {"int": (int,), "float": (int, float), "str": (str,), "bool": (bool,), "dict": (dict,)}
_MAX_CONFIG_INT = 2**20  # no size, count or step field of a genhoi model config is anywhere near a million


class JsonConfig:
    """Mixin for model-config dataclasses: the JSON saved beside the weights."""

    # Fields that only shape the loss, not the network: a fine-tuning run may change them.
    LOSS_FIELDS: ClassVar[tuple[str, ...]] = ()

    def same_network(self, other) -> bool:
        """Whether ``other`` describes the same network (equal apart from :attr:`LOSS_FIELDS`)."""
        if type(other) is not type(self):
            return False
        loss = {name: getattr(self, name) for name in self.LOSS_FIELDS}
        return replace(other, **loss) == self

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str):
        """The config in ``text``; ConfigError for bad JSON, unknown fields or a wrong-typed value."""
        try:
            values = json.loads(text)
        except ValueError as err:
            raise ConfigError(f"{cls.__name__}: not valid JSON: {err}") from None
        if not isinstance(values, dict):
            raise ConfigError(f"{cls.__name__}: expected a JSON object, got {type(values).__name__}")
        types = {f.name: f.type for f in fields(cls)}
        unknown = sorted(set(values) - set(types))
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown fields {unknown}")
        for name, value in values.items():
            _check_field(cls.__name__, name, types[name], value)
        return cls(**values)


def _check_field(owner: str, name: str, annotation, value) -> None:
    expected = _JSON_TYPES.get(str(annotation))
    if expected is None:
        return  # types JSON cannot mix up (none today)
    if isinstance(value, bool) and bool not in expected:
        raise ConfigError(f"{owner}.{name} must be {annotation}, got {value!r}")
    if not isinstance(value, expected):
        raise ConfigError(f"{owner}.{name} must be {annotation}, got {type(value).__name__} {value!r}")
    if isinstance(value, int) and not isinstance(value, bool) and not -_MAX_CONFIG_INT <= value <= _MAX_CONFIG_INT:
        raise ConfigError(f"{owner}.{name} = {value} is outside [-{_MAX_CONFIG_INT}, {_MAX_CONFIG_INT}]")
