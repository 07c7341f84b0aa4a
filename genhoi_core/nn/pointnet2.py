"""PointNet++ set-abstraction layers and encoder in pure torch (CPU and CUDA).

GenHOI uses PointNet++ twice: the Object-AnchorNet regresses the object centre
from the human points, and the Contact-Aware Encoder maps 1500x4 keyframe points
(500 object + 1000 human points + a human/object one-hot channel) to one feature.
The public code uses an MSG encoder (``sa1`` 256 centroids, radii 0.1/0.2 m;
``sa2`` 128 centroids, radii 0.2/0.4/0.8 m; ``sa3`` group-all to 512-D): that is
:data:`PAPER_MSG`. :data:`SMALL_MSG` has the same structure at a fraction of the
cost, for CPU training.

Tensor conventions (channel-last, as :mod:`genhoi_core.geometry.pointops`):
``xyz [B, N, 3]`` in metres, ``features [B, N, C]`` or ``None``. Every layer
returns ``(new_xyz [B, S, 3], new_features [B, S, C_out])``.

Grouping follows the paper: for each centroid, the grouped points' coordinates
*relative to the centroid* (not normalised by the radius) are concatenated to their
features, then a shared MLP (1x1 Conv2d + norm + ReLU) and a max-pool over the
group. The group-all layer uses the origin as its single centroid, i.e. absolute
coordinates, as the reference implementation.

Normalisation: ``norm="group"`` (default) uses GroupNorm, which behaves the same in
train and eval and with batch size 1 (one keyframe at inference), unlike the
reference BatchNorm; ``"batch"`` (BatchNorm2d, as the reference) and ``"none"`` are
available. GroupNorm statistics are per sample over all centroids and group slots of
a layer, so a sample's output never depends on the other samples of its batch.

Centroids come from :func:`farthest_point_sample` with start index 0, so a forward
pass is deterministic; it depends on the order of the input points (FPS does), but
the group-all layer is permutation invariant.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor, nn

from genhoi_core.errors import GenHOIError
from genhoi_core.geometry.pointops import ball_query, farthest_point_sample, index_points

__all__ = [
    "NORMS",
    "SharedMLP",
    "SetAbstraction",
    "SetAbstractionMSG",
    "MSGLayerSpec",
    "PointNet2Config",
    "PointNet2Encoder",
    "PAPER_MSG",
    "SMALL_MSG",
    "CPU_MSG",
]

NORMS = ("group", "batch", "none")


def _check_norm(norm: str, norm_groups: int) -> None:
    if norm not in NORMS:
        raise GenHOIError(f"norm must be one of {NORMS}, got {norm!r}")
    if isinstance(norm_groups, bool) or not isinstance(norm_groups, int) or norm_groups < 1:
        raise GenHOIError(f"norm_groups must be a positive int, got {norm_groups!r}")


def _check_widths(name: str, widths: object) -> tuple[int, ...]:
    widths = tuple(widths) if isinstance(widths, (tuple, list)) else widths
    if not isinstance(widths, tuple) or not widths or not all(
        isinstance(w, int) and not isinstance(w, bool) and w > 0 for w in widths
    ):
        raise GenHOIError(f"{name} must be a non-empty tuple of positive ints, got {widths!r}")
    return widths


def _num_groups(channels: int, max_groups: int) -> int:
    """Largest divisor of ``channels`` that is <= ``max_groups``."""
    for g in range(min(channels, max_groups), 0, -1):
        if channels % g == 0:
            return g
    return 1


class SharedMLP(nn.Sequential):
    """Point-wise MLP on ``[B, C, S, K]`` maps: (1x1 Conv2d -> norm -> ReLU) per width."""

    def __init__(self, *, in_channels: int, widths: tuple[int, ...], norm: str = "group", norm_groups: int = 8):
        _check_norm(norm, norm_groups)
        widths = _check_widths("widths", widths)
        layers: list[nn.Module] = []
        c = in_channels
        for w in widths:
            layers.append(nn.Conv2d(c, w, kernel_size=1, bias=(norm == "none")))
            if norm == "group":
                layers.append(nn.GroupNorm(_num_groups(w, norm_groups), w))
            elif norm == "batch":
                layers.append(nn.BatchNorm2d(w))
            layers.append(nn.ReLU(inplace=True))
            c = w
        super().__init__(*layers)
        self.out_channels = c


def _check_inputs(xyz: Tensor, features: Tensor | None, in_channels: int) -> None:
    if not isinstance(xyz, Tensor) or xyz.dim() != 3 or xyz.shape[-1] != 3:
        shape = list(xyz.shape) if isinstance(xyz, Tensor) else type(xyz).__name__
        raise GenHOIError(f"xyz must have shape [B, N, 3], got {shape}")
    if features is None:
        if in_channels != 0:
            raise GenHOIError(f"features [B, N, {in_channels}] are required (in_channels={in_channels}), got None")
        return
    if (
        not isinstance(features, Tensor)
        or features.dim() != 3
        or features.shape[:2] != xyz.shape[:2]
        or features.shape[-1] != in_channels
    ):
        shape = list(features.shape) if isinstance(features, Tensor) else type(features).__name__
        raise GenHOIError(
            f"features must have shape [B={xyz.shape[0]}, N={xyz.shape[1]}, C={in_channels}], got {shape}"
        )


def _sample_centroids(xyz: Tensor, num_centroids: int) -> Tensor:
    n = xyz.shape[1]
    if n < num_centroids:
        raise GenHOIError(
            f"this set-abstraction layer samples {num_centroids} centroids, "
            f"so it needs xyz [B, N>={num_centroids}, 3], got N={n}"
        )
    idx = farthest_point_sample(xyz, num_centroids)
    return index_points(xyz, idx)  # [B, S, 3]


def _group(xyz: Tensor, features: Tensor | None, new_xyz: Tensor, radius: float, num_samples: int) -> Tensor:
    """Grouped ``[B, 3 + C, S, K]``: relative xyz (point - centroid) then features."""
    idx = ball_query(xyz, new_xyz, radius=radius, num_samples=num_samples)  # [B, S, K]
    grouped = index_points(xyz, idx) - new_xyz.unsqueeze(2)  # [B, S, K, 3]
    if features is not None:
        grouped = torch.cat([grouped, index_points(features, idx)], dim=-1)
    return grouped.permute(0, 3, 1, 2)


class SetAbstraction(nn.Module):
    """Single-scale set abstraction (SSG).

    ``forward(xyz [B, N, 3], features [B, N, in_channels] | None)`` returns
    ``(new_xyz [B, S, 3], new_features [B, S, mlp[-1]])`` with ``S = num_centroids``,
    or ``S = 1`` and ``new_xyz = 0`` when ``group_all=True`` (then ``num_centroids``,
    ``radius`` and ``num_samples`` are ignored and may be left ``None``).
    """

    def __init__(
        self,
        *,
        num_centroids: int | None = None,
        radius: float | None = None,
        num_samples: int | None = None,
        in_channels: int,
        mlp: tuple[int, ...],
        group_all: bool = False,
        norm: str = "group",
        norm_groups: int = 8,
    ):
        super().__init__()
        if isinstance(in_channels, bool) or not isinstance(in_channels, int) or in_channels < 0:
            raise GenHOIError(f"in_channels must be an int >= 0, got {in_channels!r}")
        if not group_all:
            if not isinstance(num_centroids, int) or num_centroids < 1:
                raise GenHOIError(f"num_centroids must be a positive int unless group_all=True, got {num_centroids!r}")
            if not isinstance(radius, (int, float)) or not radius > 0:
                raise GenHOIError(f"radius must be a positive float unless group_all=True, got {radius!r}")
            if not isinstance(num_samples, int) or num_samples < 1:
                raise GenHOIError(f"num_samples must be a positive int unless group_all=True, got {num_samples!r}")
        self.num_centroids = num_centroids
        self.radius = None if radius is None else float(radius)
        self.num_samples = num_samples
        self.in_channels = in_channels
        self.group_all = bool(group_all)
        self.mlp = SharedMLP(in_channels=in_channels + 3, widths=mlp, norm=norm, norm_groups=norm_groups)
        self.out_channels = self.mlp.out_channels

    def forward(self, xyz: Tensor, features: Tensor | None = None) -> tuple[Tensor, Tensor]:
        _check_inputs(xyz, features, self.in_channels)
        if self.group_all:
            new_xyz = xyz.new_zeros(xyz.shape[0], 1, 3)
            grouped = xyz if features is None else torch.cat([xyz, features], dim=-1)
            grouped = grouped.transpose(1, 2).unsqueeze(2)  # [B, 3 + C, 1, N]
        else:
            new_xyz = _sample_centroids(xyz, self.num_centroids)
            grouped = _group(xyz, features, new_xyz, self.radius, self.num_samples)
        out = self.mlp(grouped).amax(dim=-1)  # [B, C_out, S]
        return new_xyz, out.transpose(1, 2)

    def extra_repr(self) -> str:
        if self.group_all:
            return f"group_all=True, in_channels={self.in_channels}"
        return (
            f"num_centroids={self.num_centroids}, radius={self.radius}, "
            f"num_samples={self.num_samples}, in_channels={self.in_channels}"
        )


class SetAbstractionMSG(nn.Module):
    """Multi-scale-grouping set abstraction: one FPS, one ball/MLP branch per radius.

    ``forward(xyz [B, N, 3], features [B, N, in_channels] | None)`` returns
    ``(new_xyz [B, num_centroids, 3], new_features [B, num_centroids, sum(m[-1] for m in mlps)])``.
    """

    def __init__(
        self,
        *,
        num_centroids: int,
        radii: tuple[float, ...],
        num_samples: tuple[int, ...],
        in_channels: int,
        mlps: tuple[tuple[int, ...], ...],
        norm: str = "group",
        norm_groups: int = 8,
    ):
        super().__init__()
        radii, num_samples, mlps = tuple(radii), tuple(num_samples), tuple(mlps)
        if not (len(radii) == len(num_samples) == len(mlps) >= 1):
            raise GenHOIError(
                "radii, num_samples and mlps must be non-empty tuples of the same length (one entry per scale), "
                f"got lengths {len(radii)}, {len(num_samples)}, {len(mlps)}"
            )
        if isinstance(in_channels, bool) or not isinstance(in_channels, int) or in_channels < 0:
            raise GenHOIError(f"in_channels must be an int >= 0, got {in_channels!r}")
        if isinstance(num_centroids, bool) or not isinstance(num_centroids, int) or num_centroids < 1:
            raise GenHOIError(f"num_centroids must be a positive int, got {num_centroids!r}")
        for r in radii:
            if not isinstance(r, (int, float)) or not r > 0:
                raise GenHOIError(f"radii must be positive floats, got {radii!r}")
        for k in num_samples:
            if isinstance(k, bool) or not isinstance(k, int) or k < 1:
                raise GenHOIError(f"num_samples must be positive ints, got {num_samples!r}")
        self.num_centroids = num_centroids
        self.radii = tuple(float(r) for r in radii)
        self.num_samples = num_samples
        self.in_channels = in_channels
        self.branches = nn.ModuleList(
            SharedMLP(in_channels=in_channels + 3, widths=m, norm=norm, norm_groups=norm_groups) for m in mlps
        )
        self.out_channels = sum(b.out_channels for b in self.branches)

    def forward(self, xyz: Tensor, features: Tensor | None = None) -> tuple[Tensor, Tensor]:
        _check_inputs(xyz, features, self.in_channels)
        new_xyz = _sample_centroids(xyz, self.num_centroids)
        outs = [
            mlp(_group(xyz, features, new_xyz, r, k)).amax(dim=-1)
            for r, k, mlp in zip(self.radii, self.num_samples, self.branches)
        ]
        return new_xyz, torch.cat(outs, dim=1).transpose(1, 2)

    def extra_repr(self) -> str:
        return (
            f"num_centroids={self.num_centroids}, radii={self.radii}, "
            f"num_samples={self.num_samples}, in_channels={self.in_channels}"
        )


@dataclass(frozen=True)
class MSGLayerSpec:
    """One multi-scale set-abstraction layer (a single radius makes it single-scale)."""

    num_centroids: int
    radii: tuple[float, ...]
    num_samples: tuple[int, ...]
    mlps: tuple[tuple[int, ...], ...]


@dataclass(frozen=True)
class PointNet2Config:
    """Layer specs of a :class:`PointNet2Encoder`.

    ``sa_layers`` are applied in order; then a group-all layer with MLP widths
    ``global_mlp + (out_dim,)`` (``out_dim`` is the encoder's argument) gives the
    global feature. ``norm`` is one of :data:`NORMS`; GroupNorm uses at most
    ``norm_groups`` groups (the largest divisor of the width that is not above it).
    """

    sa_layers: tuple[MSGLayerSpec, ...]
    global_mlp: tuple[int, ...] = (256, 512)
    norm: str = "group"
    norm_groups: int = 8
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        if not self.sa_layers:
            raise GenHOIError("PointNet2Config.sa_layers must hold at least one MSGLayerSpec")
        _check_norm(self.norm, self.norm_groups)
        prev = None
        for i, spec in enumerate(self.sa_layers):
            if not isinstance(spec, MSGLayerSpec):
                raise GenHOIError(f"sa_layers[{i}] must be an MSGLayerSpec, got {type(spec).__name__}")
            if prev is not None and spec.num_centroids > prev:
                raise GenHOIError(
                    f"sa_layers[{i}].num_centroids={spec.num_centroids} exceeds the {prev} centroids "
                    f"of sa_layers[{i - 1}]; each layer must sample at most as many centroids as the previous"
                )
            prev = spec.num_centroids
        if self.global_mlp:
            _check_widths("global_mlp", self.global_mlp)

    @property
    def min_points(self) -> int:
        """Smallest number of input points N the encoder accepts."""
        return self.sa_layers[0].num_centroids


#: The GenHOI public code's Contact-Aware Encoder (Pointnet2 MSG).
PAPER_MSG = PointNet2Config(
    sa_layers=(
        MSGLayerSpec(
            num_centroids=256,
            radii=(0.1, 0.2),
            num_samples=(16, 32),
            mlps=((32, 32, 64), (64, 64, 128)),
        ),
        MSGLayerSpec(
            num_centroids=128,
            radii=(0.2, 0.4, 0.8),
            num_samples=(16, 32, 64),
            mlps=((64, 64, 128), (128, 128, 256), (128, 128, 256)),
        ),
    ),
    global_mlp=(256, 512),
    name="paper_msg",
)

#: Same structure as PAPER_MSG with 4x fewer centroids, half the samples and
#: narrower MLPs (~30x fewer multiply-adds at N=1500: ~37 M vs ~1.15 G per cloud),
#: meant for CPU training.
SMALL_MSG = PointNet2Config(
    sa_layers=(
        MSGLayerSpec(
            num_centroids=64,
            radii=(0.1, 0.2),
            num_samples=(8, 16),
            mlps=((16, 16, 32), (32, 32, 64)),
        ),
        MSGLayerSpec(
            num_centroids=32,
            radii=(0.2, 0.4, 0.8),
            num_samples=(8, 16, 32),
            mlps=((32, 32, 64), (64, 64, 96), (64, 64, 96)),
        ),
    ),
    global_mlp=(128, 256),
    name="small_msg",
)


class PointNet2Encoder(nn.Module):
    """PointNet++ MSG encoder: ``(xyz [B, N, 3], features [B, N, in_channels] | None) -> [B, out_dim]``.

    ``forward(xyz, features=None, *, return_centroids=False)``; with
    ``return_centroids=True`` it returns ``(global_feature, levels)`` where
    ``levels`` is a list with one ``(centroid_xyz [B, S_l, 3], features [B, S_l, C_l])``
    per set-abstraction layer (the group-all layer excluded), for heads that need
    per-centroid features. ``N`` must be at least ``config.min_points``.
    """

    def __init__(self, *, in_channels: int, out_dim: int = 512, config: PointNet2Config = PAPER_MSG):
        super().__init__()
        if not isinstance(config, PointNet2Config):
            raise GenHOIError(f"config must be a PointNet2Config (e.g. PAPER_MSG or SMALL_MSG), got {type(config).__name__}")
        if isinstance(out_dim, bool) or not isinstance(out_dim, int) or out_dim < 1:
            raise GenHOIError(f"out_dim must be a positive int, got {out_dim!r}")
        self.config = config
        self.in_channels = in_channels
        self.out_dim = out_dim
        layers = []
        c = in_channels
        for spec in config.sa_layers:
            layer = SetAbstractionMSG(
                num_centroids=spec.num_centroids,
                radii=spec.radii,
                num_samples=spec.num_samples,
                in_channels=c,
                mlps=spec.mlps,
                norm=config.norm,
                norm_groups=config.norm_groups,
            )
            layers.append(layer)
            c = layer.out_channels
        self.sa_layers = nn.ModuleList(layers)
        self.global_sa = SetAbstraction(
            in_channels=c,
            mlp=tuple(config.global_mlp) + (out_dim,),
            group_all=True,
            norm=config.norm,
            norm_groups=config.norm_groups,
        )

    def forward(
        self, xyz: Tensor, features: Tensor | None = None, *, return_centroids: bool = False
    ) -> Tensor | tuple[Tensor, list[tuple[Tensor, Tensor]]]:
        _check_inputs(xyz, features, self.in_channels)
        if xyz.shape[1] < self.config.min_points:
            raise GenHOIError(
                f"{self.config.name} needs xyz [B, N>={self.config.min_points}, 3], got N={xyz.shape[1]}"
            )
        levels: list[tuple[Tensor, Tensor]] = []
        for layer in self.sa_layers:
            xyz, features = layer(xyz, features)
            levels.append((xyz, features))
        _, out = self.global_sa(xyz, features)
        out = out.squeeze(1)
        return (out, levels) if return_centroids else out

#: The smallest MSG encoder with the paper's two-level structure, for the CPU
#: "small" model configs that must train in minutes on 2 cores.
CPU_MSG = PointNet2Config(
    sa_layers=(
        MSGLayerSpec(num_centroids=32, radii=(0.1, 0.2), num_samples=(8, 16), mlps=((16, 32), (16, 32))),
        MSGLayerSpec(num_centroids=16, radii=(0.2, 0.4, 0.8), num_samples=(8, 8, 16),
                     mlps=((32, 64), (32, 64), (32, 64))),
    ),
    global_mlp=(128,),
    name="cpu_msg",
)
