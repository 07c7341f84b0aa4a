"""Basis Point Set encoding of object geometry (Prokudin et al., ICCV 2019).

ContactDM conditions on the object shape the way CHOIS does: a fixed set of
1024 basis points, drawn uniformly in a ball of radius 1 m, and for each basis
point the vector to its nearest object point (CHOIS's ``'deltas'`` feature),
flattened to 3072 numbers and compressed by an MLP.

Frame and unit: basis and object points are in metres, in the **object
canonical frame** (:meth:`genhoi_core.geometry.mesh.ObjectMesh.canonicalised`:
origin at the object's centroid, axes of the mesh file), so the code of an
object does not depend on where it stands in the scene. A 1 m radius covers
every object up to 2 m across; points of a bigger object outside the ball are
still found as nearest neighbours, only less densely probed. Pass ``center`` to
place the basis elsewhere (CHOIS centres it at the object's position).

The basis must be identical at training and at inference: :func:`make_basis`
is a pure function of its arguments (its own seeded generator), and
:func:`default_basis` / ``DEFAULT_BASIS`` is the one genhoi uses everywhere.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch
from torch import Tensor

from genhoi_core.errors import GenHOIError
from genhoi_core.geometry.pointops import index_points, knn

__all__ = [
    "DEFAULT_BASIS_RADIUS_M",
    "DEFAULT_BASIS_SEED",
    "DEFAULT_NUM_BASIS_POINTS",
    "bps_distances",
    "bps_encode",
    "default_basis",
    "make_basis",
]

DEFAULT_NUM_BASIS_POINTS = 1024  # basis points, as in CHOIS / GenHOI
DEFAULT_BASIS_RADIUS_M = 1.0  # metres, radius of the ball the basis fills (CHOIS: 1.0)
DEFAULT_BASIS_SEED = 0  # seed of the one shared basis; changing it invalidates checkpoints


def make_basis(num_points: int = DEFAULT_NUM_BASIS_POINTS, *, radius: float = DEFAULT_BASIS_RADIUS_M,
               seed: int = DEFAULT_BASIS_SEED) -> np.ndarray:
    """``(num_points, 3)`` float64 points uniform in the ball of ``radius`` metres.

    Direction from a normalised Gaussian, radius ``radius * u**(1/3)`` (the cube
    root makes the density uniform in volume), as in the reference ``bps``
    package. Deterministic: it uses only its own generator seeded by ``seed``.
    """
    if isinstance(num_points, bool) or not isinstance(num_points, (int, np.integer)) or num_points < 1:
        raise GenHOIError(f"num_points must be a positive int, got {num_points!r}")
    if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not (0.0 < radius < float("inf")):
        raise GenHOIError(f"radius must be a finite positive number of metres, got {radius!r}")
    rng = np.random.default_rng(seed)
    directions = rng.standard_normal((int(num_points), 3))
    norms = np.linalg.norm(directions, axis=1, keepdims=True)
    # A zero Gaussian draw has probability 0 but would divide by zero; redraw it as +x.
    directions = np.where(norms > 0, directions / np.where(norms > 0, norms, 1.0), [1.0, 0.0, 0.0])
    radii = float(radius) * rng.random((int(num_points), 1)) ** (1.0 / 3.0)
    return directions * radii


@functools.lru_cache(maxsize=1)
def default_basis() -> np.ndarray:
    """The shared read-only basis: ``make_basis(1024, radius=1.0, seed=0)``."""
    basis = make_basis()
    basis.flags.writeable = False
    return basis


def __getattr__(name: str) -> Any:
    # DEFAULT_BASIS is computed on first access (PEP 562), not at import.
    if name == "DEFAULT_BASIS":
        return default_basis()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def bps_encode(object_points: Any, basis: Any = None, *, center: Any = None) -> Tensor:
    """BPS deltas: for every basis point, the vector to its nearest object point.

    Args:
        object_points: ``(B, N, 3)`` or ``(N, 3)`` object points (tensor or numpy),
            metres, object canonical frame.
        basis: ``(K, 3)`` basis points (default :func:`default_basis`).
        center: optional ``(B, 3)`` or ``(3,)`` position of the basis centre in
            the points' frame (default: the origin).

    Returns:
        ``(B, K, 3)`` (or ``(K, 3)`` for unbatched input) tensor of
        ``nearest_object_point - basis_point``, in the dtype and on the device of
        the points (numpy input -> float64). Differentiable w.r.t. the points.
    """
    points, basis_b, unbatched = _prepare(object_points, basis, center)
    _, idx = knn(basis_b, points, 1)
    deltas = index_points(points, idx[..., 0]) - basis_b
    return deltas[0] if unbatched else deltas


def bps_distances(object_points: Any, basis: Any = None, *, center: Any = None) -> Tensor:
    """Distance-only BPS: ``(B, K)`` (or ``(K,)``) distance from every basis point to
    its nearest object point, metres. Same arguments as :func:`bps_encode`."""
    points, basis_b, unbatched = _prepare(object_points, basis, center)
    _, idx = knn(basis_b, points, 1)
    # The norm of the delta (not sqrt of knn's dist2) has a finite gradient at 0.
    dist = torch.linalg.vector_norm(index_points(points, idx[..., 0]) - basis_b, dim=-1)
    return dist[0] if unbatched else dist


def _prepare(object_points: Any, basis: Any, center: Any) -> tuple[Tensor, Tensor, bool]:
    """Returns ``(points (B, N, 3), basis (B, K, 3) incl. center, unbatched)``."""
    if isinstance(object_points, Tensor):
        if not object_points.is_floating_point():
            raise GenHOIError(f"object_points must be a floating point tensor, got {object_points.dtype}")
        points = object_points
    else:
        points = torch.from_numpy(np.array(object_points, dtype=np.float64))
    shape = list(points.shape)
    unbatched = points.dim() == 2
    if unbatched:
        points = points.unsqueeze(0)
    if points.dim() != 3 or points.shape[-1] != 3 or points.shape[1] == 0:
        raise GenHOIError(f"object_points must have shape (B, N>=1, 3) or (N>=1, 3), got {shape}")
    if not bool(torch.isfinite(points.detach()).all()):
        raise GenHOIError("object_points must be finite (no NaN/inf) for BPS encoding")

    basis = default_basis() if basis is None else basis
    basis_t = basis if isinstance(basis, Tensor) else torch.from_numpy(np.array(basis, dtype=np.float64))
    if basis_t.dim() != 2 or basis_t.shape[1] != 3 or len(basis_t) == 0:
        raise GenHOIError(f"basis must have shape (K>=1, 3), got {list(basis_t.shape)}")
    basis_t = basis_t.to(device=points.device, dtype=points.dtype)
    batch = points.shape[0]
    basis_b = basis_t.unsqueeze(0).expand(batch, -1, -1)
    if center is not None:
        center_t = center if isinstance(center, Tensor) else torch.from_numpy(np.array(center, dtype=np.float64))
        center_t = center_t.to(device=points.device, dtype=points.dtype)
        if center_t.shape == (3,):
            center_t = center_t.expand(batch, 3)
        if center_t.shape != (batch, 3):
            raise GenHOIError(f"center must have shape (3,) or (B={batch}, 3), got {list(center_t.shape)}")
        basis_b = basis_b + center_t.unsqueeze(1)
    return points, basis_b.contiguous(), unbatched
