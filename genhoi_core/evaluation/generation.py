"""Stage-2 evaluation: whole generated sequences against ground truth.

For each held-out sequence the ground-truth human motion is the input motion
(as in the paper's evaluation, where test motions condition the generation),
and each method produces the sequence; metrics come from
:func:`genhoi_core.metrics.evaluate_sequence` against the ground truth.

Methods:
* ``genhoi``: AnchorNet keyframes + ContactDM (the full model);
* ``genhoi_gt``: ground-truth keyframe object poses + ContactDM (GenHOI-GT);
* ``wo_ca``: the text + object model without the contact-aware parts (it
  generates human and object; the paper's "w/o CA");
* ``interpolation``: the given motion with the object interpolated between the
  AnchorNet keyframe poses (linear position, slerp rotation), held before the
  first and after the last keyframe; contact labels are 0.
"""

from __future__ import annotations

import numpy as np

from genhoi_core import representation as rep
from genhoi_core import rotations
from genhoi_core.metrics import aggregate, evaluate_sequence
from genhoi_core.models.guidance import GuidanceConfig
from genhoi_core.pipeline import SamplerOptions
from genhoi_core.sequence import HOISequence

METHODS = ("genhoi", "genhoi_gt", "wo_ca", "interpolation")


def interpolate_object(motion: HOISequence, keyframes, poses: np.ndarray) -> HOISequence:
    """The keyframe-interpolation baseline for one window."""
    frames = np.arange(motion.num_frames)
    keyframes = np.asarray(keyframes)
    pos = np.stack([np.interp(frames, keyframes, poses[:, :3, 3][:, d]) for d in range(3)], axis=1)
    rot = np.empty((motion.num_frames, 3, 3))
    for t in frames:
        k = int(np.clip(np.searchsorted(keyframes, t, side="right") - 1, 0, len(keyframes) - 2))
        w = float(np.clip((t - keyframes[k]) / (keyframes[k + 1] - keyframes[k]), 0.0, 1.0))
        rot[t] = rotations.slerp_matrix(poses[k, :3, :3], poses[k + 1, :3, :3], np.array(w))
    return HOISequence(joints=motion.joints, local_rot6d=motion.local_rot6d, root_pos=motion.root_pos,
                       object_pos=pos, object_rot=rot, contacts=np.zeros((motion.num_frames, 4)), fps=motion.fps,
                       text=motion.text, object_mesh=motion.object_mesh, rest_offsets=motion.rest_offsets)


def _gt_keyframe_poses(gt: HOISequence, keyframes) -> np.ndarray:
    poses = np.tile(np.eye(4), (len(keyframes), 1, 1))
    poses[:, :3, :3] = gt.object_rot[keyframes]
    poses[:, :3, 3] = gt.object_pos[keyframes]
    return poses


def evaluate_generation(pipeline, sequences, *, steps: int = 10, seed: int = 0, guidance: bool = True,
                        methods=METHODS, progress=None) -> dict:
    """Aggregated metrics per method over ``sequences`` (ground-truth HOISequences)."""
    sampler = SamplerOptions(steps=steps, guidance=GuidanceConfig(enabled=guidance))
    keyframes = rep.keyframe_indices(rep.WINDOW_FRAMES, pipeline.contactdm.config.num_keyframes)
    per_method: dict[str, list[dict]] = {m: [] for m in methods}
    for i, gt in enumerate(sequences):
        mesh = gt.object_mesh
        full = pipeline.generate(gt.text, mesh, motion=gt, seed=seed + i, sampler=sampler)
        if "genhoi" in methods:
            per_method["genhoi"].append(evaluate_sequence(full.sequence, gt))
        if "genhoi_gt" in methods:
            result = pipeline.generate(gt.text, mesh, motion=gt, seed=seed + i, sampler=sampler,
                                       keyframe_object_poses=_gt_keyframe_poses(gt, keyframes))
            per_method["genhoi_gt"].append(evaluate_sequence(result.sequence, gt))
        if "wo_ca" in methods and pipeline.prior is not None:
            wo_ca = pipeline.sample_prior(gt.text, mesh, seed=seed + i, sampler=sampler,
                                          start=rep.CanonicalFrame.of_sequence(gt))
            per_method["wo_ca"].append(evaluate_sequence(wo_ca, gt))
        if "interpolation" in methods:
            baseline = interpolate_object(gt, keyframes, full.keyframe_object_poses)
            per_method["interpolation"].append(evaluate_sequence(baseline, gt))
        if progress:
            progress(i + 1, len(sequences))
    return {m: aggregate(v) for m, v in per_method.items() if v}
