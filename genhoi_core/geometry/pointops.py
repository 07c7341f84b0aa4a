"""Batched point-cloud operations in pure torch (CPU and CUDA, device follows inputs).

These are the sampling/grouping primitives of PointNet++ and of the GenHOI data
pipeline (object FPS, human-near-object KNN):

* :func:`farthest_point_sample` -- iterative farthest point sampling (FPS);
* :func:`index_points`          -- batched gather ``points[b, idx[b, ...]]``;
* :func:`knn`                   -- k nearest neighbours, sorted ascending;
* :func:`ball_query`            -- PointNet++ radius grouping.

Conventions: point clouds are channel-last ``[B, N, 3]`` tensors (feature tensors
``[B, N, C]``); indices are ``torch.long``. None of these functions is
differentiable with respect to the *indices* they return (they are integer), but
:func:`index_points` is differentiable with respect to ``points`` and the distances
returned by :func:`knn` are differentiable with respect to both inputs.

Bad shapes, dtypes or sizes raise :class:`genhoi_core.errors.GenHOIError` (a
``ValueError``) whose message names the expected shape.
"""

from __future__ import annotations

import torch
from torch import Tensor

from genhoi_core.errors import GenHOIError

__all__ = [
    "farthest_point_sample",
    "index_points",
    "knn",
    "ball_query",
    "square_distance",
]

# Upper bound on the number of elements of one [B, chunk, N] distance block that
# knn / ball_query materialise at once (2**25 float32 = 128 MiB).
_MAX_BLOCK_ELEMENTS = 1 << 25


def _check_cloud(name: str, x: object, *, channels: int | None = 3) -> Tensor:
    if not isinstance(x, Tensor):
        raise GenHOIError(f"{name} must be a torch.Tensor of shape [B, N, 3], got {type(x).__name__}")
    expected = "[B, N, 3]" if channels == 3 else "[B, N, C]"
    if x.dim() != 3 or (channels is not None and x.shape[-1] != channels):
        raise GenHOIError(f"{name} must have shape {expected}, got {list(x.shape)}")
    if not x.is_floating_point():
        raise GenHOIError(f"{name} must be a floating point tensor, got {x.dtype}")
    return x


def _check_same_batch(a_name: str, a: Tensor, b_name: str, b: Tensor) -> None:
    if a.shape[0] != b.shape[0]:
        raise GenHOIError(
            f"{a_name} and {b_name} must have the same batch size B, got {a.shape[0]} and {b.shape[0]}"
        )
    if a.device != b.device:
        raise GenHOIError(f"{a_name} and {b_name} must be on the same device, got {a.device} and {b.device}")


def square_distance(a: Tensor, b: Tensor) -> Tensor:
    """Pairwise squared distances ``[B, M, N]`` between ``a [B, M, 3]`` and ``b [B, N, 3]``.

    Uses ``|a|^2 + |b|^2 - 2 a.b`` (one batched matmul), clamped at 0. Its absolute
    error is about ``eps_float * |x|^2``, i.e. ~1e-7 m^2 for unit-scale float32
    clouds; :func:`knn` recomputes the returned distances exactly.
    """
    aa = (a * a).sum(-1, keepdim=True)  # [B, M, 1]
    bb = (b * b).sum(-1).unsqueeze(-2)  # [B, 1, N]
    return torch.baddbmm(aa + bb, a, b.transpose(1, 2), alpha=-2.0).clamp_min_(0.0)


def _chunk_size(batch: int, n: int, max_elements: int) -> int:
    return max(1, max_elements // max(1, batch * n))


# Measured on this project's 2-core CPU box (torch 2.13 CPU, float32):
#   B=32, N=4096, S=512  ->  ~0.11 s
#   B=32, N=1500, S=256  ->  ~0.026 s
#   B=1,  N=1500, S=500  ->  ~0.013 s   (per-iteration overhead dominates)
# Single-threaded (torch.set_num_threads(1)) the first case takes ~0.3 s. On an
# oversubscribed CPU (more busy threads than cores, e.g. parallel test runs) torch's
# intra-op thread pool makes this loop of small ops up to ~10x slower than that;
# use one intra-op thread in such settings.
# The cost is S iterations of one [B, N] distance update + argmax.
def farthest_point_sample(
    points: Tensor,
    num_samples: int,
    *,
    start_index: Tensor | None = None,
) -> Tensor:
    """Farthest point sampling: ``points [B, N, 3] -> LongTensor [B, num_samples]``.

    Greedy FPS as the reference PointNet++ CUDA op: the first sample is
    ``start_index`` (default 0 for every batch element, so the result is
    deterministic), each next sample is the point whose distance to the already
    chosen set is largest (ties: lowest index). Vectorised over the batch: one
    Python loop over the ``num_samples`` iterations, keeping a running ``[B, N]``
    min-distance tensor. Speed on the 2-core CPU dev box: B=32, N=4096, S=512 in
    ~0.11 s (see the comment above the function for more sizes).

    Returned indices are always distinct (``num_samples <= N`` is required):
    already chosen points are excluded even when the cloud has duplicate points,
    in which case the remaining duplicates are taken in index order.

    Args:
        points: ``[B, N, 3]`` float tensor, finite.
        num_samples: number of samples ``S``, ``1 <= S <= N``.
        start_index: optional ``LongTensor [B]`` of first indices in ``[0, N)``.
    """
    _check_cloud("points", points)
    batch, n, _ = points.shape
    if isinstance(num_samples, bool) or not isinstance(num_samples, int):
        raise GenHOIError(f"num_samples must be an int, got {type(num_samples).__name__}")
    if not 1 <= num_samples <= n:
        raise GenHOIError(f"num_samples must be in [1, N={n}] for points of shape {list(points.shape)}, got {num_samples}")
    device = points.device
    if start_index is None:
        farthest = torch.zeros(batch, dtype=torch.long, device=device)
    else:
        if not isinstance(start_index, Tensor) or start_index.shape != (batch,):
            shape = list(start_index.shape) if isinstance(start_index, Tensor) else type(start_index).__name__
            raise GenHOIError(f"start_index must be a LongTensor of shape [B={batch}], got {shape}")
        if start_index.dtype != torch.long:
            raise GenHOIError(f"start_index must have dtype torch.long, got {start_index.dtype}")
        if batch and (int(start_index.min()) < 0 or int(start_index.max()) >= n):
            raise GenHOIError(f"start_index values must be in [0, N={n})")
        farthest = start_index.to(device)

    with torch.no_grad():
        pts = points.detach()
        if not bool(torch.isfinite(pts).all()):
            raise GenHOIError("points must be finite (no NaN/inf) for farthest_point_sample")
        out = torch.empty(batch, num_samples, dtype=torch.long, device=device)
        # Coordinate planes [B, N] and preallocated buffers: the in-place three-term
        # update is ~3x faster on CPU than ((pts - c) ** 2).sum(-1), bit-identical.
        x, y, z = (pts[..., j].contiguous() for j in range(3))
        min_d2 = torch.full((batch, n), float("inf"), dtype=pts.dtype, device=device)
        d2 = torch.empty_like(min_d2)
        tmp = torch.empty_like(min_d2)
        batch_idx = torch.arange(batch, device=device)
        for i in range(num_samples):
            out[:, i] = farthest
            c = pts[batch_idx, farthest]  # [B, 3]
            torch.sub(x, c[:, 0:1], out=d2)
            d2.mul_(d2)
            torch.sub(y, c[:, 1:2], out=tmp)
            d2.addcmul_(tmp, tmp)
            torch.sub(z, c[:, 2:3], out=tmp)
            d2.addcmul_(tmp, tmp)
            torch.minimum(min_d2, d2, out=min_d2)
            # Chosen points get -1 so that they are never picked again, even when
            # duplicates make their distance tie with unchosen points at 0.
            min_d2[batch_idx, farthest] = -1.0
            farthest = min_d2.argmax(-1)
    return out


def index_points(points: Tensor, idx: Tensor) -> Tensor:
    """Batched gather: ``points [B, N, C]``, ``idx LongTensor [B, ...] -> [B, ..., C]``.

    ``out[b, i, j, ...] = points[b, idx[b, i, j, ...]]``. Differentiable w.r.t.
    ``points``. Out-of-range indices raise (a RuntimeError on CPU; a CUDA
    device-side assertion), they are not range-checked here to avoid a device sync.
    """
    _check_cloud("points", points, channels=None)
    if not isinstance(idx, Tensor) or idx.dim() < 1:
        raise GenHOIError("idx must be a LongTensor of shape [B, ...]")
    if idx.dtype not in (torch.long, torch.int32, torch.int64):
        raise GenHOIError(f"idx must be an integer (long) tensor of shape [B, ...], got {idx.dtype}")
    _check_same_batch("points", points, "idx", idx)
    batch, _, channels = points.shape
    flat = idx.reshape(batch, -1).long()
    gathered = torch.gather(points, 1, flat.unsqueeze(-1).expand(-1, -1, channels))
    return gathered.reshape(*idx.shape, channels)


def knn(query: Tensor, points: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """k nearest neighbours of every query point among ``points``.

    Args:
        query: ``[B, M, 3]``.
        points: ``[B, N, 3]``.
        k: ``1 <= k <= N``.

    Returns:
        ``(dist2 [B, M, k], idx LongTensor [B, M, k])``, sorted by ascending squared
        distance. ``dist2`` is recomputed exactly from the selected points (so it is
        differentiable w.r.t. both inputs and free of the cancellation error of the
        matmul form used for the search). Memory is bounded by processing the query
        points in chunks.
    """
    _check_cloud("query", query)
    _check_cloud("points", points)
    _check_same_batch("query", query, "points", points)
    batch, m, _ = query.shape
    n = points.shape[1]
    if isinstance(k, bool) or not isinstance(k, int):
        raise GenHOIError(f"k must be an int, got {type(k).__name__}")
    if not 1 <= k <= n:
        raise GenHOIError(f"k must be in [1, N={n}] for points of shape {list(points.shape)}, got {k}")
    qd, pd = query.detach(), points.detach()
    chunk = _chunk_size(batch, n, _MAX_BLOCK_ELEMENTS)
    idx_parts = []
    with torch.no_grad():
        for s in range(0, m, chunk):
            d2 = square_distance(qd[:, s : s + chunk], pd)
            idx_parts.append(d2.topk(k, dim=-1, largest=False, sorted=True).indices)
    idx = torch.cat(idx_parts, dim=1) if idx_parts else torch.empty(batch, 0, k, dtype=torch.long, device=query.device)
    neighbours = index_points(points, idx)  # [B, M, k, 3]
    dist2 = ((neighbours - query.unsqueeze(2)) ** 2).sum(-1)
    # Re-sort on the exact distances (the matmul-form search can swap near ties).
    dist2, order = dist2.sort(dim=-1)
    idx = idx.gather(-1, order)
    return dist2, idx


def ball_query(points: Tensor, centroids: Tensor, *, radius: float, num_samples: int) -> Tensor:
    """PointNet++ radius grouping: ``LongTensor [B, S, num_samples]``.

    For every centroid ``centroids[b, s]`` returns the indices of the first
    ``num_samples`` points (in index order) of ``points[b]`` with squared distance
    ``< radius**2``; missing slots are padded with the first found index, as in the
    reference PointNet++ op. A centroid taken from ``points`` (e.g. by FPS) always
    finds itself. Difference from the reference op: when a centroid has *no* point
    within the radius, all slots hold its nearest point (the CUDA op leaves 0
    there, an unrelated point).

    Args:
        points: ``[B, N, 3]``.
        centroids: ``[B, S, 3]``.
        radius: ball radius (> 0, same unit as the points, metres in genhoi).
        num_samples: slots per centroid (>= 1; may exceed N, then padded).
    """
    _check_cloud("points", points)
    _check_cloud("centroids", centroids)
    _check_same_batch("points", points, "centroids", centroids)
    if not isinstance(radius, (int, float)) or isinstance(radius, bool) or not radius > 0:
        raise GenHOIError(f"radius must be a positive float, got {radius!r}")
    if isinstance(num_samples, bool) or not isinstance(num_samples, int) or num_samples < 1:
        raise GenHOIError(f"num_samples must be a positive int, got {num_samples!r}")
    batch, n, _ = points.shape
    s_total = centroids.shape[1]
    if n == 0:
        raise GenHOIError("points must have at least one point (shape [B, N>=1, 3])")
    k = min(num_samples, n)
    r2 = float(radius) ** 2
    pd, cd = points.detach(), centroids.detach()
    chunk = _chunk_size(batch, n, _MAX_BLOCK_ELEMENTS)
    parts = []
    with torch.no_grad():
        arange = torch.arange(n, device=points.device)
        for s in range(0, s_total, chunk):
            d2 = square_distance(cd[:, s : s + chunk], pd)  # [B, c, N]
            key = torch.where(d2 < r2, arange, n)  # index if inside the ball, else N
            first_k = key.topk(k, dim=-1, largest=False, sorted=True).values  # [B, c, k]
            first = first_k[..., :1]
            nearest = d2.argmin(-1, keepdim=True)
            first = torch.where(first == n, nearest, first)
            parts.append(torch.where(first_k == n, first, first_k))
        if not parts:
            return torch.empty(batch, 0, num_samples, dtype=torch.long, device=points.device)
        idx = torch.cat(parts, dim=1)
        if num_samples > k:
            idx = torch.cat([idx, idx[..., :1].expand(-1, -1, num_samples - k)], dim=-1)
    return idx
