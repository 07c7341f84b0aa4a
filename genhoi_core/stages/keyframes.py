"""Stage 1: Object-AnchorNet places the object at K keyframes of a human motion.

For each keyframe the posed body surface (the stand-in for SMPL-X vertices) is
expressed in the pelvis's canonical frame, AnchorNet predicts the object pose
from it, the canonical object keypoints and the text, and the pose is mapped
back to the world. The keyframes of all candidates go through the network as
one batch.
"""

from __future__ import annotations

import numpy as np
import torch

from genhoi_core import representation as rep
from genhoi_core import skeleton
from genhoi_core.body import BodySurface
from genhoi_core.sequence import HOISequence


@torch.no_grad()
def keyframe_object_poses_batch(anchornet, windows: list[HOISequence], keyframes, geometry, text_emb: torch.Tensor,
                                surfaces: list[BodySurface]) -> list[np.ndarray]:
    """One (K, 4, 4) array of world object poses per window, all windows in one AnchorNet batch."""
    device = next(anchornet.parameters()).device
    frames, human, hands = [], [], []
    for window, surface in zip(windows, surfaces):
        human_world, global_rot = surface.pose_frames(window, keyframes)
        for i, k in enumerate(keyframes):
            frame = rep.CanonicalFrame.from_pelvis(window.root_pos[k].astype(np.float64), global_rot[i, 0])
            frames.append(frame)
            human.append(frame.to_canonical_points(human_world[i]))
            hands.append(frame.to_canonical_points(window.joints[k, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]]))
    n = len(frames)
    out = anchornet(torch.as_tensor(np.stack(human), dtype=torch.float32, device=device),
                    geometry.keypoints[None].expand(n, -1, -1).to(device),
                    text_emb[:1].expand(n, -1).to(device),
                    torch.as_tensor(np.stack(hands), dtype=torch.float32, device=device))
    poses = np.tile(np.eye(4), (n, 1, 1))
    for i, frame in enumerate(frames):
        poses[i, :3, :3] = frame.to_world_rotations(out["rotation"][i].double().cpu().numpy())
        poses[i, :3, 3] = frame.to_world_points(out["translation"][i].double().cpu().numpy())
    return list(poses.reshape(len(windows), len(keyframes), 4, 4))


def keyframe_object_poses(anchornet, window: HOISequence, keyframes, geometry, text_emb: torch.Tensor,
                          surface: BodySurface) -> np.ndarray:
    """(K, 4, 4) world object poses at ``keyframes`` of ``window`` from AnchorNet."""
    return keyframe_object_poses_batch(anchornet, [window], keyframes, geometry, text_emb, [surface])[0]
