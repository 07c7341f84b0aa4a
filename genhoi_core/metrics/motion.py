"""Pose, trajectory and foot-sliding metrics (CHOIS/OMOMO definitions, reported in cm).

The CHOIS evaluation code multiplies metres by 1000 (mm); the GenHOI/CHOIS
papers print centimetres. genhoi reports centimetres and says so in every name
(``*_cm``). ``o_obj`` is a Frobenius norm of a rotation difference, unitless.

Every function takes arrays in metres with frames first and returns a float.
"""

from __future__ import annotations

import numpy as np

from genhoi_core import skeleton
from genhoi_core.errors import GenHOIError

__all__ = [
    "ANKLE_HEIGHT_THRESHOLD_M",
    "TOE_HEIGHT_THRESHOLD_M",
    "estimate_floor_height_m",
    "foot_sliding_cm",
    "hand_joint_error_cm",
    "mpjpe_cm",
    "object_rotation_error",
    "object_translation_error_cm",
    "root_translation_error_cm",
]

M_TO_CM = 100.0
ANKLE_HEIGHT_THRESHOLD_M = 0.08  # NeMF/CHOIS H for the ankle joints
TOE_HEIGHT_THRESHOLD_M = 0.04  # NeMF/CHOIS H for the toe ("foot") joints
# CHOIS `determine_floor_height_and_contacts` constants.
_FLOOR_VEL_THRESH_M = 0.005  # metres per frame: a toe moving less than this is "static"
_FLOOR_DBSCAN_EPS_M = 0.005  # metres
_FLOOR_DBSCAN_MIN_SAMPLES = 3


def _joints_array(name: str, joints) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[-1] != 3 or joints.shape[0] < 1:
        raise GenHOIError(f"{name} must have shape (T>=1, J, 3), got {joints.shape}")
    return joints


def _pair(pred, gt, trailing: tuple[int, ...], what: str) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.ndim != len(trailing) + 1 or pred.shape[1:] != trailing or pred.shape[0] < 1:
        raise GenHOIError(f"predicted {what} must have shape (T, {', '.join(map(str, trailing))}), got {pred.shape}")
    if gt.shape != pred.shape:
        raise GenHOIError(f"predicted and ground-truth {what} differ in shape: {pred.shape} vs {gt.shape}")
    return pred, gt


def mpjpe_cm(pred_joints, gt_joints, *, root_index: int = 0) -> float:
    """Root-relative mean per-joint position error, cm (CHOIS: all joints, root = pelvis).

    Both skeletons are translated so that joint ``root_index`` is at the origin
    in every frame; no rotation alignment (no Procrustes), as in CHOIS.
    """
    pred = _joints_array("pred_joints", pred_joints)
    pred, gt = _pair(pred, gt_joints, pred.shape[1:], "joints")
    rel_pred = pred - pred[:, root_index:root_index + 1]
    rel_gt = gt - gt[:, root_index:root_index + 1]
    return float(np.linalg.norm(rel_pred - rel_gt, axis=-1).mean() * M_TO_CM)


def root_translation_error_cm(pred_root, gt_root) -> float:
    """T_root: mean over frames of the root (pelvis) position error, cm."""
    pred, gt = _pair(pred_root, gt_root, (3,), "root positions")
    return float(np.linalg.norm(pred - gt, axis=-1).mean() * M_TO_CM)


def object_translation_error_cm(pred_pos, gt_pos) -> float:
    """T_obj: mean over frames of the object-centre position error, cm.

    genhoi's ``object_pos`` is the canonical mesh's centroid (its origin), so this
    is CHOIS' object centre-of-mass error.
    """
    pred, gt = _pair(pred_pos, gt_pos, (3,), "object positions")
    return float(np.linalg.norm(pred - gt, axis=-1).mean() * M_TO_CM)


def object_rotation_error(pred_rot, gt_rot) -> float:
    """O_obj: mean over frames of ``||I - R_pred R_gt^T||_F`` (unitless, in [0, 2*sqrt(2)]).

    For a rotation difference of angle theta the norm is ``2*sqrt(2)*|sin(theta/2)|``
    (``||I - R||_F^2 = 6 - 2 tr R = 4 - 4 cos theta``), e.g. 2 for 90 degrees.
    CHOIS uses ``inv(R_gt)``; for rotations that is ``R_gt^T``.
    """
    pred, gt = _pair(pred_rot, gt_rot, (3, 3), "object rotations")
    diff = np.einsum("tij,tkj->tik", pred, gt)  # R_pred @ R_gt^T
    return float(np.linalg.norm(np.eye(3) - diff, axis=(1, 2)).mean())


def hand_joint_error_cm(pred_joints, gt_joints) -> tuple[float, float, float]:
    """Global (not root-relative) hand joint position error, cm: ``(left, right, mean of both)``."""
    pred = _joints_array("pred_joints", pred_joints)
    pred, gt = _pair(pred, gt_joints, pred.shape[1:], "joints")
    if pred.shape[1] != skeleton.NUM_JOINTS:
        raise GenHOIError(
            f"hand joint error needs the {skeleton.NUM_JOINTS}-joint skeleton, got {pred.shape[1]} joints")
    errors = []
    for joint in (skeleton.LEFT_HAND, skeleton.RIGHT_HAND):
        errors.append(float(np.linalg.norm(pred[:, joint] - gt[:, joint], axis=-1).mean() * M_TO_CM))
    return errors[0], errors[1], (errors[0] + errors[1]) / 2.0


def foot_sliding_cm(joints, *, floor_height_m: float = 0.0) -> float:
    """Foot sliding FS (NeMF-style, as CHOIS ``compute_foot_sliding_for_smpl``), cm.

    For each of the ankles (H = 0.08 m) and toes (H = 0.04 m), with heights
    ``h_t = z_t - floor_height_m``: sum over frames ``t = 0..T-2`` with ``h_t < H``
    of ``|xy_{t+1} - xy_t| * |2 - 2^(h_t / H)|``; divide by T (the number of
    frames, not of displacements); average the 4 joints. A foot on the floor
    sliding 1 cm per frame for all T frames gives ``(T-1)/T`` cm for that joint.
    """
    joints = _joints_array("joints", joints)
    if joints.shape[1] != skeleton.NUM_JOINTS:
        raise GenHOIError(f"foot sliding needs the {skeleton.NUM_JOINTS}-joint skeleton, got {joints.shape[1]} joints")
    floor = float(floor_height_m)
    if not np.isfinite(floor):
        raise GenHOIError(f"floor_height_m must be finite, got {floor_height_m!r}")
    num_frames = joints.shape[0]
    thresholds = {skeleton.LEFT_ANKLE: ANKLE_HEIGHT_THRESHOLD_M, skeleton.RIGHT_ANKLE: ANKLE_HEIGHT_THRESHOLD_M,
                  skeleton.LEFT_FOOT: TOE_HEIGHT_THRESHOLD_M, skeleton.RIGHT_FOOT: TOE_HEIGHT_THRESHOLD_M}
    per_joint = []
    for joint, height_limit in thresholds.items():
        pos = joints[:, joint]
        disp = np.linalg.norm(pos[1:, :2] - pos[:-1, :2], axis=-1)  # (T-1,) metres
        height = pos[:-1, 2] - floor
        low = height < height_limit
        weighted = np.abs(disp * (2.0 - 2.0 ** (height / height_limit)))[low]
        per_joint.append(weighted.sum() / num_frames * M_TO_CM)
    return float(np.mean(per_joint))


def estimate_floor_height_m(joints) -> float:
    """Floor height as CHOIS ``determine_floor_height_and_contacts`` estimates it, metres.

    Heights of the toe joints in frames where that toe moves less than 5 mm per
    frame (3D, last frame repeats the previous speed) are clustered with DBSCAN
    (eps 5 mm, min_samples 3; the noise points form one more group, as in the
    CHOIS loop over ``np.unique(labels)``); the floor is the smallest group
    median. 0.0 when no toe is ever static. genhoi's world has the floor at
    z = 0, so :func:`foot_sliding_cm` defaults to that instead; use this to
    reproduce CHOIS numbers on data whose floor is elsewhere.
    """
    joints = _joints_array("joints", joints)
    heights = []
    for toe in (skeleton.LEFT_FOOT, skeleton.RIGHT_FOOT):
        pos = joints[:, toe]
        if len(pos) < 2:
            continue
        speed = np.linalg.norm(pos[1:] - pos[:-1], axis=-1)
        speed = np.append(speed, speed[-1])
        heights.append(pos[speed < _FLOOR_VEL_THRESH_M, 2])
    static = np.concatenate(heights) if heights else np.zeros(0)
    if static.size == 0:
        return 0.0
    labels = _dbscan_1d(static, eps=_FLOOR_DBSCAN_EPS_M, min_samples=_FLOOR_DBSCAN_MIN_SAMPLES)
    return float(min(np.median(static[labels == label]) for label in np.unique(labels)))


def _dbscan_1d(values: np.ndarray, *, eps: float, min_samples: int) -> np.ndarray:
    """scikit-learn's DBSCAN labels for 1-D data (``-1`` = noise), without scikit-learn.

    Neighbourhoods are ``|x_i - x_j| <= eps`` including the point itself; a point
    with at least ``min_samples`` neighbours is a core point. Clusters are
    numbered in the order scikit-learn finds them (by the lowest-index core
    point); a border point reachable from two clusters joins the one found first.
    """
    n = len(values)
    order = np.argsort(values, kind="stable")
    sorted_vals = values[order]
    left = np.searchsorted(sorted_vals, sorted_vals - eps, side="left")
    right = np.searchsorted(sorted_vals, sorted_vals + eps, side="right")
    core_sorted = (right - left) >= min_samples
    # Core points chained by gaps <= eps form one cluster (1-D density connectivity).
    component = np.full(n, -1)
    core_pos = np.flatnonzero(core_sorted)
    if core_pos.size:
        breaks = np.diff(sorted_vals[core_pos]) > eps
        component[core_pos] = np.concatenate([[0], np.cumsum(breaks)])
    # Renumber components by the smallest original index of their core points.
    comp_ids = np.unique(component[core_pos])
    first_index = {c: order[core_pos[component[core_pos] == c]].min() for c in comp_ids}
    rank = {c: r for r, c in enumerate(sorted(comp_ids, key=lambda c: first_index[c]))}
    labels_sorted = np.full(n, -1)
    for pos in core_pos:
        labels_sorted[pos] = rank[component[pos]]
    # Border points: the earliest-found cluster among the core points in reach.
    for pos in np.flatnonzero(~core_sorted):
        reach = core_pos[(core_pos >= left[pos]) & (core_pos < right[pos])]
        if reach.size:
            labels_sorted[pos] = min(rank[component[c]] for c in reach)
    labels = np.empty(n, dtype=int)
    labels[order] = labels_sorted
    return labels


def object_rotation_error_symmetric(pred_rot, gt_rot, group) -> float:
    """Symmetry-aware O_obj: per frame ``min_S ||I - R_pred (R_gt S)^T||_F`` over the object's
    symmetry group ``group`` (``(G, 3, 3)``, object frame, e.g. from
    :func:`genhoi_core.metrics.symmetry.symmetry_group`), averaged over frames (unitless).

    ``R_gt S`` poses the object exactly as ``R_gt`` does, so this is O_obj against the closest of
    the indistinguishable ground truths; with ``group = [I]`` it equals :func:`object_rotation_error`.
    """
    pred, gt = _pair(pred_rot, gt_rot, (3, 3), "object rotations")
    group = np.asarray(group, dtype=np.float64)
    if group.ndim != 3 or group.shape[1:] != (3, 3) or len(group) < 1:
        raise GenHOIError(f"symmetry group must have shape (G>=1, 3, 3), got {group.shape}")
    gt_sym = np.einsum("tij,gjk->tgik", gt, group)  # (T, G, 3, 3)
    diff = np.einsum("tij,tgkj->tgik", pred, gt_sym)  # R_pred (R_gt S)^T
    return float(np.linalg.norm(np.eye(3) - diff, axis=(2, 3)).min(axis=1).mean())
