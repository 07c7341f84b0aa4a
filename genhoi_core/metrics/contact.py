"""Hand-object contact and hand penetration metrics (CHOIS/OMOMO definitions).

Geometry only: a frame is "in contact" when a hand joint (``left_hand`` or
``right_hand``, joints 22/23) is within :data:`CONTACT_THRESHOLD_M` of the object
surface posed for that frame, or inside the object. The contact probabilities a
model predicts (``HOISequence.contacts``) are NOT used by the contact scores; they
are only compared with the geometry by :func:`label_agreement`.

All geometry is evaluated in the object's canonical frame: query points are
mapped with ``p_c = R^T (p - t)`` (``R = object_rot`` canonical->world,
``t = object_pos``) instead of posing the mesh per frame. The signed distances
are those of :mod:`genhoi_core.geometry.sdf` (exact distance to the surface,
inside iff ``|winding number| > 0.5``), computed faster but with the same values:

* points outside the object's bounding box / convex hull are outside (P_hand)
  and points farther than the threshold from the bounding box are not in
  contact, without any query;
* a convex closed mesh is its hull: inside-ness and depth come from the hull
  planes;
* otherwise :func:`~genhoi_core.geometry.sdf.closest_points_on_mesh` runs on the
  faces that can hold the closest point (pruned by an upper bound on the
  distance), and the sign of a closed mesh is the signed count of ray
  crossings, equal to its (integer) winding number; rays that graze an edge,
  and every point of an open mesh, use the sdf module's winding number.

Units: distances in metres inside, every function that returns a length says
its unit in its name (``_m`` / ``_cm``); ratios are unitless in [0, 1].
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import torch

from genhoi_core import skeleton
from genhoi_core.errors import GenHOIError

__all__ = [
    "CONTACT_THRESHOLD_M",
    "LABEL_THRESHOLD",
    "ContactCounts",
    "contact_counts",
    "contact_fraction",
    "frame_contact",
    "hand_contact",
    "hand_joint_signed_distance_m",
    "label_agreement",
    "p_hand_cm",
    "penetration_depth_m",
    "points_to_object_frame",
]

CONTACT_THRESHOLD_M = 0.05  # metres; CHOIS `contact_threh` for 24-joint skeletons (hand joints)
LABEL_THRESHOLD = 0.5  # predicted contact probability above which a label counts as "contact"
_CULL_PAD_M = 1e-6  # metres; keeps points lying exactly on a hull / box face in the exact test
_INDEX_CACHE_SIZE = 64  # meshes whose culling data are kept (keyed by sha256)
# A closed mesh whose volume is within this fraction of its convex hull's is convex:
# its solid is the hull, so inside-ness and depth follow from the hull planes alone.
_CONVEX_VOLUME_RTOL = 1e-9
# Inside test of closed meshes: signed crossings of a ray from the point along a
# fixed direction that no axis-aligned or symmetric mesh lines up with; a crossing
# closer than this (metres) to a projected edge, or to the point, is ambiguous and
# that point falls back to the sdf module's winding number.
_RAY_DIRECTION = np.array([0.5773, 0.6158, 0.5363]) / np.linalg.norm([0.5773, 0.6158, 0.5363])
_RAY_EPS_M = 1e-9
_MAX_GRID_CELLS_PER_AXIS = 128  # resolution bound of the 2-D face grid of the ray test
_MAX_GRID_PAIRS = 2_000_000  # (face, cell) candidates the grid build may examine
_GRID_CHUNK = 250_000  # (face, cell) candidates examined at once
# Surface samples (plus the vertices) whose nearest one bounds a point's distance to the surface.
_NUM_BOUND_SAMPLES = 20_000
_GROUP_CELL_M = 0.04  # metres; side of the cubes that group query points for face pruning
_index_cache: "OrderedDict[str, _MeshIndex]" = OrderedDict()
_index_lock = threading.Lock()


# ---------------------------------------------------------------------- frames


def points_to_object_frame(points_world, object_pos, object_rot) -> np.ndarray:
    """World points ``(T, N, 3)`` -> the object's canonical frame, ``R_t^T (p - t_t)``.

    ``object_pos (T, 3)`` metres and ``object_rot (T, 3, 3)`` canonical -> world,
    as in :class:`~genhoi_core.sequence.HOISequence`. float64 out.
    """
    pts = np.asarray(points_world, dtype=np.float64)
    pos = np.asarray(object_pos, dtype=np.float64)
    rot = np.asarray(object_rot, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise GenHOIError(f"points must have shape (T, N, 3), got {pts.shape}")
    num_frames = pts.shape[0]
    if pos.shape != (num_frames, 3) or rot.shape != (num_frames, 3, 3):
        raise GenHOIError(
            f"object_pos must be ({num_frames}, 3) and object_rot ({num_frames}, 3, 3) for points of shape"
            f" {pts.shape}, got {pos.shape} and {rot.shape}")
    # Row-vector form of R^T (p - t): (p - t) @ R.
    return np.einsum("tni,tij->tnj", pts - pos[:, None, :], rot)


# ---------------------------------------------------------------------- culling helpers


@dataclass(frozen=True)
class _RayGrid:
    """Faces projected along :data:`_RAY_DIRECTION` and binned in a 2-D grid (CSR layout)."""

    basis: np.ndarray  # (2, 3) rows u, v orthonormal to the ray direction
    tri2d: np.ndarray  # (F, 3, 2) projected corners
    origin: np.ndarray  # (2,) lower corner of the grid
    cell: float  # cell side, metres
    shape: tuple[int, int]
    starts: np.ndarray  # (cells + 1,) offsets into `faces`
    faces: np.ndarray  # face indices, grouped by cell


@dataclass(frozen=True)
class _MeshIndex:
    """Per-mesh data for culling and pruning SDF queries (built once per mesh, cached)."""

    lo: np.ndarray  # (3,) bounding box, metres
    hi: np.ndarray
    equations: np.ndarray | None  # (H, 4) hull half-spaces n.x + d <= 0 (unit n); None for a flat mesh
    convex: bool  # closed mesh whose solid equals its convex hull
    closed: bool  # closed and consistently oriented (ObjectMesh.is_watertight)
    face_lo: np.ndarray  # (F, 3) per-face bounding boxes
    face_hi: np.ndarray
    face_cross: np.ndarray  # (F, 3) (b - a) x (c - a)
    face_corner: np.ndarray  # (F, 3) first corner a of each face
    tree: object  # scipy cKDTree over vertices and surface samples (upper bounds on surface distance)
    ray_grid: _RayGrid | None  # closed non-convex meshes only
    vertices_t: torch.Tensor  # float64 copies for the sdf module
    faces_t: torch.Tensor


def _mesh_index(mesh) -> _MeshIndex:
    key = mesh.sha256
    with _index_lock:
        if key in _index_cache:
            _index_cache.move_to_end(key)
            return _index_cache[key]
    from scipy.spatial import ConvexHull, QhullError, cKDTree

    verts = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    tri = verts[faces]
    try:
        hull = ConvexHull(verts)
        # qhull triangulates flat hull faces; coplanar triangles share one plane.
        equations, hull_volume = np.unique(np.round(hull.equations, 12), axis=0), float(hull.volume)
    except (QhullError, ValueError):  # coplanar / too few points: no interior to test
        equations, hull_volume = None, 0.0
    closed = bool(mesh.is_watertight)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centre = verts.mean(axis=0)
    enclosed_volume = abs(float(np.einsum("ij,ij->", tri[:, 0] - centre, cross))) / 6.0
    convex = (equations is not None and closed
              and abs(hull_volume - enclosed_volume) <= _CONVEX_VOLUME_RTOL * hull_volume)
    samples = mesh.sample_surface(_NUM_BOUND_SAMPLES, seed=0)
    index = _MeshIndex(lo=verts.min(axis=0), hi=verts.max(axis=0), equations=equations, convex=convex,
                       closed=closed, face_lo=tri.min(axis=1), face_hi=tri.max(axis=1), face_cross=cross,
                       face_corner=tri[:, 0].copy(), tree=cKDTree(np.concatenate([verts, samples])),
                       ray_grid=_build_ray_grid(tri) if closed and not convex else None,
                       vertices_t=torch.from_numpy(verts.copy()), faces_t=torch.from_numpy(faces.copy()))
    with _index_lock:
        _index_cache[key] = index
        while len(_index_cache) > _INDEX_CACHE_SIZE:
            _index_cache.popitem(last=False)
    return index


def _build_ray_grid(tri: np.ndarray) -> _RayGrid:
    u = np.cross(_RAY_DIRECTION, np.array([1.0, 0.0, 0.0]))
    u /= np.linalg.norm(u)
    v = np.cross(_RAY_DIRECTION, u)
    basis = np.stack([u, v])
    tri2d = tri @ basis.T  # (F, 3, 2)
    lo2, hi2 = tri2d.reshape(-1, 2).min(axis=0), tri2d.reshape(-1, 2).max(axis=0)
    side = float((hi2 - lo2).max())
    pad = 2 * _RAY_EPS_M
    box_lo, box_hi = tri2d.min(axis=1) - pad - lo2, tri2d.max(axis=1) + pad - lo2

    def cell_ranges(cells: int):
        cell = side / cells * (1.0 + 1e-9) if side > 0 else 1.0
        i0 = np.clip(np.floor(box_lo / cell).astype(np.int64), 0, cells - 1)  # (F, 2)
        i1 = np.clip(np.floor(box_hi / cell).astype(np.int64), 0, cells - 1)
        return cell, i0, i1 - i0 + 1

    # Each face is listed in the cells of its projected bounding box that the
    # triangle overlaps; the resolution drops until the box cells fit the budget.
    cells = int(np.clip(2 * np.sqrt(len(tri)), 1, _MAX_GRID_CELLS_PER_AXIS))
    cell, i0, span = cell_ranges(cells)
    while cells > 1 and int((span[:, 0] * span[:, 1]).sum()) > _MAX_GRID_PAIRS:
        cells = max(1, int(cells * 0.7))
        cell, i0, span = cell_ranges(cells)
    counts = span[:, 0] * span[:, 1]
    face_all = np.repeat(np.arange(len(tri)), counts)
    local_all = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    kept_face, kept_cell = [], []
    for start in range(0, len(face_all), _GRID_CHUNK):
        face_of = face_all[start:start + _GRID_CHUNK]
        local = local_all[start:start + _GRID_CHUNK]
        ix = i0[face_of, 0] + local // span[face_of, 1]
        iy = i0[face_of, 1] + local % span[face_of, 1]
        # Separating-axis test along the triangle's edge normals with the 4 cell corners.
        t2 = tri2d[face_of] - lo2
        edge = np.roll(t2, -1, axis=1) - t2  # (K, 3, 2)
        orient = np.sign(edge[:, 0, 0] * edge[:, 1, 1] - edge[:, 0, 1] * edge[:, 1, 0])  # +1 counter-clockwise
        separated = np.zeros(len(face_of), dtype=bool)
        slack = pad * np.linalg.norm(edge, axis=-1)  # (K, 3)
        for e in range(3):
            outside_all = np.ones(len(face_of), dtype=bool)
            for dx in (0, 1):
                for dy in (0, 1):
                    rx, ry = (ix + dx) * cell - t2[:, e, 0], (iy + dy) * cell - t2[:, e, 1]
                    fn = (edge[:, e, 0] * ry - edge[:, e, 1] * rx) * orient
                    outside_all &= fn < -slack[:, e]
            separated |= outside_all
        keep = ~separated | (orient == 0)  # degenerate projections stay listed
        kept_face.append(face_of[keep])
        kept_cell.append(ix[keep] * cells + iy[keep])
    face_of = np.concatenate(kept_face)
    cell_id = np.concatenate(kept_cell)
    order = np.argsort(cell_id, kind="stable")
    starts = np.searchsorted(cell_id[order], np.arange(cells * cells + 1))
    return _RayGrid(basis=basis, tri2d=tri2d, origin=lo2, cell=cell, shape=(cells, cells), starts=starts,
                    faces=face_of[order])


def _ray_winding(index: _MeshIndex, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Winding numbers ``(P,)`` of a closed mesh by signed ray crossings, and an ``ambiguous`` mask.

    For a closed oriented surface the winding number at ``p`` equals the signed
    number of crossings of any ray from ``p`` (+1 where the ray crosses a face
    whose normal points along it), self-intersecting meshes included. Points
    whose ray passes within :data:`_RAY_EPS_M` of a projected edge or vertex, runs
    along a face, or that lie on a face, are flagged ambiguous (value not trusted).
    """
    grid = index.ray_grid
    winding = np.zeros(len(points), dtype=np.int64)
    ambiguous = np.zeros(len(points), dtype=bool)
    p2 = points @ grid.basis.T  # (P, 2)
    cells = np.floor((p2 - grid.origin) / grid.cell).astype(np.int64)
    valid = np.all((cells >= 0) & (cells < np.array(grid.shape)), axis=-1)
    cell_id = np.where(valid, cells[:, 0] * grid.shape[1] + cells[:, 1], 0)
    begin = grid.starts[cell_id]
    counts = np.where(valid, grid.starts[cell_id + 1] - begin, 0)
    if counts.sum() == 0:
        return winding, ambiguous
    point_of = np.repeat(np.arange(len(points)), counts)
    offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    face = grid.faces[np.repeat(begin, counts) + offsets]
    # 2-D point-in-triangle by edge functions; within eps of an edge line is "unsure".
    t2 = grid.tri2d[face]  # (K, 3, 2)
    edge = np.roll(t2, -1, axis=1) - t2  # b - a, c - b, a - c
    rel = p2[point_of][:, None, :] - t2
    edge_fn = edge[..., 0] * rel[..., 1] - edge[..., 1] * rel[..., 0]  # (K, 3)
    near_edge = np.abs(edge_fn) <= _RAY_EPS_M * np.linalg.norm(edge, axis=-1)
    sign = np.where(near_edge, 0.0, np.sign(edge_fn))
    hit = (sign > 0).all(axis=-1) | (sign < 0).all(axis=-1)
    unsure = ~hit & ~((sign > 0).any(axis=-1) & (sign < 0).any(axis=-1))
    # Where the face plane meets the ray: along = ((a - p) . n) / (d . n), metres.
    normal = index.face_cross[face]
    dn = normal @ _RAY_DIRECTION
    grazing = np.abs(dn) <= 1e-12 * np.linalg.norm(normal, axis=-1)  # face parallel to the ray
    along = np.einsum("kj,kj->k", index.face_corner[face] - points[point_of], normal) / np.where(grazing, 1.0, dn)
    behind = along < -_RAY_EPS_M
    counted = hit & ~grazing & (along > _RAY_EPS_M)
    np.add.at(winding, point_of[counted], np.sign(dn[counted]).astype(np.int64))
    doubtful = (hit | unsure) & (grazing | ~behind) & ~counted
    ambiguous[point_of[doubtful]] = True
    return winding, ambiguous


def _box_distance_m(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Euclidean distance of ``(..., 3)`` points to the axis-aligned box [lo, hi] (0 inside)."""
    gap = np.maximum(np.maximum(lo - points, points - hi), 0.0)
    return np.linalg.norm(gap, axis=-1)


def _hull_margin_m(index: _MeshIndex, points: np.ndarray) -> np.ndarray:
    """``max_k (n_k . p + d_k)``: > 0 outside the hull; for a point inside, minus its depth below the hull."""
    return (points @ index.equations[:, :3].T + index.equations[:, 3]).max(axis=-1)


def _pruned_signed_distance_m(mesh, points: np.ndarray) -> np.ndarray:
    """The values of ``mesh.signed_distance(points)`` (metres, negative inside), computed with pruning.

    Distance: points are grouped in cubes of :data:`_GROUP_CELL_M`; for each group
    only faces whose bounding box is within the group's largest distance bound
    (the distance to the nearest vertex or surface sample) of the group's
    bounding box can hold a closest point, so
    :func:`genhoi_core.geometry.sdf.closest_points_on_mesh` runs on those faces
    only: exact, not an approximation.

    Sign: inside iff ``|winding number| > 0.5``, as in the sdf module. For a
    convex closed mesh that is "behind every hull plane"; for another closed
    mesh (``ObjectMesh.is_watertight``) the winding number is the signed
    count of crossings of a ray (:func:`_ray_winding`); points whose ray is
    ambiguous, and every point of an open mesh, get the sdf module's brute-force
    :func:`~genhoi_core.geometry.sdf.winding_number`.
    """
    from genhoi_core.geometry import sdf

    if len(points) == 0:
        return np.zeros(0)
    index = _mesh_index(mesh)
    upper, _ = index.tree.query(points)
    dist = np.empty(len(points))
    cell = np.floor(points / _GROUP_CELL_M).astype(np.int64)
    _, groups = np.unique(cell, axis=0, return_inverse=True)
    groups = groups.reshape(-1)
    order = np.argsort(groups, kind="stable")
    bounds = np.searchsorted(groups[order], np.arange(groups.max() + 2))
    for g in range(len(bounds) - 1):
        sel = order[bounds[g]:bounds[g + 1]]
        pts = points[sel]
        reach = float(upper[sel].max()) * (1.0 + 1e-9) + 1e-12
        gap = np.maximum(np.maximum(index.face_lo - pts.max(axis=0), pts.min(axis=0) - index.face_hi), 0.0)
        near_faces = np.flatnonzero(np.linalg.norm(gap, axis=-1) <= reach)
        _, d, _ = sdf.closest_points_on_mesh(torch.from_numpy(pts), index.vertices_t, index.faces_t[near_faces])
        dist[sel] = d.numpy()
    if index.convex:  # the solid is the hull: inside iff behind every hull plane
        inside = _hull_margin_m(index, points) < 0
        brute = np.zeros(len(points), dtype=bool)
    elif index.ray_grid is not None:
        winding, brute = _ray_winding(index, points)
        inside = np.abs(winding) > sdf.INSIDE_WINDING_THRESHOLD
    else:
        inside = np.zeros(len(points), dtype=bool)
        brute = np.ones(len(points), dtype=bool)
    if brute.any():
        exact = sdf.winding_number(torch.from_numpy(points[brute]), index.vertices_t, index.faces_t).numpy()
        inside[brute] = np.abs(exact) > sdf.INSIDE_WINDING_THRESHOLD
    return np.where(inside, -dist, dist)


# ---------------------------------------------------------------------- contact


def hand_joint_signed_distance_m(joints, object_mesh, object_pos, object_rot) -> np.ndarray:
    """``(T, 2)`` signed distance (metres, negative inside) of the left/right hand joints to the posed object.

    Every frame's value (the same as ``object_mesh.signed_distance``);
    :func:`hand_contact` only answers "within the threshold?" and skips far joints.
    """
    hands = _hand_joints(joints)
    local = points_to_object_frame(hands, object_pos, object_rot)
    return _pruned_signed_distance_m(object_mesh, local.reshape(-1, 3)).reshape(local.shape[:2])


def hand_contact(joints, object_mesh, object_pos, object_rot, *,
                 threshold_m: float = CONTACT_THRESHOLD_M) -> np.ndarray:
    """``(T, 2)`` bool: left/right hand joint within ``threshold_m`` of the object surface, or inside it.

    That is ``sdf < threshold_m`` with the signed distance of
    :func:`hand_joint_signed_distance_m` (strict, as CHOIS' ``dist < 0.05``).
    CHOIS measures the distance to the nearest object *vertex*; genhoi uses the
    exact distance to the surface and counts a hand inside the object as in
    contact (see docs/metrics.md).
    """
    threshold_m = _check_positive("threshold_m", threshold_m)
    hands = _hand_joints(joints)
    local = points_to_object_frame(hands, object_pos, object_rot).reshape(-1, 3)
    index = _mesh_index(object_mesh)
    near = _box_distance_m(local, index.lo, index.hi) < threshold_m
    contact = np.zeros(len(local), dtype=bool)
    if near.any():
        contact[near] = _pruned_signed_distance_m(object_mesh, local[near]) < threshold_m
    return contact.reshape(hands.shape[:2])


def frame_contact(per_hand) -> np.ndarray:
    """``(T,)`` bool: either hand in contact, CHOIS' frame rule ``lhand_contact or rhand_contact``."""
    per_hand = np.asarray(per_hand, dtype=bool)
    if per_hand.ndim != 2:
        raise GenHOIError(f"per-hand contact must have shape (T, H), got {per_hand.shape}")
    return per_hand.any(axis=1)


def contact_fraction(frames) -> float:
    """C%: fraction (in [0, 1], not percent) of frames in contact."""
    frames = np.asarray(frames, dtype=bool).reshape(-1)
    if frames.size == 0:
        raise GenHOIError("contact_fraction needs at least one frame")
    return float(frames.mean())


@dataclass(frozen=True)
class ContactCounts:
    """Frame counts of predicted vs ground-truth contact within one sequence."""

    tp: int  # predicted and GT in contact
    fp: int  # predicted in contact, GT not
    fn: int  # GT in contact, predicted not
    tn: int  # neither

    @property
    def num_frames(self) -> int:
        return self.tp + self.fp + self.fn + self.tn

    @property
    def precision(self) -> float:
        """TP / (TP + FP); 0 when nothing is predicted in contact (CHOIS)."""
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0

    @property
    def recall(self) -> float:
        """TP / (TP + FN); 0 when the ground truth has no contact (CHOIS)."""
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0

    @property
    def f1(self) -> float:
        """Harmonic mean of precision and recall; 0 when both are 0."""
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    @property
    def accuracy(self) -> float:
        """(TP + TN) / frames."""
        return (self.tp + self.tn) / self.num_frames if self.num_frames else 0.0

    def as_dict(self, prefix: str = "contact_") -> dict[str, float]:
        return {
            f"{prefix}precision": self.precision, f"{prefix}recall": self.recall,
            f"{prefix}f1": self.f1, f"{prefix}accuracy": self.accuracy,
            f"{prefix}tp_frames": float(self.tp), f"{prefix}fp_frames": float(self.fp),
            f"{prefix}fn_frames": float(self.fn), f"{prefix}tn_frames": float(self.tn),
        }


def contact_counts(pred, gt) -> ContactCounts:
    """TP/FP/FN/TN between two boolean arrays of the same shape (frames, or frames x hands)."""
    pred = np.asarray(pred, dtype=bool)
    gt = np.asarray(gt, dtype=bool)
    if pred.shape != gt.shape:
        raise GenHOIError(f"predicted and ground-truth contact differ in shape: {pred.shape} vs {gt.shape}")
    return ContactCounts(tp=int((pred & gt).sum()), fp=int((pred & ~gt).sum()),
                         fn=int((~pred & gt).sum()), tn=int((~pred & ~gt).sum()))


def label_agreement(contact_probs, geometric_per_hand, *, threshold: float = LABEL_THRESHOLD) -> dict[str, float]:
    """How well predicted hand-contact labels match the sequence's own geometry (GT-free).

    ``contact_probs (T, >=2)``: the model's contact channels (left hand, right
    hand first); a label is "contact" when its probability is > ``threshold``.
    ``geometric_per_hand (T, 2)``: :func:`hand_contact` of the same sequence.
    Scored per (frame, hand) with the geometry as the reference:
    ``label_contact_agreement`` = fraction of (frame, hand) pairs that agree;
    precision / recall / F1 with the same zero rules as the contact scores.
    """
    probs = np.asarray(contact_probs, dtype=np.float64)
    geometric = np.asarray(geometric_per_hand, dtype=bool)
    if probs.ndim != 2 or probs.shape[1] < 2 or geometric.shape != (probs.shape[0], 2):
        raise GenHOIError(
            f"need contact_probs (T, >=2) and geometric contact (T, 2), got {probs.shape} and {geometric.shape}")
    counts = contact_counts(probs[:, :2] > threshold, geometric)
    return {
        "label_contact_agreement": counts.accuracy, "label_contact_precision": counts.precision,
        "label_contact_recall": counts.recall, "label_contact_f1": counts.f1,
    }


# ---------------------------------------------------------------------- penetration


def penetration_depth_m(object_mesh, points_canonical) -> np.ndarray:
    """``|min(sdf, 0)|`` (metres) of canonical-frame points ``(..., 3)``: depth inside the object, 0 outside.

    Equal to ``np.maximum(-object_mesh.signed_distance(points), 0)``, computed
    faster: points outside the object's bounding box or convex hull are outside
    and get 0 without an SDF query; for a convex closed mesh (its solid is its
    hull) the depth of an inside point is its distance to the nearest hull plane;
    other meshes query the SDF for the remaining points with faces pruned
    (:func:`_pruned_signed_distance_m`).
    """
    pts = np.asarray(points_canonical, dtype=np.float64)
    if pts.ndim < 1 or pts.shape[-1] != 3:
        raise GenHOIError(f"points must have shape (..., 3), got {pts.shape}")
    flat = pts.reshape(-1, 3)
    depth = np.zeros(len(flat))
    index = _mesh_index(object_mesh)
    lo, hi = index.lo - _CULL_PAD_M, index.hi + _CULL_PAD_M
    idx = np.flatnonzero(np.all((flat >= lo) & (flat <= hi), axis=-1))
    if idx.size and index.equations is not None:
        margin = _hull_margin_m(index, flat[idx])
        if index.convex:
            depth[idx] = np.maximum(-margin, 0.0)
            return depth.reshape(pts.shape[:-1])
        idx = idx[margin <= _CULL_PAD_M]
    if idx.size:
        depth[idx] = np.maximum(-_pruned_signed_distance_m(object_mesh, flat[idx]), 0.0)
    return depth.reshape(pts.shape[:-1])


def p_hand_cm(hand_points_world, object_mesh, object_pos, object_rot) -> float:
    """P_hand in centimetres: mean over (frame, hand point) of ``|min(sdf, 0)|``.

    ``hand_points_world (T, N, 3)``: hand surface points in metres (e.g.
    ``BodySurface.pose_sequence(seq)[:, surface.all_hand_indices()]``); the
    object is posed per frame by ``object_pos (T, 3)`` / ``object_rot (T, 3, 3)``.
    Points outside the object count as 0 in the mean, as in CHOIS.
    """
    local = points_to_object_frame(hand_points_world, object_pos, object_rot)
    if local.size == 0:
        raise GenHOIError("p_hand_cm needs at least one frame and one hand point")
    return float(penetration_depth_m(object_mesh, local).mean() * 100.0)


# ---------------------------------------------------------------------- helpers


def _hand_joints(joints) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (skeleton.NUM_JOINTS, 3):
        raise GenHOIError(f"joints must have shape (T, {skeleton.NUM_JOINTS}, 3), got {joints.shape}")
    return joints[:, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]]


def _check_positive(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise GenHOIError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise GenHOIError(f"{name} must be finite and > 0, got {value}")
    return value
