"""Exact distances and signed distances from points to a triangle mesh, in torch.

Pure torch (CPU or CUDA, device and dtype follow ``points``), so the same code
serves the metrics (P_hand penetration, contact distance) and the differentiable
reconstruction guidance:

* :func:`closest_points_on_mesh` -- exact closest surface point, its distance and
  face, by Ericson's Voronoi-region point-triangle test (Real-Time Collision
  Detection, 2005, §5.1.5) against every face;
* :func:`winding_number` -- generalised winding number (Jacobson et al. 2013),
  each triangle's solid angle by Van Oosterom & Strackee (1983);
* :func:`signed_distance` -- distance with a negative sign inside.

The search is brute force over all faces, chunked over the points so that the
point x face temporaries of one chunk stay under :data:`MAX_CHUNK_BYTES` (64 MiB;
:data:`CPU_CHUNK_BYTES`, 4 MiB, on CPU). That is
exact and has no acceleration structure to build, which suits the object meshes
of genhoi (<= 200k faces, usually a few thousand) and batches of up to ~1e4
query points.

Gradients: distances are differentiable w.r.t. ``points`` and ``vertices``. The
closest face is chosen without autograd, then the closest point on that one face
is recomputed with autograd, so backward costs O(P) memory, not O(P x F). The
inside/outside sign is piecewise constant and carries no gradient.

Inputs may be torch tensors or numpy arrays; numpy is converted to float64
tensors. ``points`` may have any leading shape ``(..., 3)``; outputs keep it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor

from genhoi_core.errors import GenHOIError

__all__ = [
    "INSIDE_WINDING_THRESHOLD",
    "CPU_CHUNK_BYTES",
    "MAX_CHUNK_BYTES",
    "closest_points_on_mesh",
    "signed_distance",
    "winding_number",
]

MAX_CHUNK_BYTES = 64 * 2**20  # bytes, bound on the point x face temporaries of one chunk
# On CPU a smaller chunk keeps the temporaries in cache: measured 3-5x faster than
# 64 MiB for a 1280-face sphere on the 2-core dev box (bytes).
CPU_CHUNK_BYTES = 4 * 2**20
# Scalar temporaries alive per point-face pair in the region test (counted
# generously: differences, six dot products, three region determinants, the
# (v, w) weights with their torch.where copies, the residual and its norm).
_CLOSEST_TEMPS_PER_PAIR = 32
# The same for the solid-angle sum (three corner vectors, a cross product, three
# norms, three dot products, numerator, denominator, angle).
_WINDING_TEMPS_PER_PAIR = 24
# |winding number| above this counts as inside. Taking the absolute value makes an
# inside-out (inward-facing) mesh give the same sign as a correctly oriented one.
INSIDE_WINDING_THRESHOLD = 0.5


def closest_points_on_mesh(points: Any, vertices: Any, faces: Any) -> tuple[Tensor, Tensor, Tensor]:
    """Exact closest point on a triangle mesh for every query point.

    Args:
        points: ``(..., 3)`` query points (``(P, 3)`` typically), metres.
        vertices: ``(V, 3)`` mesh vertices, same frame and unit.
        faces: ``(F, 3)`` integer vertex indices.

    Returns:
        ``(closest (..., 3), dist (...), face_idx (...) long)``: the closest
        surface point, the Euclidean distance to it (unsigned), and the face it
        lies on (ties, e.g. on a shared edge: the lowest face index).
    """
    pts, verts, tris, lead = _prepare(points, vertices, faces)
    a, b, c = (verts[tris[:, i]] for i in range(3))  # each (F, 3)
    with torch.no_grad():
        a0 = _split(a.detach())
        ab0 = _split((b - a).detach())
        ac0 = _split((c - a).detach())
        consts = _face_constants(ab0, ac0)
        chunk = _chunk_rows(len(tris), pts, _CLOSEST_TEMPS_PER_PAIR)
        best = []
        for start in range(0, len(pts), chunk):
            p = _split(pts[start:start + chunk].detach().unsqueeze(1))  # 3 x (c, 1)
            ap = _sub(p, a0)  # 3 x (c, F)
            d1, d2 = _dot(ab0, ap), _dot(ac0, ap)
            v, w = _region_weights(d1, d2, consts)
            # |ap - v ab - w ac|^2 expanded: only dot products already at hand.
            # Its rounding error scales with |ap|^2, i.e. with the distance to the
            # face's corner, so the choice among nearby faces stays accurate; the
            # returned distance is recomputed exactly below.
            aa, ab_ac, cc = consts
            dist2 = _dot(ap, ap) - 2.0 * (v * d1 + w * d2) + v * (v * aa + 2.0 * w * ab_ac) + w * w * cc
            best.append(dist2.argmin(dim=1))
        face_idx = torch.cat(best) if best else torch.zeros(0, dtype=torch.long, device=pts.device)
    # Recompute on the chosen faces only, with autograd: O(P) backward memory.
    fa, fb, fc = a[face_idx], b[face_idx], c[face_idx]
    ab, ac = fb - fa, fc - fa
    ab_s, ac_s = _split(ab), _split(ac)
    ap_s = _split(pts - fa)
    v, w = _region_weights(_dot(ab_s, ap_s), _dot(ac_s, ap_s), _face_constants(ab_s, ac_s))
    closest = fa + v.unsqueeze(-1) * ab + w.unsqueeze(-1) * ac
    dist = torch.linalg.vector_norm(pts - closest, dim=-1)
    return closest.reshape(*lead, 3), dist.reshape(lead), face_idx.reshape(lead)


def winding_number(points: Any, vertices: Any, faces: Any) -> Tensor:
    """Generalised winding number ``(...)`` of the mesh at every query point.

    ``w(p) = sum_f Omega_f(p) / (4 pi)`` with the signed solid angle of each
    triangle from Van Oosterom & Strackee:
    ``tan(Omega/2) = a.(b x c) / (|a||b||c| + (a.b)|c| + (a.c)|b| + (b.c)|a|)``
    where ``a, b, c`` are the corners relative to ``p``. For a closed mesh with
    outward (counter-clockwise seen from outside) faces, ``w = 1`` inside and
    ``0`` outside; for open or self-intersecting meshes it degrades smoothly
    (Jacobson et al. 2013). No gradient (use it for classification).
    """
    pts, verts, tris, lead = _prepare(points, vertices, faces)
    with torch.no_grad():
        a, b, c = (_split(verts[tris[:, i]].detach()) for i in range(3))
        chunk = _chunk_rows(len(tris), pts, _WINDING_TEMPS_PER_PAIR)
        parts = []
        for start in range(0, len(pts), chunk):
            p = _split(pts[start:start + chunk].detach().unsqueeze(1))  # 3 x (c, 1)
            ra, rb, rc = _sub(a, p), _sub(b, p), _sub(c, p)  # 3 x (c, F) each
            la, lb, lc = (_dot(r, r).sqrt() for r in (ra, rb, rc))
            numerator = _dot(ra, _cross(rb, rc))
            denominator = la * lb * lc + _dot(ra, rb) * lc + _dot(ra, rc) * lb + _dot(rb, rc) * la
            solid_angle = 2.0 * torch.atan2(numerator, denominator)
            parts.append(solid_angle.sum(dim=1) / (4.0 * math.pi))
        total = torch.cat(parts) if parts else torch.zeros(0, dtype=pts.dtype, device=pts.device)
    return total.reshape(lead)


def signed_distance(points: Any, vertices: Any, faces: Any) -> Tensor:
    """Signed distance ``(...)`` of each point to the mesh, metres, negative inside.

    Magnitude: the exact distance of :func:`closest_points_on_mesh`
    (differentiable). Sign: inside iff ``|winding_number| > 0.5``, which is
    robust to small holes and, thanks to the absolute value, to inverted
    meshes. The winding number is only evaluated for points inside the mesh's
    axis-aligned bounding box; points outside it are outside (exact for closed
    meshes, whose winding number is 0 outside their convex hull). A point on
    the surface gets distance ~0 whichever side it is classed on.
    """
    pts, verts, tris, lead = _prepare(points, vertices, faces)
    _, dist, _ = closest_points_on_mesh(pts, verts, tris)
    with torch.no_grad():
        used = verts[tris.reshape(-1)].detach()
        lo, hi = used.min(dim=0).values, used.max(dim=0).values
        in_box = ((pts.detach() >= lo) & (pts.detach() <= hi)).all(dim=-1)
        inside = torch.zeros_like(in_box)
        if bool(in_box.any()):
            inside[in_box] = winding_number(pts[in_box], verts, tris).abs() > INSIDE_WINDING_THRESHOLD
    return torch.where(inside, -dist, dist).reshape(lead)


# ---------------------------------------------------------------------- internals


def _prepare(points: Any, vertices: Any, faces: Any) -> tuple[Tensor, Tensor, Tensor, tuple[int, ...]]:
    """Validates and converts inputs; returns ``(points (P, 3), vertices, faces, lead_shape)``."""
    if isinstance(points, Tensor):
        if not points.is_floating_point():
            raise GenHOIError(f"points must be a floating point tensor, got {points.dtype}")
        pts = points
    else:
        pts = torch.from_numpy(np.array(points, dtype=np.float64))  # a copy: inputs may be read-only
    if pts.dim() < 1 or pts.shape[-1] != 3:
        raise GenHOIError(f"points must have shape (..., 3), got {list(pts.shape)}")
    lead = tuple(pts.shape[:-1])
    pts = pts.reshape(-1, 3)

    if isinstance(vertices, Tensor):
        verts = vertices.to(device=pts.device, dtype=pts.dtype)
    else:
        verts = torch.from_numpy(np.array(vertices, dtype=np.float64)).to(device=pts.device, dtype=pts.dtype)
    if verts.dim() != 2 or verts.shape[1] != 3 or len(verts) == 0:
        raise GenHOIError(f"vertices must have shape (V>=1, 3), got {list(verts.shape)}")

    tris = faces if isinstance(faces, Tensor) else torch.from_numpy(np.array(faces))
    if tris.dim() != 2 or tris.shape[1] != 3 or len(tris) == 0:
        raise GenHOIError(f"faces must have shape (F>=1, 3), got {list(tris.shape)}")
    if tris.is_floating_point() or tris.dtype == torch.bool:
        raise GenHOIError(f"faces must be integer vertex indices, got {tris.dtype}")
    tris = tris.to(device=pts.device, dtype=torch.long)
    if int(tris.min()) < 0 or int(tris.max()) >= len(verts):
        raise GenHOIError(f"face indices must be in [0, {len(verts)}), got [{int(tris.min())}, {int(tris.max())}]")
    return pts, verts, tris, lead


def _chunk_rows(num_faces: int, like: Tensor, temps_per_pair: int) -> int:
    """Query points per chunk so that chunk x faces x temporaries fits the byte budget."""
    budget = CPU_CHUNK_BYTES if like.device.type == "cpu" else MAX_CHUNK_BYTES
    return max(1, budget // (num_faces * temps_per_pair * like.element_size()))


def _face_constants(ab: tuple[Tensor, ...], ac: tuple[Tensor, ...]) -> tuple[Tensor, Tensor, Tensor]:
    """Per-face dot products ``(ab.ab, ab.ac, ac.ac)`` reused by every query point."""
    return _dot(ab, ab), _dot(ab, ac), _dot(ac, ac)


def _safe_div(numerator: Tensor, denominator: Tensor) -> Tensor:
    # Divisions in branches that torch.where discards may be 0/0; dividing by 1
    # there keeps NaN out of both the forward values and the backward pass.
    return numerator / torch.where(denominator == 0, torch.ones_like(denominator), denominator)


def _split(x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    # Structure of arrays: torch reduces a trailing axis of size 3 several times
    # slower than it adds three contiguous component tensors.
    return x[..., 0].contiguous(), x[..., 1].contiguous(), x[..., 2].contiguous()


def _sub(u: tuple[Tensor, ...], v: tuple[Tensor, ...]) -> tuple[Tensor, Tensor, Tensor]:
    return u[0] - v[0], u[1] - v[1], u[2] - v[2]


def _dot(u: tuple[Tensor, ...], v: tuple[Tensor, ...]) -> Tensor:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _cross(u: tuple[Tensor, ...], v: tuple[Tensor, ...]) -> tuple[Tensor, Tensor, Tensor]:
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def _region_weights(d1: Tensor, d2: Tensor, consts: tuple[Tensor, Tensor, Tensor]) -> tuple[Tensor, Tensor]:
    """Ericson's ClosestPtPointTriangle, vectorised: the closest point is ``a + v ab + w ac``.

    Inputs are ``d1 = ab.(p - a)``, ``d2 = ac.(p - a)`` and the per-face constants
    ``(ab.ab, ab.ac, ac.ac)``, broadcast together. Ericson tests the Voronoi
    regions in the order A, B, AB, C, AC, BC, interior and returns at the first
    hit; here every region's weights are computed and applied with torch.where
    from the last region to the first, so the earliest matching region wins,
    exactly as in the scalar code.
    """
    aa, ab_ac, cc = consts
    # Ericson's other dot products, from bp = ap - ab and cp = ap - ac.
    d3 = d1 - aa  # ab . (p - b)
    d4 = d2 - ab_ac  # ac . (p - b)
    d5 = d1 - ab_ac  # ab . (p - c)
    d6 = d2 - cc  # ac . (p - c)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    zero, one = torch.zeros_like(d1), torch.ones_like(d1)

    # Interior: barycentric (u, v, w) = (va, vb, vc) / (va + vb + vc).
    denom = va + vb + vc
    v = _safe_div(vb, denom)
    w = _safe_div(vc, denom)
    # Edge BC: p projects onto b + t (c - b), i.e. v = 1 - t, w = t.
    d43, d56 = d4 - d3, d5 - d6
    on_bc = (va <= 0) & (d43 >= 0) & (d56 >= 0)
    t = _safe_div(d43, d43 + d56).clamp(0.0, 1.0)
    v, w = torch.where(on_bc, 1.0 - t, v), torch.where(on_bc, t, w)
    # Edge AC.
    on_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    t = _safe_div(d2, d2 - d6).clamp(0.0, 1.0)
    v, w = torch.where(on_ac, zero, v), torch.where(on_ac, t, w)
    # Vertex C.
    at_c = (d6 >= 0) & (d5 <= d6)
    v, w = torch.where(at_c, zero, v), torch.where(at_c, one, w)
    # Edge AB.
    on_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    t = _safe_div(d1, d1 - d3).clamp(0.0, 1.0)
    v, w = torch.where(on_ab, t, v), torch.where(on_ab, zero, w)
    # Vertex B.
    at_b = (d3 >= 0) & (d4 <= d3)
    v, w = torch.where(at_b, one, v), torch.where(at_b, zero, w)
    # Vertex A.
    at_a = (d1 <= 0) & (d2 <= 0)
    return torch.where(at_a, zero, v), torch.where(at_a, zero, w)
