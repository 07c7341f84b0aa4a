"""Physical-consistency figures of one sequence (issue 13's measurements).

* **keyframe seams**: frames whose object displacement exceeds 3x the median of
  its 4 neighbours' displacements plus 1 cm -- a one-frame jump the local motion
  does not explain;
* **bone-length range**: the largest change over time of any bone's length (cm);
  0 for a body that is the FK of its rotations;
* **untouched motion**: frames where the object moves faster than 5 cm/s while
  no body capsule is within 5 cm of its surface (telekinesis);
* **head below the pelvis**: frames where the head joint is lower than the pelvis joint, a fold
  none of the interaction types asks for (issue 14: the old prior's "generic bend").
"""

from __future__ import annotations

import numpy as np

from genhoi_core import body, skeleton
from genhoi_core.geometry.grid_sdf import GridSDF, grid_sdf_of

SEAM_NEIGHBOURS = 4  # displacements compared with each frame's (2 before, 2 after)
SEAM_FACTOR = 3.0  # a jump is this many times the neighbours' median ...
SEAM_SLACK_M = 0.01  # ... plus this (m)
UNTOUCHED_SPEED_M_S = 0.05  # object speed above this counts as moving
TOUCH_DISTANCE_M = 0.05  # a body capsule within this of the object surface touches it
_HEAD = skeleton.joint_index("head")
_AXIS_SAMPLES = 5  # points along each capsule axis for the touch distance
_CM = 100.0


def seam_frames(positions: np.ndarray) -> np.ndarray:
    """Indices t of the displacements positions[t] -> positions[t + 1] that are seams."""
    step = np.linalg.norm(np.diff(np.asarray(positions, np.float64), axis=0), axis=1)
    half = SEAM_NEIGHBOURS // 2
    bad = []
    for t in range(len(step)):
        neighbours = np.concatenate([step[max(0, t - half):t], step[t + 1:t + 1 + half]])
        if len(neighbours) and step[t] > SEAM_FACTOR * np.median(neighbours) + SEAM_SLACK_M:
            bad.append(t)
    return np.array(bad, int)


def bone_length_range_cm(joints: np.ndarray) -> float:
    """Largest (max - min) over time of any bone's length, cm."""
    joints = np.asarray(joints, np.float64)
    parents = np.array(skeleton.PARENTS[1:])
    lengths = np.linalg.norm(joints[:, 1:] - joints[:, parents], axis=-1)
    return float(np.ptp(lengths, axis=0).max()) * _CM


def body_object_distance_m(seq, sdf: GridSDF | None = None) -> np.ndarray:
    """(T,) smallest distance from any body capsule to the object surface (m, negative when inside)."""
    sdf = sdf or grid_sdf_of(seq.object_mesh)
    from genhoi_core.rotations import rot6d_to_matrix

    offsets = np.asarray(seq.rest_offsets, np.float64)
    _, global_rot = skeleton.forward_kinematics(np.asarray(seq.root_pos, np.float64),
                                                rot6d_to_matrix(np.asarray(seq.local_rot6d, np.float64)), offsets)
    joints = np.asarray(seq.joints, np.float64)
    rest = skeleton.rest_joints(offsets)
    drivers = body.part_drivers()
    local = body.capsule_endpoints_rest(offsets) - rest[drivers][:, None]
    ends = joints[:, drivers, None] + np.einsum("tpij,pej->tpei", global_rot[:, drivers], local)
    u = np.linspace(0.0, 1.0, _AXIS_SAMPLES)[None, None, :, None]
    axes = ends[:, :, :1] + u * (ends[:, :, 1:] - ends[:, :, :1])
    rot = np.asarray(seq.object_rot, np.float64)
    in_object = np.einsum("tji,tpsj->tpsi", rot, axes - np.asarray(seq.object_pos, np.float64)[:, None, None])
    distance = sdf(in_object) - body.capsule_radii()[None, :, None]
    return distance.min(axis=(1, 2))


def untouched_motion_frames(seq, sdf: GridSDF | None = None) -> int:
    """Frames where the object moves faster than UNTOUCHED_SPEED_M_S with no body part touching it."""
    if seq.num_frames < 2 or seq.object_mesh is None:
        return 0
    speed = np.linalg.norm(np.diff(np.asarray(seq.object_pos, np.float64), axis=0), axis=1) * seq.fps
    far = body_object_distance_m(seq, sdf)[:-1] > TOUCH_DISTANCE_M
    return int(((speed > UNTOUCHED_SPEED_M_S) & far).sum())


def head_below_pelvis_frames(joints: np.ndarray) -> int:
    """Frames of (T, 24, 3) ``joints`` whose head joint is lower than the pelvis joint."""
    joints = np.asarray(joints, np.float64)
    return int((joints[:, _HEAD, 2] < joints[:, 0, 2]).sum())


def physical_figures(seq) -> dict[str, float]:
    """The figures above for one sequence (counts in frames, lengths in cm)."""
    return {"keyframe_seams": float(len(seam_frames(seq.object_pos))),
            "bone_length_range_cm": bone_length_range_cm(seq.joints),
            "untouched_motion_frames": float(untouched_motion_frames(seq)),
            "head_below_pelvis_frames": float(head_below_pelvis_frames(seq.joints))}
