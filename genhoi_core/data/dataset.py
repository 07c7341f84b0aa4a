"""Torch datasets over a built HOI dataset, for both stages.

* :class:`ContactDMDataset` yields 120-frame windows for stage 2: normalised
  features, keyframe indices, object BPS, text embedding, and the keyframe
  point sets of the Contact-Aware Encoder (500 FPS object points + 1000 human
  points, one-hot labelled).
* :class:`AnchorFrameDataset` is the single-frame (3D HOI) view for stage 1:
  frames sampled at 10 fps, plus the dataset's static 3D HOI poses (built with
  ``genhoi data build --static-poses N``), each with the human surface points in
  the frame's canonical pose frame, the object template keypoints and the object pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from genhoi_core import representation as rep
from genhoi_core import rotations, skeleton
from genhoi_core.body import BodySurface
from genhoi_core.data.store import HOIStore
from genhoi_core.geometry.bps import bps_encode, make_basis
from genhoi_core.geometry.pointops import farthest_point_sample, index_points
from genhoi_core.metrics.symmetry import MAX_GROUP_SIZE as MAX_SYMMETRIES, symmetry_group

CA_OBJECT_POINTS = 500  # M_o: farthest object points per keyframe (paper Sec. 3.3)
CA_HUMAN_POINTS = 1000  # M_h: human points nearest the object per keyframe
ANCHOR_KEYPOINTS = 1500  # canonical object keypoints moved by AnchorNet's offsets
ANCHOR_FRAME_STRIDE = 3  # 30 fps / 3 = the 10 fps single-frame view
POINT_SAMPLINGS = ("knn", "uniform")
_KNN_PROBE_POINTS = 128  # object points the KNN selection measures distance to


@dataclass
class ObjectGeometry:
    """Per-object tensors in the object's canonical frame (metres)."""

    ca_points: torch.Tensor  # (500, 3) FPS points
    keypoints: torch.Tensor  # (1500, 3) FPS template keypoints
    bps: torch.Tensor  # (1024, 3) basis-point vectors


class ObjectGeometryCache:
    """Object keypoints, contact-encoder points and BPS, computed once per mesh.

    :meth:`prefetch` batches the farthest-point sampling of many meshes into one
    call: FPS is a loop over samples, so batching meshes amortises it.
    """

    _SURFACE_SAMPLES = 3000  # dense surface points FPS picks the keypoints from
    _BPS_SAMPLES = 4096  # surface points the BPS distances are measured to
    _PREFETCH_CHUNK = 256  # meshes per batched FPS call

    def __init__(self, *, seed: int = 0):
        self._seed = seed
        self._basis = torch.as_tensor(make_basis(1024, seed=0), dtype=torch.float32)
        self._cache: dict[str, ObjectGeometry] = {}

    def get(self, mesh) -> ObjectGeometry:
        if mesh.sha256 not in self._cache:
            self.prefetch([mesh])
        return self._cache[mesh.sha256]

    def prefetch(self, meshes) -> None:
        todo = list({m.sha256: m for m in meshes if m.sha256 not in self._cache}.values())
        for start in range(0, len(todo), self._PREFETCH_CHUNK):
            chunk = todo[start:start + self._PREFETCH_CHUNK]
            dense = torch.stack([torch.as_tensor(m.sample_surface(self._SURFACE_SAMPLES, seed=self._seed),
                                                 dtype=torch.float32) for m in chunk])
            idx = farthest_point_sample(dense, ANCHOR_KEYPOINTS)
            keypoints = index_points(dense, idx)
            bps_points = torch.stack([torch.as_tensor(m.sample_surface(self._BPS_SAMPLES, seed=self._seed + 1),
                                                      dtype=torch.float32) for m in chunk])
            bps = torch.as_tensor(bps_encode(bps_points, self._basis), dtype=torch.float32)
            for i, mesh in enumerate(chunk):
                # An FPS prefix is itself an FPS sample, so the 500 contact points
                # are the first 500 keypoints.
                self._cache[mesh.sha256] = ObjectGeometry(ca_points=keypoints[i, :CA_OBJECT_POINTS].clone(),
                                                          keypoints=keypoints[i].clone(), bps=bps[i].clone())


def contact_point_set(human_points: torch.Tensor, object_points: torch.Tensor, *,
                      num_human: int = CA_HUMAN_POINTS, sampling: str = "knn",
                      generator: torch.Generator | None = None) -> torch.Tensor:
    """Build the Contact-Aware Encoder input for a batch of keyframes.

    Args:
        human_points: (B, N_h, 3) posed human surface points.
        object_points: (B, M_o, 3) posed FPS object points.
        sampling: "knn" keeps the ``num_human`` human points nearest the object
            (the paper's choice); "uniform" keeps a random subset (its ablation).

    Returns:
        (B, M_o + num_human, 4): xyz plus a channel that is 1 for human points
        and 0 for object points (the paper's one-hot human/object flag).
    """
    if sampling not in POINT_SAMPLINGS:
        raise ValueError(f"sampling must be one of {POINT_SAMPLINGS}, got {sampling!r}")
    batch = human_points.shape[0]
    if sampling == "knn":
        # Distance to the object measured against an FPS prefix of its points: the
        # prefix covers the surface evenly, and the chosen set barely changes.
        probe = object_points[:, :_KNN_PROBE_POINTS]
        nearest = torch.cdist(human_points, probe).amin(dim=-1)
        idx = nearest.topk(num_human, dim=1, largest=False).indices
    else:
        idx = torch.stack([torch.randperm(human_points.shape[1], generator=generator)[:num_human]
                           for _ in range(batch)]).to(human_points.device)
    chosen = torch.gather(human_points, 1, idx[..., None].expand(-1, -1, 3))
    flag_h = torch.ones(*chosen.shape[:2], 1, dtype=chosen.dtype, device=chosen.device)
    flag_o = torch.zeros(*object_points.shape[:2], 1, dtype=chosen.dtype, device=chosen.device)
    return torch.cat([torch.cat([object_points, flag_o], -1), torch.cat([chosen, flag_h], -1)], dim=1)


class _SequenceCache:
    """Shared per-sequence derived data: canonical frame, features, body surface."""

    def __init__(self, store: HOIStore, indices):
        self.store = store
        self.indices = list(indices)
        self.sequences = [store.sequence(i) for i in self.indices]
        self.frames = [rep.CanonicalFrame.of_sequence(s) for s in self.sequences]
        self._surfaces: dict[bytes, BodySurface] = {}

    def add_static_poses(self) -> None:
        """Append the store's static poses (one-frame sequences) after its sequences."""
        poses = self.store.static_poses()
        self.sequences.extend(poses)
        self.frames.extend(rep.CanonicalFrame.of_sequence(s) for s in poses)

    def posed_surface(self, seq, frames) -> np.ndarray:
        """(len(frames), N, 3) human surface points of ``seq`` at ``frames``, world frame."""
        return self.surface(seq).pose_frames(seq, frames)[0]

    def surface(self, seq, *, keep: bool = True) -> BodySurface:
        """The body's surface points (deterministic per body shape); ``keep=False`` does not cache it."""
        key = seq.rest_offsets.tobytes()
        if key in self._surfaces:
            return self._surfaces[key]
        surface = BodySurface(offsets=seq.rest_offsets.astype(np.float64))
        if keep:
            self._surfaces[key] = surface
        return surface


class ContactDMDataset(Dataset):
    """Stage-2 windows. Call :meth:`fit_normalizer` (or pass one) before use."""

    def __init__(self, store: HOIStore, *, text_embeddings: dict[str, torch.Tensor], num_keyframes: int = 5,
                 point_sampling: str = "knn", normalizer: rep.FeatureNormalizer | None = None,
                 indices=None, with_contact_points: bool = True, seed: int = 0):
        if point_sampling not in POINT_SAMPLINGS:
            raise ValueError(f"point_sampling must be one of {POINT_SAMPLINGS}, got {point_sampling!r}")
        self.cache = _SequenceCache(store, range(len(store)) if indices is None else indices)
        self.text_embeddings = text_embeddings
        self.keyframes = torch.as_tensor(rep.keyframe_indices(rep.WINDOW_FRAMES, num_keyframes))
        self.features = torch.stack([torch.as_tensor(rep.sequence_to_features(s, f))
                                     for s, f in zip(self.cache.sequences, self.cache.frames)])
        self.normalizer = normalizer or rep.FeatureNormalizer.fit(self.features)
        self.geometry = ObjectGeometryCache(seed=seed)
        self.geometry.prefetch([s.object_mesh for s in self.cache.sequences])
        self.point_sampling = point_sampling
        self.with_contact_points = with_contact_points
        self._rng = torch.Generator().manual_seed(seed)
        self._contact_points = self._precompute_contact_points() if with_contact_points else None

    def _precompute_contact_points(self) -> torch.Tensor:
        out = []
        for seq, frame in zip(self.cache.sequences, self.cache.frames):
            out.append(self.keyframe_contact_points(seq, frame, self.keyframes.numpy()).half())
        return torch.stack(out)

    def keyframe_contact_points(self, seq, frame: rep.CanonicalFrame, keyframes) -> torch.Tensor:
        """(K, 1500, 4) contact-encoder input at ``keyframes``, canonical frame."""
        human = self.cache.posed_surface(seq, keyframes)
        human = torch.as_tensor(frame.to_canonical_points(human), dtype=torch.float32)
        geom = self.geometry.get(seq.object_mesh)
        obj_world = seq.object_points_world(geom.ca_points.numpy())[keyframes]
        obj = torch.as_tensor(frame.to_canonical_points(obj_world), dtype=torch.float32)
        return contact_point_set(human, obj, sampling=self.point_sampling, generator=self._rng)

    def __len__(self) -> int:
        return len(self.cache.sequences)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        seq = self.cache.sequences[i]
        texts = seq.metadata["texts"]
        text = texts[int(torch.randint(len(texts), (1,), generator=self._rng))]
        item = {
            "x0": self.normalizer.normalize(self.features[i]),
            "keyframes": self.keyframes,
            "bps": self.geometry.get(seq.object_mesh).bps.reshape(-1),
            "text_emb": self.text_embeddings[text],
        }
        if self._contact_points is not None:
            item["contact_points"] = self._contact_points[i].float()
        return item


class AnchorFrameDataset(Dataset):
    """Stage-1 single frames at 10 fps and static poses, each expressed in its own pose frame.

    The pose frame puts that frame's pelvis above the origin facing +x, so the
    network learns where the object is relative to the body, not the room.

    ``static_poses``: also yield the store's static 3D HOI poses (the paper's
    static-dataset half of stage 1). They sit in ``cache.sequences`` after the
    sequences as one-frame sequences, so ``samples`` holds ``(position, 0)`` for
    them and every item has the same keys, shapes and pose-frame convention.
    Default (None): only when ``indices`` is None, i.e. when the whole store is
    asked for; a caller picking sequences by index gets just those.
    """

    def __init__(self, store: HOIStore, *, text_embeddings: dict[str, torch.Tensor], indices=None,
                 frame_stride: int = ANCHOR_FRAME_STRIDE, contact_only: bool = False, seed: int = 0,
                 static_poses: bool | None = None):
        self.cache = _SequenceCache(store, range(len(store)) if indices is None else indices)
        self.num_sequences = len(self.cache.sequences)
        with_static = indices is None if static_poses is None else static_poses
        if with_static:
            self.cache.add_static_poses()
        self.text_embeddings = text_embeddings
        self.geometry = ObjectGeometryCache(seed=seed)
        self.geometry.prefetch([s.object_mesh for s in self.cache.sequences])
        self._rng = torch.Generator().manual_seed(seed)
        self._symmetry_cache: dict[str, torch.Tensor] = {}
        self.samples = []  # (sequence position, frame)
        self._global_rot = self._global_rotations()
        for s_i, seq in enumerate(self.cache.sequences):
            for t in range(0, seq.num_frames, frame_stride):
                if contact_only and seq.contacts[t, :2].max() < 0.5:
                    continue
                self.samples.append((s_i, t))

    def _global_rotations(self) -> list[np.ndarray]:
        """(T, 22, 3, 3) global joint rotations of every cached sequence (FK of its 6D rotations)."""
        seqs = self.cache.sequences
        out = []
        for seq in seqs[:self.num_sequences]:
            local = rotations.rot6d_to_matrix(seq.local_rot6d.astype(np.float64))
            out.append(skeleton.forward_kinematics(seq.root_pos.astype(np.float64), local,
                                                   seq.rest_offsets.astype(np.float64))[1])
        static = seqs[self.num_sequences:]
        if static:  # one batched FK for all static poses (thousands of one-frame calls cost seconds)
            local = rotations.rot6d_to_matrix(np.concatenate([s.local_rot6d for s in static]).astype(np.float64))
            root = np.concatenate([s.root_pos for s in static]).astype(np.float64)
            offsets = np.stack([s.rest_offsets for s in static]).astype(np.float64)
            out.extend(skeleton.forward_kinematics(root, local, offsets)[1][:, None])
        return out

    def __len__(self) -> int:
        return len(self.samples)

    @property
    def num_static_samples(self) -> int:
        return sum(1 for s_i, _ in self.samples if s_i >= self.num_sequences)

    def pose_frame(self, s_i: int, t: int) -> rep.CanonicalFrame:
        seq = self.cache.sequences[s_i]
        return rep.CanonicalFrame.from_pelvis(seq.root_pos[t].astype(np.float64), self._global_rot[s_i][t, 0])

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        s_i, t = self.samples[i]
        seq = self.cache.sequences[s_i]
        frame = self.pose_frame(s_i, t)
        # A static pose is one frame of its own body shape: caching its surface (~260 kB) would
        # save ~4 ms once per epoch, so only the sequences' surfaces are kept.
        surface = self.cache.surface(seq, keep=s_i < self.num_sequences)
        human = surface.pose(seq.joints[t].astype(np.float64), self._global_rot[s_i][t])
        geom = self.geometry.get(seq.object_mesh)
        texts = seq.metadata["texts"]
        text = texts[int(torch.randint(len(texts), (1,), generator=self._rng))]
        rot = frame.to_canonical_rotations(seq.object_rot[t])
        pos = frame.to_canonical_points(seq.object_pos[t])
        return {
            "human_points": torch.as_tensor(frame.to_canonical_points(human), dtype=torch.float32),
            "object_keypoints": geom.keypoints,
            "object_rot": torch.as_tensor(rot, dtype=torch.float32),
            "object_pos": torch.as_tensor(pos, dtype=torch.float32),
            "text_emb": self.text_embeddings[text],
            "hand_contact": torch.as_tensor(seq.contacts[t, :2]),
            "hand_joints": torch.as_tensor(frame.to_canonical_points(
                seq.joints[t, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]]), dtype=torch.float32),
            "object_symmetries": self._symmetries(seq.object_mesh),
        }

    def _symmetries(self, mesh) -> torch.Tensor:
        """(MAX_SYMMETRIES, 3, 3): the mesh's symmetry group, padded with identities (for the keypoint loss)."""
        key = mesh.sha256
        if key not in self._symmetry_cache:
            group = torch.as_tensor(symmetry_group(mesh), dtype=torch.float32)
            padded = torch.eye(3).repeat(MAX_SYMMETRIES, 1, 1)
            padded[:len(group)] = group
            self._symmetry_cache[key] = padded
        return self._symmetry_cache[key]


def text_embedding_table(texts, encoder) -> dict[str, torch.Tensor]:
    """Encode every distinct text once (MiniLM on CPU: ~1 ms per text in batches)."""
    unique = sorted(set(texts))
    embeddings = encoder.encode(unique)
    return dict(zip(unique, embeddings))
