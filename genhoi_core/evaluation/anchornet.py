"""``genhoi eval anchornet``: stage-1 keyframe recovery against two baselines.

On the keyframes (frames 20/40/60/80/100) of every held-out sequence, each
method places the object; we report, per split:

* object centre error (cm), orientation error (degrees, and O_obj unitless);
* Chamfer distance between predicted and true posed object points (cm,
  symmetric mean of nearest-neighbour distances);
* at keyframes with a ground-truth hand contact: hand-joint distance to the
  predicted object surface (cm) and hand-surface penetration P_hand (cm).

Baselines: ``mean_hand`` puts the object at the mean of the two hand joints in
its canonical orientation in the body frame; ``nearest_neighbour`` retrieves the
training frame whose body pose is closest (joint positions in the pose frame)
and copies its object pose relative to the body.
"""

from __future__ import annotations

import numpy as np
import torch

from genhoi_core import representation as rep
from genhoi_core import rotations, skeleton
from genhoi_core.data.dataset import AnchorFrameDataset
from genhoi_core.metrics.contact import hand_joint_signed_distance_m, p_hand_cm
from genhoi_core.metrics.motion import object_rotation_error

METHODS = ("anchornet", "mean_hand", "nearest_neighbour")
_CHAMFER_POINTS = 500  # object points per frame used for Chamfer distance


def _pose_frame_joints(dataset: AnchorFrameDataset, i: int) -> np.ndarray:
    s_i, t = dataset.samples[i]
    seq = dataset.cache.sequences[s_i]
    return dataset.pose_frame(s_i, t).to_canonical_points(seq.joints[t])


class NearestNeighbourBaseline:
    """Copy the body-relative object pose of the most similar training body pose."""

    def __init__(self, train: AnchorFrameDataset):
        self.features = np.stack([_pose_frame_joints(train, i).reshape(-1) for i in range(len(train))])
        self.poses = []
        for i in range(len(train)):
            s_i, t = train.samples[i]
            seq = train.cache.sequences[s_i]
            frame = train.pose_frame(s_i, t)
            self.poses.append((frame.to_canonical_rotations(seq.object_rot[t]),
                               frame.to_canonical_points(seq.object_pos[t])))

    def predict(self, joints_pose_frame: np.ndarray):
        best = int(np.argmin(((self.features - joints_pose_frame.reshape(1, -1)) ** 2).sum(1)))
        return self.poses[best]


def _chamfer_cm(a: np.ndarray, b: np.ndarray) -> float:
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    return float((d.min(1).mean() + d.min(0).mean()) / 2 * 100.0)


def evaluate_keyframes(model, test: AnchorFrameDataset, *, baseline: NearestNeighbourBaseline,
                       device: str = "cpu", batch_size: int = 32) -> dict[str, dict[str, float]]:
    """Per-method mean metrics over the samples of ``test`` (use a keyframe-only dataset)."""
    per_method: dict[str, dict[str, list[float]]] = {m: {} for m in METHODS}
    predictions: dict[str, list] = {m: [] for m in METHODS}
    model.eval()
    for start in range(0, len(test), batch_size):
        items = [test[i] for i in range(start, min(start + batch_size, len(test)))]
        batch = {k: torch.stack([it[k] for it in items]).to(device) for k in items[0]}
        with torch.no_grad():
            out = model(batch["human_points"], batch["object_keypoints"], batch["text_emb"], batch["hand_joints"])
        for j in range(len(items)):
            predictions["anchornet"].append((out["rotation"][j].double().cpu().numpy(),
                                             out["translation"][j].double().cpu().numpy()))
    for i in range(len(test)):
        joints = _pose_frame_joints(test, i)
        hands = joints[[skeleton.LEFT_HAND, skeleton.RIGHT_HAND]].mean(0)
        predictions["mean_hand"].append((np.eye(3), hands))
        predictions["nearest_neighbour"].append(baseline.predict(joints))

    for i in range(len(test)):
        s_i, t = test.samples[i]
        seq = test.cache.sequences[s_i]
        frame = test.pose_frame(s_i, t)
        gt_rot = frame.to_canonical_rotations(seq.object_rot[t])
        gt_pos = frame.to_canonical_points(seq.object_pos[t])
        points = seq.object_mesh.sample_surface(_CHAMFER_POINTS, seed=0)
        gt_points = points @ gt_rot.T + gt_pos
        joints = frame.to_canonical_points(seq.joints[t])
        item = test[i]
        hand_points = item["human_points"].double().numpy()[test.cache.surface(seq).all_hand_indices()]
        in_contact = bool(seq.contacts[t, :2].max() > 0.5)
        for method in METHODS:
            rot, pos = predictions[method][i]
            m = per_method[method]
            m.setdefault("center_error_cm", []).append(float(np.linalg.norm(pos - gt_pos) * 100))
            m.setdefault("orientation_error_deg", []).append(float(np.degrees(rotations.rotation_angle(rot, gt_rot))))
            m.setdefault("o_obj", []).append(object_rotation_error(rot[None], gt_rot[None]))
            m.setdefault("chamfer_cm", []).append(_chamfer_cm(points @ rot.T + pos, gt_points))
            if in_contact:
                sd = hand_joint_signed_distance_m(joints[None], seq.object_mesh, pos[None], rot[None])[0]
                m.setdefault("contact_hand_distance_cm", []).append(float(np.abs(sd).min() * 100))
                m.setdefault("contact_p_hand_cm", []).append(
                    p_hand_cm(hand_points[None], seq.object_mesh, pos[None], rot[None]))
    summary = {}
    for method, values in per_method.items():
        summary[method] = {k: float(np.mean(v)) for k, v in values.items()}
        summary[method]["num_keyframes"] = len(test)
        summary[method]["num_contact_keyframes"] = len(values.get("contact_p_hand_cm", []))
    return summary


def keyframe_dataset(store, text_embeddings, *, num_keyframes: int = 5) -> AnchorFrameDataset:
    """AnchorFrameDataset restricted to the K keyframes of each sequence."""
    dataset = AnchorFrameDataset(store, text_embeddings=text_embeddings, frame_stride=1)
    keep = set(rep.keyframe_indices(rep.WINDOW_FRAMES, num_keyframes).tolist())
    dataset.samples = [(s, t) for s, t in dataset.samples if t in keep]
    return dataset
