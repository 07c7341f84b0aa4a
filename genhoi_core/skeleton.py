"""The genhoi skeleton: 24 SMPL joint positions driven by 22 local rotations.

Joints 0-21 are the SMPL body joints and carry a local rotation each; joints 22
and 23 (``left_hand``/``right_hand``) are fixed offsets from the wrists, as in the
CHOIS/OMOMO representation (22 rotations, 24 positions).

World frame (reference.md §3, REP-103): x forward, y left, z up, metres. The rest
pose is SMPL's T-pose (arms along +-y), with zero local rotations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from genhoi_core.errors import SkeletonError

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee",
    "spine2", "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot",
    "neck", "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
)
NUM_JOINTS = 24  # joint positions per frame
NUM_ROTATED_JOINTS = 22  # joints with a local rotation (pelvis..right_wrist)
PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)

LEFT_HAND, RIGHT_HAND = 22, 23
LEFT_WRIST, RIGHT_WRIST = 20, 21
LEFT_ANKLE, RIGHT_ANKLE = 7, 8
LEFT_FOOT, RIGHT_FOOT = 10, 11  # SMPL "foot" joints sit at the toes
FOOT_JOINTS = (LEFT_ANKLE, RIGHT_ANKLE, LEFT_FOOT, RIGHT_FOOT)
CONTACT_NAMES: tuple[str, ...] = ("left_hand", "right_hand", "left_foot", "right_foot")

# SMPL neutral-shape joint offsets from the parent joint, converted from SMPL's
# (x left, y up, z forward) to genhoi's (x forward, y left, z up). Metres.
_SMPL_OFFSETS_XLEFT_YUP_ZFWD = np.array([
    [0.0, 0.0, 0.0],
    [0.0713, -0.0908, -0.0043], [-0.0659, -0.0914, -0.0068], [-0.0007, 0.1144, -0.0414],
    [0.0345, -0.3852, 0.0125], [-0.0379, -0.3865, 0.0132], [0.0050, 0.1360, 0.0170],
    [-0.0156, -0.3934, -0.0436], [0.0161, -0.3898, -0.0392], [0.0011, 0.0530, 0.0030],
    [0.0263, -0.0561, 0.1193], [-0.0259, -0.0534, 0.1218], [-0.0135, 0.2158, -0.0332],
    [0.0781, 0.1188, -0.0104], [-0.0820, 0.1173, -0.0122], [0.0103, 0.0886, 0.0504],
    [0.1222, 0.0451, -0.0191], [-0.1133, 0.0460, -0.0088], [0.2552, -0.0145, -0.0225],
    [-0.2600, -0.0137, -0.0202], [0.2658, 0.0130, -0.0073], [-0.2705, 0.0082, -0.0061],
    [0.0869, -0.0107, -0.0155], [-0.0890, -0.0092, -0.0132],
])
REST_OFFSETS = _SMPL_OFFSETS_XLEFT_YUP_ZFWD[:, [2, 0, 1]].copy()
REST_OFFSETS.setflags(write=False)

_ANKLE_HEIGHT = 0.08  # metres: ankle joint above the floor when standing flat

_LEG_JOINTS = (1, 2, 4, 5, 7, 8, 10, 11)
_ARM_JOINTS = (16, 17, 18, 19, 20, 21, 22, 23)
_SPINE_JOINTS = (3, 6, 9, 12, 15)


def joint_index(name: str) -> int:
    """Index of a joint by name, with the valid names in the error."""
    try:
        return JOINT_NAMES.index(name)
    except ValueError:
        raise SkeletonError(f"unknown joint {name!r}; valid joints are {', '.join(JOINT_NAMES)}") from None


@dataclass(frozen=True)
class BodyShape:
    """Body proportions as scale factors on the SMPL neutral skeleton (unitless)."""

    height_scale: float = 1.0  # every bone
    leg_scale: float = 1.0  # hips..toes, on top of height_scale
    arm_scale: float = 1.0  # shoulders..hands
    torso_scale: float = 1.0  # spine, neck and head

    def offsets(self) -> np.ndarray:
        """(24, 3) parent-relative joint offsets in metres."""
        scale = np.full(NUM_JOINTS, self.height_scale)
        scale[list(_LEG_JOINTS)] *= self.leg_scale
        scale[list(_ARM_JOINTS)] *= self.arm_scale
        scale[list(_SPINE_JOINTS)] *= self.torso_scale
        return REST_OFFSETS * scale[:, None]


def rest_joints(offsets: np.ndarray = REST_OFFSETS) -> np.ndarray:
    """(24, 3) joint positions of the T-pose with the pelvis at the origin."""
    joints = np.zeros((NUM_JOINTS, 3))
    for j in range(1, NUM_JOINTS):
        joints[j] = joints[PARENTS[j]] + offsets[j]
    return joints


def standing_root_height(offsets: np.ndarray = REST_OFFSETS) -> float:
    """Pelvis height (metres) when standing straight with the ankles at their floor height."""
    rest = rest_joints(offsets)
    return float(_ANKLE_HEIGHT - min(rest[LEFT_ANKLE, 2], rest[RIGHT_ANKLE, 2]))


def forward_kinematics(root_pos, local_rot, offsets=None):
    """Global joints from a root translation and 22 local rotation matrices.

    Args:
        root_pos: (..., 3) pelvis position in metres, world frame.
        local_rot: (..., 22, 3, 3) rotation of each joint relative to its parent;
            ``local_rot[..., 0, :, :]`` is the pelvis orientation in the world.
        offsets: (24, 3) or (..., 24, 3) parent-relative offsets; default SMPL neutral.

    Returns:
        ``(joints (..., 24, 3), global_rot (..., 22, 3, 3))``. numpy in, numpy out.
    """
    is_numpy = isinstance(local_rot, np.ndarray)
    root_pos_t = torch.as_tensor(root_pos)
    local_rot_t = torch.as_tensor(local_rot)
    if local_rot_t.shape[-3:] != (NUM_ROTATED_JOINTS, 3, 3):
        raise SkeletonError(f"local_rot must have trailing shape (22, 3, 3), got {tuple(local_rot_t.shape)}")
    if root_pos_t.shape[-1] != 3:
        raise SkeletonError(f"root_pos must have trailing dimension 3, got {tuple(root_pos_t.shape)}")
    dtype = local_rot_t.dtype
    offsets_t = torch.as_tensor(np.array(REST_OFFSETS if offsets is None else offsets), dtype=dtype,
                                device=local_rot_t.device)
    if offsets_t.shape[-2:] != (NUM_JOINTS, 3):
        raise SkeletonError(f"offsets must have trailing shape (24, 3), got {tuple(offsets_t.shape)}")
    root_pos_t = root_pos_t.to(dtype)
    batch = local_rot_t.shape[:-3]
    offsets_t = offsets_t.expand(*batch, NUM_JOINTS, 3)
    global_rot = [local_rot_t[..., 0, :, :]]
    joints = [root_pos_t.expand(*batch, 3)]
    for j in range(1, NUM_JOINTS):
        parent = PARENTS[j]
        joints.append(joints[parent] + (global_rot[parent] @ offsets_t[..., j, :, None])[..., 0])
        if j < NUM_ROTATED_JOINTS:
            global_rot.append(global_rot[parent] @ local_rot_t[..., j, :, :])
    joints_t = torch.stack(joints, dim=-2)
    global_rot_t = torch.stack(global_rot, dim=-3)
    if is_numpy:
        return joints_t.detach().numpy(), global_rot_t.detach().numpy()
    return joints_t, global_rot_t


def global_to_local_rotations(global_rot):
    """Inverse of the rotation part of FK: (..., 22, 3, 3) global -> local."""
    is_numpy = isinstance(global_rot, np.ndarray)
    g = torch.as_tensor(global_rot)
    local = [g[..., 0, :, :]]
    for j in range(1, NUM_ROTATED_JOINTS):
        local.append(g[..., PARENTS[j], :, :].transpose(-1, -2) @ g[..., j, :, :])
    out = torch.stack(local, dim=-3)
    return out.numpy() if is_numpy else out


# Each joint's counterpart on the other side of the body (left_* <-> right_*; the spine maps to itself).
MIRRORED_JOINTS: tuple[int, ...] = tuple(
    JOINT_NAMES.index(n.replace("left_", "@").replace("right_", "left_").replace("@", "right_")) for n in JOINT_NAMES)
_BODY_MIRROR = np.diag([1.0, -1.0, 1.0])  # reflection of the body frame's y (left) axis


def mirrored_motion(root_pos: np.ndarray, local_rot: np.ndarray, offsets: np.ndarray):
    """The same motion done by the other side of the body: ``(root_pos, local_rot, offsets)`` reflected in
    the vertical plane through the first frame's pelvis along its heading, left and right joints swapped.

    Its FK is the reflection of the original's joints, joint for joint with the sides swapped: with
    the world reflection W and the body frame's M (y -> -y), a joint's global rotation becomes
    W G M, so every local rotation below the root is M L M and the offsets are M times their
    counterpart's. Returns arrays of the input shapes ((T, 3), (T, 22, 3, 3), (24, 3)).
    """
    root_pos, local_rot = np.asarray(root_pos, np.float64), np.asarray(local_rot, np.float64)
    forward = local_rot[0, 0, :2, 0]  # the pelvis' x (forward) axis at the first frame, on the floor
    yaw = float(np.arctan2(forward[1], forward[0]))
    c, s = np.cos(yaw), np.sin(yaw)
    heading = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    world = heading @ _BODY_MIRROR @ heading.T  # reflection in the vertical plane along the heading
    pivot = np.array([root_pos[0, 0], root_pos[0, 1], 0.0])
    rotated = list(MIRRORED_JOINTS[:NUM_ROTATED_JOINTS])
    mirrored = _BODY_MIRROR @ local_rot[:, rotated] @ _BODY_MIRROR
    mirrored[:, 0] = world @ local_rot[:, 0] @ _BODY_MIRROR
    new_root = pivot + (root_pos - pivot) @ world.T
    new_offsets = np.asarray(offsets, np.float64)[list(MIRRORED_JOINTS)] @ _BODY_MIRROR
    return new_root, mirrored, new_offsets
