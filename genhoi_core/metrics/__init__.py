"""Evaluation metrics of GenHOI / CHOIS (see docs/metrics.md for definitions and units).

* :mod:`.contact`  -- geometric hand-object contact (precision / recall / F1, C%),
  P_hand penetration, contact-label agreement;
* :mod:`.motion`   -- MPJPE, T_root, T_obj, O_obj, hand joint error, foot sliding;
* :mod:`.evaluate` -- :func:`evaluate_sequence` (one sequence -> ``dict[str, float]``)
  and :func:`aggregate` (mean over sequences).

Every length is reported in centimetres and named ``*_cm``; ratios and
``o_obj`` are unitless.
"""

from genhoi_core.metrics.contact import (
    CONTACT_THRESHOLD_M,
    LABEL_THRESHOLD,
    ContactCounts,
    contact_counts,
    contact_fraction,
    frame_contact,
    hand_contact,
    hand_joint_signed_distance_m,
    label_agreement,
    p_hand_cm,
    penetration_depth_m,
    points_to_object_frame,
)
from genhoi_core.metrics.evaluate import (
    SequenceMetrics,
    aggregate,
    compute_sequence_metrics,
    evaluate_sequence,
    hand_surface_points,
)
from genhoi_core.metrics.motion import (
    ANKLE_HEIGHT_THRESHOLD_M,
    TOE_HEIGHT_THRESHOLD_M,
    estimate_floor_height_m,
    foot_sliding_cm,
    hand_joint_error_cm,
    mpjpe_cm,
    object_rotation_error,
    object_translation_error_cm,
    root_translation_error_cm,
)

__all__ = [
    "ANKLE_HEIGHT_THRESHOLD_M",
    "CONTACT_THRESHOLD_M",
    "LABEL_THRESHOLD",
    "TOE_HEIGHT_THRESHOLD_M",
    "ContactCounts",
    "SequenceMetrics",
    "aggregate",
    "compute_sequence_metrics",
    "contact_counts",
    "contact_fraction",
    "estimate_floor_height_m",
    "evaluate_sequence",
    "foot_sliding_cm",
    "frame_contact",
    "hand_contact",
    "hand_joint_error_cm",
    "hand_joint_signed_distance_m",
    "hand_surface_points",
    "label_agreement",
    "mpjpe_cm",
    "object_rotation_error",
    "object_translation_error_cm",
    "p_hand_cm",
    "penetration_depth_m",
    "points_to_object_frame",
    "root_translation_error_cm",
]
