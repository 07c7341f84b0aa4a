"""Neural-network building blocks shared by the GenHOI models (pure torch)."""

from genhoi_core.nn.kabsch import apply_rigid, kabsch
from genhoi_core.nn.pointnet2 import (
    NORMS,
    PAPER_MSG,
    SMALL_MSG,
    MSGLayerSpec,
    PointNet2Config,
    PointNet2Encoder,
    SetAbstraction,
    SetAbstractionMSG,
    SharedMLP,
)

__all__ = [
    "kabsch",
    "apply_rigid",
    "NORMS",
    "PAPER_MSG",
    "SMALL_MSG",
    "MSGLayerSpec",
    "PointNet2Config",
    "PointNet2Encoder",
    "SetAbstraction",
    "SetAbstractionMSG",
    "SharedMLP",
]
