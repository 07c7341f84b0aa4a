"""The per-frame feature vector ContactDM diffuses, and the canonical frame.

Layout (CHOIS-style, reference.md §1), D = 217 channels per frame:

    [ 0:72 )   global joint positions, 24 x 3, metres, canonical frame
    [72:204)   local joint rotations, 22 x 6D
    [204:207)  object position (canonical-mesh centroid), metres
    [207:213)  object rotation, 6D
    [213:217)  contact probabilities: left hand, right hand, left foot, right foot

Windows are expressed in a canonical frame: the pelvis of the first frame sits
above the origin and faces +x. That removes the start position and heading
from what the networks must learn; :class:`CanonicalFrame` maps back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from genhoi_core import rotations, skeleton
from genhoi_core.sequence import HOISequence

JOINTS = slice(0, 72)
ROT6D = slice(72, 204)
OBJECT_POS = slice(204, 207)
OBJECT_ROT6D = slice(207, 213)
CONTACTS = slice(213, 217)
FEATURE_DIM = 217
HUMAN = slice(0, 204)
OBJECT = slice(204, 213)

WINDOW_FRAMES = 120  # frames per diffusion window (4 s at 30 fps)
DEFAULT_FPS = 30.0  # Hz


def keyframe_indices(num_frames: int = WINDOW_FRAMES, num_keyframes: int = 5) -> np.ndarray:
    """K keyframes at linspace(T/6, 5T/6, K), as the public GenHOI code picks them."""
    if num_keyframes < 1:
        raise ValueError(f"num_keyframes must be >= 1, got {num_keyframes}")
    if num_keyframes == 1:
        return np.array([num_frames // 2])
    return np.round(np.linspace(num_frames / 6, 5 * num_frames / 6, num_keyframes)).astype(int)


@dataclass(frozen=True)
class CanonicalFrame:
    """World <- canonical transform: ``p_world = yaw_rot @ p_canonical + offset``."""

    yaw_rot: np.ndarray  # (3, 3) rotation about z
    offset: np.ndarray  # (3,) metres; z is 0 so heights stay heights

    @classmethod
    def of_sequence(cls, seq: HOISequence, frame: int = 0) -> "CanonicalFrame":
        pelvis_rot = rotations.rot6d_to_matrix(seq.local_rot6d[frame, 0].astype(np.float64))
        return cls.from_pelvis(seq.root_pos[frame].astype(np.float64), pelvis_rot)

    @classmethod
    def from_pelvis(cls, root_pos: np.ndarray, pelvis_rot: np.ndarray) -> "CanonicalFrame":
        forward = pelvis_rot[:, 0]
        yaw = float(np.arctan2(forward[1], forward[0]))
        c, s = np.cos(yaw), np.sin(yaw)
        yaw_rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return cls(yaw_rot=yaw_rot, offset=np.array([root_pos[0], root_pos[1], 0.0]))

    def to_canonical_points(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points, np.float64) - self.offset) @ self.yaw_rot

    def to_world_points(self, points):
        if isinstance(points, torch.Tensor):
            rot = torch.as_tensor(self.yaw_rot, dtype=points.dtype, device=points.device)
            off = torch.as_tensor(self.offset, dtype=points.dtype, device=points.device)
            return points @ rot.T + off
        return np.asarray(points, np.float64) @ self.yaw_rot.T + self.offset

    def to_canonical_rotations(self, rot: np.ndarray) -> np.ndarray:
        return self.yaw_rot.T @ np.asarray(rot, np.float64)

    def to_world_rotations(self, rot):
        if isinstance(rot, torch.Tensor):
            return torch.as_tensor(self.yaw_rot, dtype=rot.dtype, device=rot.device) @ rot
        return self.yaw_rot @ np.asarray(rot, np.float64)


def sequence_to_features(seq: HOISequence, frame: CanonicalFrame | None = None) -> np.ndarray:
    """(T, 217) float32 features of a sequence in ``frame`` (default: its own canonical frame)."""
    frame = frame or CanonicalFrame.of_sequence(seq)
    local_rot = rotations.rot6d_to_matrix(seq.local_rot6d.astype(np.float64))
    local_rot[:, 0] = frame.to_canonical_rotations(local_rot[:, 0])
    joints = frame.to_canonical_points(seq.joints)
    obj_pos = frame.to_canonical_points(seq.object_pos)
    obj_rot = frame.to_canonical_rotations(seq.object_rot)
    features = np.concatenate([
        joints.reshape(seq.num_frames, -1),
        rotations.matrix_to_rot6d(local_rot).reshape(seq.num_frames, -1),
        obj_pos, rotations.matrix_to_rot6d(obj_rot), seq.contacts,
    ], axis=1)
    return features.astype(np.float32)


def features_to_sequence(features, frame: CanonicalFrame, *, fps: float = DEFAULT_FPS, text: str = "",
                         object_mesh=None, rest_offsets=None, metadata=None, joints_from_fk: bool = False,
                         **kwargs) -> HOISequence:
    """Decode (T, 217) features back to a world-frame HOISequence.

    With ``joints_from_fk`` the joint positions are recomputed from the decoded
    rotations (always a valid skeleton); otherwise the predicted positions are
    kept, as CHOIS reports them.
    """
    x = torch.as_tensor(features, dtype=torch.float64).detach().cpu().numpy()
    num_frames = x.shape[0]
    local_rot = rotations.rot6d_to_matrix(x[:, ROT6D].reshape(num_frames, 22, 6))
    local_rot[:, 0] = frame.to_world_rotations(local_rot[:, 0])
    joints = frame.to_world_points(x[:, JOINTS].reshape(num_frames, 24, 3))
    offsets = skeleton.REST_OFFSETS if rest_offsets is None else np.asarray(rest_offsets)
    root_pos = joints[:, 0]
    if joints_from_fk:
        joints, _ = skeleton.forward_kinematics(root_pos, local_rot, offsets)
    obj_rot = frame.to_world_rotations(rotations.rot6d_to_matrix(x[:, OBJECT_ROT6D]))
    return HOISequence(joints=joints, local_rot6d=rotations.matrix_to_rot6d(local_rot), root_pos=root_pos,
                       object_pos=frame.to_world_points(x[:, OBJECT_POS]), object_rot=obj_rot,
                       contacts=np.clip(x[:, CONTACTS], 0.0, 1.0), fps=fps, text=text, object_mesh=object_mesh,
                       rest_offsets=offsets, metadata=dict(metadata or {}), **kwargs)


@dataclass
class FeatureNormalizer:
    """Per-channel standardisation; the contact channels stay raw probabilities."""

    mean: torch.Tensor  # (217,)
    std: torch.Tensor  # (217,)

    _MIN_STD = 1e-3  # channels that barely vary are not blown up

    @classmethod
    def fit(cls, features: torch.Tensor) -> "FeatureNormalizer":
        flat = features.reshape(-1, FEATURE_DIM).double()
        mean, std = flat.mean(0), flat.std(0).clamp_min(cls._MIN_STD)
        mean[CONTACTS], std[CONTACTS] = 0.0, 1.0
        return cls(mean=mean.float(), std=std.float())

    def widened_to(self, data: "FeatureNormalizer") -> tuple["FeatureNormalizer", list[int]]:
        """This normaliser with the channels it saw constant (std at _MIN_STD) taken from ``data``'s
        fit where they vary there, and the indices of those channels.

        Fine-tuning keeps a checkpoint's normaliser so that its weights see the features they were
        trained on; but a channel its data never moved (an object's tilt, in data of upright objects
        only) would divide new data's values by 1e-3, and a tipped-over object's would reach 1000.
        """
        floor = self.std <= self._MIN_STD * 1.01
        moved = floor & (data.std > self._MIN_STD * 1.01)
        moved[CONTACTS] = False
        mean, std = self.mean.clone(), self.std.clone()
        mean[moved], std[moved] = data.mean[moved], data.std[moved]
        return FeatureNormalizer(mean=mean, std=std), [int(i) for i in torch.nonzero(moved).flatten()]

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean.to(x)) / self.std.to(x)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std.to(x) + self.mean.to(x)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"normalizer.mean": self.mean, "normalizer.std": self.std}

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor]) -> "FeatureNormalizer":
        return cls(mean=state["normalizer.mean"].float(), std=state["normalizer.std"].float())
