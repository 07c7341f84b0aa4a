"""Capsule body model: the stand-in for SMPL-X vertices.

No SMPL-X files can be had here (reference.md §4), so the human surface is a set
of capsules bound rigidly to skeleton joints. A fixed set of surface points,
sampled once per body shape, gives the human point cloud that both networks
consume; the hand-region indices are what P_hand needs. The same capsule table
sizes the MuJoCo humanoid (sim/) and the URDF, so geometry is defined once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from genhoi_core import rotations, skeleton

DEFAULT_NUM_POINTS = 4096  # surface points per body; >= 3000 so AnchorNet's KNN-3000 is a real subset
_MIN_POINTS_PER_PART = 48  # keeps small parts (hands, neck) represented
_HAND_PAD = 0.05  # metres past the hand joint, standing in for the fingers


@dataclass(frozen=True)
class BodyPart:
    """One capsule, rigid with its ``driver`` joint.

    The capsule runs from ``start`` + ``start_pad`` to ``end`` + ``end_pad`` in the
    rest pose (pads in metres, world axes of the rest pose); ``radius`` in metres.
    """

    name: str
    driver: str
    start: str
    end: str
    radius: float
    start_pad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    end_pad: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _limb(side: str, sign: float) -> tuple[BodyPart, ...]:
    s = side
    return (
        BodyPart(f"{s}_thigh", f"{s}_hip", f"{s}_hip", f"{s}_knee", 0.07),
        BodyPart(f"{s}_shin", f"{s}_knee", f"{s}_knee", f"{s}_ankle", 0.05),
        BodyPart(f"{s}_foot", f"{s}_ankle", f"{s}_ankle", f"{s}_foot", 0.028,
                 start_pad=(-0.04, 0.0, -0.035), end_pad=(0.03, 0.0, 0.005)),
        BodyPart(f"{s}_clavicle", f"{s}_collar", f"{s}_collar", f"{s}_shoulder", 0.05),
        BodyPart(f"{s}_upper_arm", f"{s}_shoulder", f"{s}_shoulder", f"{s}_elbow", 0.045),
        BodyPart(f"{s}_forearm", f"{s}_elbow", f"{s}_elbow", f"{s}_wrist", 0.037),
        BodyPart(f"{s}_hand", f"{s}_wrist", f"{s}_wrist", f"{s}_hand", 0.03,
                 end_pad=(0.0, sign * _HAND_PAD, 0.0)),
    )


BODY_PARTS: tuple[BodyPart, ...] = (
    BodyPart("pelvis", "pelvis", "left_hip", "right_hip", 0.10),
    BodyPart("lower_spine", "pelvis", "pelvis", "spine1", 0.11),
    BodyPart("spine", "spine1", "spine1", "spine2", 0.11),
    BodyPart("chest", "spine2", "spine2", "spine3", 0.12),
    BodyPart("upper_chest", "spine3", "spine3", "neck", 0.10),
    BodyPart("shoulders", "spine3", "left_collar", "right_collar", 0.07),
    BodyPart("neck", "neck", "neck", "head", 0.05),
    BodyPart("head", "head", "head", "head", 0.09, start_pad=(0.01, 0.0, 0.01), end_pad=(0.02, 0.0, 0.11)),
    *_limb("left", 1.0),
    *_limb("right", -1.0),
)
HAND_PARTS = ("left_hand", "right_hand")


def part_index(name: str) -> int:
    names = [part.name for part in BODY_PARTS]
    if name not in names:
        raise ValueError(f"unknown body part {name!r}; valid parts are {', '.join(names)}")
    return names.index(name)


def capsule_endpoints_rest(offsets: np.ndarray = skeleton.REST_OFFSETS) -> np.ndarray:
    """(P, 2, 3) capsule end points in the rest pose, pelvis at the origin (metres)."""
    rest = skeleton.rest_joints(offsets)
    idx = skeleton.joint_index
    return np.array([[rest[idx(p.start)] + p.start_pad, rest[idx(p.end)] + p.end_pad] for p in BODY_PARTS])


def capsule_radii() -> np.ndarray:
    return np.array([part.radius for part in BODY_PARTS])


def part_drivers() -> np.ndarray:
    return np.array([skeleton.joint_index(part.driver) for part in BODY_PARTS])


class BodySurface:
    """A fixed set of surface points bound to the skeleton.

    Each point stores its driver joint and its offset in that joint's frame at
    rest (rest global rotations are identity), so posing is one rigid transform
    per point: ``p = J[driver] + R_global[driver] @ offset``.
    """

    def __init__(self, *, offsets: np.ndarray = skeleton.REST_OFFSETS, num_points: int = DEFAULT_NUM_POINTS,
                 seed: int = 0):
        if not (num_points >= _MIN_POINTS_PER_PART * len(BODY_PARTS)):
            raise ValueError(f"num_points must be >= {_MIN_POINTS_PER_PART * len(BODY_PARTS)}, got {num_points}")
        self.offsets = np.asarray(offsets, np.float64)
        rest = skeleton.rest_joints(self.offsets)
        ends = capsule_endpoints_rest(self.offsets)
        radii = capsule_radii()
        lengths = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=-1)
        areas = 2 * np.pi * radii * lengths + 4 * np.pi * radii**2
        counts = self._allocate(areas, num_points)
        rng = np.random.default_rng(seed)
        points, parts = [], []
        for p, count in enumerate(counts):
            points.append(_sample_capsule(ends[p, 0], ends[p, 1], radii[p], count, rng))
            parts.append(np.full(count, p))
        self.part = np.concatenate(parts)
        drivers = part_drivers()
        self.driver = drivers[self.part]
        self.rest_points = np.concatenate(points)
        self.local_points = self.rest_points - rest[self.driver]
        self.hand_indices = {name: np.nonzero(self.part == part_index(name))[0] for name in HAND_PARTS}

    @staticmethod
    def _allocate(areas: np.ndarray, total: int) -> np.ndarray:
        spare = total - _MIN_POINTS_PER_PART * len(areas)
        counts = _MIN_POINTS_PER_PART + np.floor(spare * areas / areas.sum()).astype(int)
        counts[np.argmax(areas)] += total - counts.sum()
        return counts

    @property
    def num_points(self) -> int:
        return int(self.local_points.shape[0])

    def all_hand_indices(self) -> np.ndarray:
        return np.concatenate([self.hand_indices[name] for name in HAND_PARTS])

    def pose(self, joints, global_rot):
        """(..., 24, 3) joints + (..., 22, 3, 3) global rotations -> (..., N, 3) points."""
        is_numpy = isinstance(joints, np.ndarray)
        joints_t = torch.as_tensor(joints)
        rot_t = torch.as_tensor(global_rot, dtype=joints_t.dtype)
        local = torch.as_tensor(self.local_points, dtype=joints_t.dtype, device=joints_t.device)
        driver = torch.as_tensor(self.driver, device=joints_t.device)
        points = joints_t[..., driver, :] + (rot_t[..., driver, :, :] @ local[..., None])[..., 0]
        return points.numpy() if is_numpy else points

    def pose_frames(self, sequence, frames) -> tuple[np.ndarray, np.ndarray]:
        """Surface points (F, N, 3) and global joint rotations (F, 22, 3, 3) of an
        HOISequence at ``frames`` (rotations from its 6D channels), float64."""
        local_rot = rotations.rot6d_to_matrix(sequence.local_rot6d[frames].astype(np.float64))
        _, global_rot = skeleton.forward_kinematics(sequence.root_pos[frames].astype(np.float64), local_rot,
                                                    sequence.rest_offsets.astype(np.float64))
        return self.pose(sequence.joints[frames].astype(np.float64), global_rot), global_rot

    def pose_sequence(self, sequence) -> np.ndarray:
        """(T, N, 3) surface points of every frame of an HOISequence, float32."""
        return self.pose_frames(sequence, slice(None))[0].astype(np.float32)


def _sample_capsule(a: np.ndarray, b: np.ndarray, radius: float, count: int, rng) -> np.ndarray:
    """Uniform points on the surface of the capsule with axis a->b."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    direction = axis / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(direction, helper)
    u /= np.linalg.norm(u)
    v = np.cross(direction, u)
    cylinder_area = 2 * np.pi * radius * length
    sphere_area = 4 * np.pi * radius**2
    on_cylinder = rng.random(count) < cylinder_area / (cylinder_area + sphere_area)
    out = np.empty((count, 3))
    n_cyl = int(on_cylinder.sum())
    theta = rng.uniform(0, 2 * np.pi, n_cyl)
    height = rng.uniform(0, length, n_cyl)
    out[on_cylinder] = (a + height[:, None] * direction
                        + radius * (np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * v))
    n_sph = count - n_cyl
    dirs = rng.normal(size=(n_sph, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    # A sphere point on the +axis side belongs to the cap at b, the rest to the cap at a.
    along = dirs @ direction
    centre = np.where((along >= 0)[:, None], b, a)
    out[~on_cylinder] = centre + radius * dirs
    return out
