"""Per-sequence evaluation of an :class:`~genhoi_core.sequence.HOISequence` and aggregation.

:func:`evaluate_sequence` returns a flat ``dict[str, float]`` whose keys carry
their unit (``_cm``; ratios and ``o_obj`` are unitless). Without a ground truth
only the GT-free metrics are computed (C%, P_hand, FS, label agreement); with
one, the CHOIS comparison metrics are added. :func:`aggregate` averages a list
of such dicts over sequences, as the CHOIS evaluation does (contact
precision/recall/F1 are per-sequence values averaged, not pooled counts).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import asdict, dataclass, fields

import numpy as np

from genhoi_core import rotations, skeleton
from genhoi_core.body import BodySurface
from genhoi_core.errors import GenHOIError, SequenceError
from genhoi_core.metrics import contact as _contact
from genhoi_core.metrics import motion as _motion

__all__ = ["SequenceMetrics", "aggregate", "compute_sequence_metrics", "evaluate_sequence", "hand_surface_points"]

_SURFACE_CACHE_SIZE = 8  # BodySurface objects kept, keyed by body proportions
_surface_cache: "OrderedDict[bytes, BodySurface]" = OrderedDict()
_surface_lock = threading.Lock()


@dataclass
class SequenceMetrics:
    """All per-sequence metrics; ``None`` where a metric was not computed (e.g. no GT).

    Units: ``*_cm`` centimetres; ``*_m`` metres; everything else unitless
    (fractions in [0, 1], frame counts, ``o_obj`` a Frobenius norm).
    """

    num_frames: float
    # GT-free (from the predicted sequence alone).
    contact_fraction: float  # C%: fraction of frames with a hand joint within 5 cm of / inside the object
    p_hand_cm: float  # mean |min(sdf, 0)| over (frame, hand surface point)
    foot_sliding_cm: float  # NeMF/CHOIS FS
    floor_height_m: float  # floor used for FS (0 unless estimated)
    label_contact_agreement: float  # predicted hand labels vs own geometry, per (frame, hand)
    label_contact_precision: float
    label_contact_recall: float
    label_contact_f1: float
    # Against the ground truth.
    contact_precision: float | None = None
    contact_recall: float | None = None
    contact_f1: float | None = None
    contact_accuracy: float | None = None
    contact_tp_frames: float | None = None
    contact_fp_frames: float | None = None
    contact_fn_frames: float | None = None
    contact_tn_frames: float | None = None
    gt_contact_fraction: float | None = None
    gt_p_hand_cm: float | None = None
    gt_foot_sliding_cm: float | None = None
    mpjpe_cm: float | None = None  # root-relative
    t_root_cm: float | None = None
    t_obj_cm: float | None = None
    o_obj: float | None = None  # unitless
    hand_jpe_cm: float | None = None  # mean of left and right, global positions
    lhand_jpe_cm: float | None = None
    rhand_jpe_cm: float | None = None

    def as_dict(self) -> dict[str, float]:
        """The computed metrics as plain floats (``None`` fields left out)."""
        return {k: float(v) for k, v in asdict(self).items() if v is not None}

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


def _surface_for(offsets: np.ndarray) -> BodySurface:
    key = np.ascontiguousarray(offsets, dtype=np.float64).tobytes()
    with _surface_lock:
        if key in _surface_cache:
            _surface_cache.move_to_end(key)
            return _surface_cache[key]
    surface = BodySurface(offsets=np.asarray(offsets, np.float64))
    with _surface_lock:
        _surface_cache[key] = surface
        while len(_surface_cache) > _SURFACE_CACHE_SIZE:
            _surface_cache.popitem(last=False)
    return surface


def hand_surface_points(sequence, body_surface: BodySurface | None = None) -> np.ndarray:
    """``(T, N_hand, 3)`` hand surface points (both hand capsules) of a sequence, metres.

    ``body_surface`` defaults to a :class:`BodySurface` built for the sequence's
    ``rest_offsets`` (cached), so P_hand uses the same hand regions everywhere.
    """
    surface = body_surface if body_surface is not None else _surface_for(sequence.rest_offsets)
    hand = surface.all_hand_indices()
    # BodySurface.pose_sequence restricted to the hand points (posing all ~4k points
    # would dominate the evaluation time): p = J[driver] + R_global[driver] @ offset.
    local_rot = rotations.rot6d_to_matrix(sequence.local_rot6d.astype(np.float64))
    _, global_rot = skeleton.forward_kinematics(sequence.root_pos.astype(np.float64), local_rot,
                                                sequence.rest_offsets.astype(np.float64))
    driver = surface.driver[hand]
    joints = sequence.joints.astype(np.float64)
    return joints[:, driver] + np.einsum("tnij,nj->tni", global_rot[:, driver], surface.local_points[hand])


def _require_mesh(sequence, role: str):
    if sequence.object_mesh is None:
        raise SequenceError(f"the {role} sequence has no object_mesh; contact and P_hand need the object geometry")
    return sequence.object_mesh


def compute_sequence_metrics(pred, gt=None, *, body_surface: BodySurface | None = None,
                             contact_threshold_m: float = _contact.CONTACT_THRESHOLD_M,
                             label_threshold: float = _contact.LABEL_THRESHOLD,
                             floor_height_m: float | None = 0.0) -> SequenceMetrics:
    """Metrics of one predicted sequence (and its ground truth, when given).

    Args:
        pred: the predicted :class:`HOISequence` (needs ``object_mesh``).
        gt: the ground-truth sequence of the same length, or None. Its
            ``object_mesh`` defaults to the prediction's.
        body_surface: hand regions for P_hand (default: built from ``rest_offsets``).
        contact_threshold_m: hand-joint-to-surface contact distance (0.05 m, CHOIS).
        label_threshold: probability above which a predicted contact label is "on".
        floor_height_m: floor for foot sliding; ``None`` estimates it per
            sequence as CHOIS does (:func:`~genhoi_core.metrics.motion.estimate_floor_height_m`).
    """
    mesh = _require_mesh(pred, "predicted")
    if gt is not None:
        if gt.num_frames != pred.num_frames:
            raise SequenceError(f"prediction has {pred.num_frames} frames but the ground truth has {gt.num_frames}")
        if not math.isclose(gt.fps, pred.fps, rel_tol=1e-6):
            raise SequenceError(f"prediction is at {pred.fps} Hz but the ground truth at {gt.fps} Hz")

    def floor_of(seq) -> float:
        return _motion.estimate_floor_height_m(seq.joints) if floor_height_m is None else float(floor_height_m)

    pred_hands = _contact.hand_contact(pred.joints, mesh, pred.object_pos, pred.object_rot,
                                       threshold_m=contact_threshold_m)
    pred_frames = _contact.frame_contact(pred_hands)
    pred_floor = floor_of(pred)
    values: dict[str, float] = {
        "num_frames": float(pred.num_frames),
        "contact_fraction": _contact.contact_fraction(pred_frames),
        "p_hand_cm": _contact.p_hand_cm(hand_surface_points(pred, body_surface), mesh,
                                        pred.object_pos, pred.object_rot),
        "foot_sliding_cm": _motion.foot_sliding_cm(pred.joints, floor_height_m=pred_floor),
        "floor_height_m": pred_floor,
        **_contact.label_agreement(pred.contacts, pred_hands, threshold=label_threshold),
    }
    if gt is not None:
        gt_mesh = gt.object_mesh if gt.object_mesh is not None else mesh
        gt_frames = _contact.frame_contact(_contact.hand_contact(
            gt.joints, gt_mesh, gt.object_pos, gt.object_rot, threshold_m=contact_threshold_m))
        lhand, rhand, hand = _motion.hand_joint_error_cm(pred.joints, gt.joints)
        values.update(_contact.contact_counts(pred_frames, gt_frames).as_dict())
        values.update({
            "gt_contact_fraction": _contact.contact_fraction(gt_frames),
            "gt_p_hand_cm": _contact.p_hand_cm(hand_surface_points(gt, body_surface), gt_mesh,
                                               gt.object_pos, gt.object_rot),
            "gt_foot_sliding_cm": _motion.foot_sliding_cm(gt.joints, floor_height_m=floor_of(gt)),
            "mpjpe_cm": _motion.mpjpe_cm(pred.joints, gt.joints),
            "t_root_cm": _motion.root_translation_error_cm(pred.root_pos, gt.root_pos),
            "t_obj_cm": _motion.object_translation_error_cm(pred.object_pos, gt.object_pos),
            "o_obj": _motion.object_rotation_error(pred.object_rot, gt.object_rot),
            "hand_jpe_cm": hand, "lhand_jpe_cm": lhand, "rhand_jpe_cm": rhand,
        })
    return SequenceMetrics(**values)


def evaluate_sequence(pred, gt=None, **kwargs) -> dict[str, float]:
    """:func:`compute_sequence_metrics` as a flat ``dict[str, float]`` (GT-only keys absent without GT)."""
    return compute_sequence_metrics(pred, gt, **kwargs).as_dict()


def aggregate(results) -> dict:
    """Average per-sequence metric dicts (as returned by :func:`evaluate_sequence`).

    Returns ``{"num_sequences": N, "mean": {key: float}, "std": {key: float},
    "count": {key: int}}``: for each key, the mean and population std over the
    sequences that have a finite value for it, and how many those are (e.g.
    GT-only keys count only sequences evaluated with a ground truth). Accepts
    :class:`SequenceMetrics` objects too.
    """
    rows = [r.as_dict() if isinstance(r, SequenceMetrics) else dict(r) for r in results]
    if not rows:
        raise GenHOIError("aggregate needs at least one per-sequence result")
    ordered = [k for k in SequenceMetrics.keys() if any(k in r for r in rows)]
    ordered += sorted({k for r in rows for k in r} - set(ordered))
    mean, std, count = {}, {}, {}
    for key in ordered:
        vals = np.array([float(r[key]) for r in rows if key in r and r[key] is not None], dtype=np.float64)
        vals = vals[np.isfinite(vals)]
        count[key] = int(vals.size)
        if vals.size:
            mean[key] = float(vals.mean())
            std[key] = float(vals.std())
    return {"num_sequences": len(rows), "mean": mean, "std": std, "count": count}
