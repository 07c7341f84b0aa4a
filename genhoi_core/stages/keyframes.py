"""Stage 1: Object-AnchorNet places the object at K keyframes of a human motion.

For each keyframe the posed body surface (the stand-in for SMPL-X vertices) is
expressed in the pelvis's canonical frame, AnchorNet predicts the object pose
from it, the canonical object keypoints and the text, and the pose is mapped
back to the world.
"""

from __future__ import annotations

import numpy as np
import torch

from genhoi_core import representation as rep
from genhoi_core import skeleton
from genhoi_core.body import BodySurface
from genhoi_core.sequence import HOISequence


@torch.no_grad()
def keyframe_object_poses(anchornet, window: HOISequence, keyframes, geometry, text_emb: torch.Tensor,
                          surface: BodySurface) -> np.ndarray:
    """(K, 4, 4) world object poses at ``keyframes`` of ``window`` from AnchorNet."""
    device = next(anchornet.parameters()).device
    human_world, global_rot = surface.pose_frames(window, keyframes)
    frames = [rep.CanonicalFrame.from_pelvis(window.root_pos[k].astype(np.float64), global_rot[i, 0])
              for i, k in enumerate(keyframes)]
    human = np.stack([f.to_canonical_points(h) for f, h in zip(frames, human_world)])
    hands = np.stack([f.to_canonical_points(window.joints[k_i, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]])
                      for f, k_i in zip(frames, keyframes)])
    k = len(keyframes)
    out = anchornet(torch.as_tensor(human, dtype=torch.float32, device=device),
                    geometry.keypoints[None].expand(k, -1, -1).to(device),
                    text_emb[:1].expand(k, -1).to(device), torch.as_tensor(hands, dtype=torch.float32, device=device))
    poses = np.tile(np.eye(4), (k, 1, 1))
    for i, frame in enumerate(frames):
        poses[i, :3, :3] = frame.to_world_rotations(out["rotation"][i].double().cpu().numpy())
        poses[i, :3, 3] = frame.to_world_points(out["translation"][i].double().cpu().numpy())
    return poses
