"""The GenHOI pipeline: text + object mesh (+ optional human motion) -> HOISequence.

    motion  = given | retrieved from the motion library | sampled from the prior
    stage 1 = Object-AnchorNet: the object pose at K keyframes of that motion
    stage 2 = ContactDM: the dense 120-frame window from the keyframes, with
              reconstruction guidance in the last denoising steps

Longer sequences are made of 120-frame windows that overlap by
``WINDOW_OVERLAP`` frames; the overlap of each new window is fixed to the
previous window's result (x0 replacement), so the seams are continuous.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from genhoi_core import representation as rep
from genhoi_core import rotations, skeleton
from genhoi_core.body import BodySurface
from genhoi_core.data.dataset import ObjectGeometryCache, contact_point_set
from genhoi_core.diffusion import DDIMScheduler, DDPMScheduler, NoiseSchedule, SamplingCancelled, sample
from genhoi_core.errors import GenHOIError, SequenceError
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.models.guidance import GuidanceConfig, make_guidance_fn
from genhoi_core.sequence import HOISequence
from genhoi_core.text import make_text_encoder, validate_text

DEFAULT_WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
SAMPLERS = ("ddim", "ddpm")
MAX_FRAMES = 1800  # frames (60 s at 30 fps): longer requests are refused, not queued for minutes
MAX_SAMPLER_STEPS = 1000  # the diffusion has T = 1000 steps
WINDOW_OVERLAP = 30  # frames shared by consecutive windows
MOTION_SOURCES = ("given", "retrieval", "prior")

ProgressFn = Callable[[str, int, int], "bool | None"]  # (stage, step, total) -> False cancels


class OptionsError(GenHOIError):
    """Sampler options or frame counts outside their valid range."""


class GenerationCancelled(GenHOIError):
    """The caller's progress callback asked to stop."""


@dataclass
class SamplerOptions:
    name: str = "ddim"  # "ddim" (default, 50 steps) or "ddpm" (1000 steps, as CHOIS samples)
    steps: int = 50  # DDIM steps; DDPM always runs all 1000
    eta: float = 0.0  # DDIM stochasticity
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    # Replace the human and object rows of x0_hat at the keyframes with the stage-1
    # keyframe poses at every step (inpainting, as MDM/CHOIS do for known frames): the
    # masked pose channels alone only condition the denoiser, they do not bind it.
    keyframe_imputation: bool = True

    def __post_init__(self):
        if self.name not in SAMPLERS:
            raise OptionsError(f"sampler must be one of {SAMPLERS}, got {self.name!r}")
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or not 1 <= self.steps <= MAX_SAMPLER_STEPS:
            raise OptionsError(f"sampler steps must be an integer in [1, {MAX_SAMPLER_STEPS}], got {self.steps!r}")
        if not 0.0 <= float(self.eta) <= 1.0:
            raise OptionsError(f"eta must be in [0, 1], got {self.eta}")

    def scheduler(self, schedule: NoiseSchedule):
        if self.name == "ddpm":
            return DDPMScheduler(schedule=schedule)
        return DDIMScheduler(schedule=schedule, num_inference_steps=self.steps, eta=self.eta)


@dataclass
class GenerationResult:
    sequence: HOISequence
    keyframes: list[int]  # frame indices (whole sequence) where AnchorNet placed the object
    keyframe_object_poses: np.ndarray  # (K_total, 4, 4) world poses from stage 1
    motion_source: str
    seed: int
    timings_s: dict[str, float]


def _frames_of(motion: HOISequence, start: int, count: int) -> HOISequence:
    """``count`` frames from ``start``, padding past the end by holding the last frame."""
    idx = np.minimum(np.arange(start, start + count), motion.num_frames - 1)
    return HOISequence(joints=motion.joints[idx], local_rot6d=motion.local_rot6d[idx], root_pos=motion.root_pos[idx],
                       object_pos=motion.object_pos[idx], object_rot=motion.object_rot[idx],
                       contacts=motion.contacts[idx], fps=motion.fps, rest_offsets=motion.rest_offsets)


class GenHOIPipeline:
    def __init__(self, *, anchornet, contactdm, contactdm_normalizer, prior=None, prior_normalizer=None,
                 text_encoder=None, motion_library=None, device: str = "cpu"):
        self.device = torch.device(device)
        self.anchornet = anchornet.to(self.device).eval()
        self.contactdm = contactdm.to(self.device).eval()
        self.contactdm_normalizer = contactdm_normalizer
        self.prior = prior.to(self.device).eval() if prior is not None else None
        self.prior_normalizer = prior_normalizer
        self.text_encoder = text_encoder or make_text_encoder(contactdm.config.text_encoder)
        self.motion_library = motion_library
        self.schedule = NoiseSchedule.cosine(contactdm.config.num_timesteps).to(self.device)
        self.geometry = ObjectGeometryCache(seed=0)

    @classmethod
    def from_pretrained(cls, weights_dir: str | os.PathLike | None = None, *, device: str = "cpu",
                        contactdm_name: str = "contactdm_small") -> "GenHOIPipeline":
        from genhoi_core.motion_library import MotionLibrary
        from genhoi_core.models.loading import load_model

        root = Path(weights_dir) if weights_dir else DEFAULT_WEIGHTS_DIR
        anchornet, _, _ = load_model(root / "anchornet_small", kind="anchornet")
        contactdm, _, dm_extras = load_model(root / contactdm_name, kind="contactdm")
        prior, prior_norm = None, None
        if (root / "prior_small").exists():
            prior, _, prior_extras = load_model(root / "prior_small", kind="prior")
            prior_norm = prior_extras["normalizer"]
        library = MotionLibrary.load(root / "motion_library.npz") if (root / "motion_library.npz").exists() else None
        return cls(anchornet=anchornet, contactdm=contactdm, contactdm_normalizer=dm_extras["normalizer"],
                   prior=prior, prior_normalizer=prior_norm, motion_library=library, device=device)

    def with_contactdm(self, checkpoint_dir: str | os.PathLike) -> "GenHOIPipeline":
        """This pipeline with another ContactDM checkpoint (the ablations); the rest is shared."""
        from genhoi_core.models.loading import load_model

        contactdm, _, extras = load_model(checkpoint_dir, kind="contactdm")
        return GenHOIPipeline(anchornet=self.anchornet, contactdm=contactdm, contactdm_normalizer=extras["normalizer"],
                              prior=self.prior, prior_normalizer=self.prior_normalizer,
                              text_encoder=self.text_encoder, motion_library=self.motion_library,
                              device=str(self.device))

    # -- public API ----------------------------------------------------------

    def generate(self, text: str, mesh, *, motion: HOISequence | None = None, motion_source: str | None = None,
                 num_frames: int = rep.WINDOW_FRAMES, seed: int = 0, sampler: SamplerOptions | None = None,
                 callback: ProgressFn | None = None, keyframe_object_poses: np.ndarray | None = None,
                 ) -> GenerationResult:
        """Generate one interaction.

        Args:
            text: the command, e.g. "lift the box and put it down".
            mesh: an ObjectMesh or a path to a mesh file (metres).
            motion: a human motion to follow (its object channels are ignored).
                Without it the motion comes from ``motion_source``: "prior"
                (default) or "retrieval" from the motion library by text.
            num_frames: output length at 30 fps, 1..MAX_FRAMES.
            seed: seeds every random draw, so equal inputs give equal outputs.
            sampler: DDIM/DDPM and guidance options.
            callback: ``(stage, step, total)``; returning False cancels.
            keyframe_object_poses: (K_total, 4, 4) world object poses to use in
                place of AnchorNet's (the paper's GenHOI-GT evaluation).
        """
        timings: dict[str, float] = {}
        start = time.perf_counter()
        sampler = sampler or SamplerOptions()
        text = validate_text(text)
        if isinstance(num_frames, bool) or not isinstance(num_frames, (int, np.integer)) \
                or not 1 <= num_frames <= MAX_FRAMES:
            raise OptionsError(f"num_frames must be an integer in [1, {MAX_FRAMES}], got {num_frames!r}")
        num_frames = int(num_frames)
        mesh = mesh if isinstance(mesh, ObjectMesh) else ObjectMesh.load(mesh)
        mesh, _ = mesh.canonicalised()
        geometry = self.geometry.get(mesh)
        text_emb = self.text_encoder.encode([text]).to(self.device)
        generator = torch.Generator(device="cpu").manual_seed(int(seed))
        self._report(callback, "validating", 1, 1)
        timings["validate"] = time.perf_counter() - start

        t0 = time.perf_counter()
        if motion is not None:
            if not isinstance(motion, HOISequence):
                raise SequenceError(f"motion must be an HOISequence, got {type(motion).__name__}")
            source = "given"
        else:
            source = motion_source or ("prior" if self.prior is not None else "retrieval")
            if source not in MOTION_SOURCES[1:]:
                raise OptionsError(f"motion_source must be one of {MOTION_SOURCES[1:]}, got {source!r}")
            motion = self._motion_from_source(source, text, text_emb, geometry, num_frames, generator,
                                              sampler, callback)
        timings["motion"] = time.perf_counter() - t0

        surface = BodySurface(offsets=motion.rest_offsets.astype(np.float64))
        windows = self._window_starts(num_frames)
        pieces, all_keyframes, all_poses = [], [], []
        previous: HOISequence | None = None
        timings["keyframes"] = timings["diffusion"] = 0.0
        keyframe_local = rep.keyframe_indices(rep.WINDOW_FRAMES, self.contactdm.config.num_keyframes)
        for w, window_start in enumerate(windows):
            window = _frames_of(motion, window_start, rep.WINDOW_FRAMES)
            t0 = time.perf_counter()
            self._report(callback, "keyframes", w, len(windows))
            if keyframe_object_poses is not None:
                k = len(keyframe_local)
                poses = np.asarray(keyframe_object_poses, np.float64)[w * k:(w + 1) * k]
            else:
                poses = self.keyframe_object_poses(window, keyframe_local, geometry, text_emb, surface)
            timings["keyframes"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            known = None
            if previous is not None:
                known = previous.sliced(previous.num_frames - WINDOW_OVERLAP, previous.num_frames)
            result = self._contactdm_window(window, keyframe_local, poses, geometry, text_emb, surface,
                                            generator, sampler, callback, known, text=text, mesh=mesh)
            timings["diffusion"] += time.perf_counter() - t0
            keep_from = 0 if previous is None else WINDOW_OVERLAP
            pieces.append(result.sliced(keep_from, result.num_frames))
            all_keyframes.extend(int(window_start + k) for k in keyframe_local)
            all_poses.append(poses)
            previous = result
        self._report(callback, "packing", 1, 1)
        sequence = _concatenate(pieces, num_frames)
        sequence.metadata.update({
            "seed": int(seed), "sampler": sampler.name, "sampler_steps": sampler.steps if sampler.name == "ddim" else 1000,
            "guidance": sampler.guidance.enabled, "keyframes": all_keyframes, "motion_source": source,
            "windows": [int(s) for s in windows],
        })
        timings["total"] = time.perf_counter() - start
        sequence.metadata["timings_s"] = {k: round(v, 4) for k, v in timings.items()}
        return GenerationResult(sequence=sequence, keyframes=all_keyframes,
                                keyframe_object_poses=np.concatenate(all_poses), motion_source=source,
                                seed=int(seed), timings_s=timings)

    # -- stage 1 -------------------------------------------------------------

    @torch.no_grad()
    def keyframe_object_poses(self, window: HOISequence, keyframes, geometry, text_emb, surface) -> np.ndarray:
        """(K, 4, 4) world object poses at ``keyframes`` of ``window`` from AnchorNet."""
        human_world, global_rot = surface.pose_frames(window, keyframes)
        frames = [rep.CanonicalFrame.from_pelvis(window.root_pos[k].astype(np.float64), global_rot[i, 0])
                  for i, k in enumerate(keyframes)]
        human = np.stack([f.to_canonical_points(h) for f, h in zip(frames, human_world)])
        hands = np.stack([f.to_canonical_points(window.joints[k_i, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]])
                          for f, k_i in zip(frames, keyframes)])
        k = len(keyframes)
        out = self.anchornet(torch.as_tensor(human, dtype=torch.float32, device=self.device),
                             geometry.keypoints[None].expand(k, -1, -1).to(self.device),
                             text_emb.expand(k, -1), torch.as_tensor(hands, dtype=torch.float32, device=self.device))
        poses = np.tile(np.eye(4), (k, 1, 1))
        for i, frame in enumerate(frames):
            poses[i, :3, :3] = frame.to_world_rotations(out["rotation"][i].double().cpu().numpy())
            poses[i, :3, 3] = frame.to_world_points(out["translation"][i].double().cpu().numpy())
        return poses

    # -- stage 2 -------------------------------------------------------------

    def _contactdm_window(self, window, keyframes, poses, geometry, text_emb, surface, generator, sampler,
                          callback, known, *, text, mesh) -> HOISequence:
        model, normalizer = self.contactdm, self.contactdm_normalizer
        frame = rep.CanonicalFrame.of_sequence(window)
        features = torch.as_tensor(rep.sequence_to_features(window, frame))
        obj_rot_c = np.stack([frame.to_canonical_rotations(p[:3, :3]) for p in poses])
        obj_pos_c = frame.to_canonical_points(poses[:, :3, 3])
        features[keyframes, rep.OBJECT_POS] = torch.as_tensor(obj_pos_c, dtype=torch.float32)
        features[keyframes, rep.OBJECT_ROT6D] = torch.as_tensor(rotations.matrix_to_rot6d(obj_rot_c),
                                                                dtype=torch.float32)
        kf = torch.as_tensor(keyframes, device=self.device)[None]
        normalized = normalizer.normalize(features)  # its keyframe rows hold the stage-1 poses
        cond_args = {"text_emb": text_emb, "bps": geometry.bps.reshape(1, -1).to(self.device)}
        if model.config.contact_aware:
            human = frame.to_canonical_points(surface.pose_frames(window, keyframes)[0])
            ca = geometry.ca_points.double().numpy()
            obj = np.einsum("kij,mj->kmi", obj_rot_c, ca) + obj_pos_c[:, None]
            points = contact_point_set(torch.as_tensor(human, dtype=torch.float32),
                                       torch.as_tensor(obj, dtype=torch.float32),
                                       sampling=model.config.point_sampling, generator=generator)
            cond_args.update(keyframes=kf, contact_points=points[None].to(self.device))
        if model.config.keyframe_poses:
            cond_args.update(keyframes=kf, keyframe_x0=normalized[None].to(self.device))
        known_x0 = None
        if known is not None:
            known_x0 = normalizer.normalize(torch.as_tensor(rep.sequence_to_features(known, frame)))
        keyframe_x0 = None
        if sampler.keyframe_imputation:
            keyframe_x0 = (torch.as_tensor(keyframes), normalized[keyframes])
        x = self._sample(model, normalizer, cond_args, generator, sampler, callback, known_x0,
                         geometry.ca_points, stage="diffusion", keyframe_x0=keyframe_x0)
        return rep.features_to_sequence(normalizer.denormalize(x[0]), frame, fps=window.fps, text=text,
                                        object_mesh=mesh, object_mesh_uri=mesh.source_uri,
                                        object_mesh_sha256=mesh.sha256, rest_offsets=window.rest_offsets)

    def _sample(self, model, normalizer, cond_args, generator, sampler, callback, known_x0, object_points, *, stage,
                keyframe_x0=None):
        with torch.no_grad():
            cond = model.encode_conditions(**cond_args)

        def denoise(x_t, t):
            x0 = model(x_t, t, cond)
            if keyframe_x0 is not None:
                rows, values = keyframe_x0
                x0[:, rows, : rep.OBJECT.stop] = values[:, : rep.OBJECT.stop].to(x0)
            if known_x0 is not None:  # x0 replacement keeps the overlap equal to the previous window
                x0[:, :WINDOW_OVERLAP] = known_x0.to(x0)
            return x0

        guidance = None
        if sampler.guidance.enabled and model.config.contact_aware:
            guidance = make_guidance_fn(normalizer, object_points.to(self.device), sampler.guidance)

        def progress(i, total, t):
            self._report(callback, stage if not guidance or i < total - sampler.guidance.last_steps else "guidance",
                         i, total)

        noise = torch.randn((1, model.config.window, rep.FEATURE_DIM), generator=generator).to(self.device)
        try:
            return sample(denoise, sampler.scheduler(self.schedule), None, x_T=noise, callback=progress,
                          guidance_fn=guidance, guidance_last_steps=sampler.guidance.last_steps)
        except SamplingCancelled as err:
            raise GenerationCancelled(str(err)) from None

    # -- motion sources ------------------------------------------------------

    def sample_prior(self, text: str, mesh, *, num_frames: int = rep.WINDOW_FRAMES, seed: int = 0,
                     sampler: SamplerOptions | None = None,
                     start: rep.CanonicalFrame | None = None) -> HOISequence:
        """Human, object and contacts from the text + object model alone (the paper's "w/o CA").

        ``start`` places the first frame's pelvis (default: at the origin facing +x).
        """
        mesh = mesh if isinstance(mesh, ObjectMesh) else ObjectMesh.load(mesh)
        mesh, _ = mesh.canonicalised()
        text = validate_text(text)
        generator = torch.Generator(device="cpu").manual_seed(int(seed))
        seq = self._motion_from_source("prior", text, self.text_encoder.encode([text]).to(self.device),
                                       self.geometry.get(mesh), num_frames, generator, sampler or SamplerOptions(),
                                       None, start=start)
        seq.text, seq.object_mesh, seq.object_mesh_sha256 = text, mesh, mesh.sha256
        return seq

    def _motion_from_source(self, source, text, text_emb, geometry, num_frames, generator, sampler, callback,
                            start: rep.CanonicalFrame | None = None):
        if source == "retrieval":
            if self.motion_library is None:
                raise OptionsError("no motion library is installed; pass a motion or use the prior")
            return self.motion_library.retrieve(text_emb[0].cpu(), num_frames=num_frames)
        if self.prior is None:
            raise OptionsError("no motion prior is installed; pass a motion or use retrieval")
        pieces, previous = [], None
        prior_sampler = SamplerOptions(name=sampler.name, steps=sampler.steps, eta=sampler.eta,
                                       guidance=GuidanceConfig(enabled=False))
        first = start or rep.CanonicalFrame(yaw_rot=np.eye(3), offset=np.zeros(3))
        for _ in self._window_starts(num_frames):
            frame = first if previous is None else rep.CanonicalFrame.of_sequence(
                previous, previous.num_frames - WINDOW_OVERLAP)
            known_x0 = None
            if previous is not None:
                tail = previous.sliced(previous.num_frames - WINDOW_OVERLAP, previous.num_frames)
                known_x0 = self.prior_normalizer.normalize(torch.as_tensor(rep.sequence_to_features(tail, frame)))
            cond_args = {"text_emb": text_emb, "bps": geometry.bps.reshape(1, -1).to(self.device)}
            x = self._sample(self.prior, self.prior_normalizer, cond_args, generator, prior_sampler, callback,
                             known_x0, geometry.ca_points, stage="motion_prior")
            result = rep.features_to_sequence(self.prior_normalizer.denormalize(x[0]), frame,
                                              joints_from_fk=True)
            pieces.append(result.sliced(0 if previous is None else WINDOW_OVERLAP, result.num_frames))
            previous = result
        return _concatenate(pieces, num_frames)

    @staticmethod
    def _window_starts(num_frames: int) -> list[int]:
        starts, stride = [0], rep.WINDOW_FRAMES - WINDOW_OVERLAP
        while starts[-1] + rep.WINDOW_FRAMES < num_frames:
            starts.append(starts[-1] + stride)
        return starts

    @staticmethod
    def _report(callback, stage, step, total):
        if callback is not None and callback(stage, step, total) is False:
            raise GenerationCancelled(f"cancelled during {stage} ({step}/{total})")


def _concatenate(pieces: list[HOISequence], num_frames: int) -> HOISequence:
    first = pieces[0]
    arrays = {name: np.concatenate([getattr(p, name) for p in pieces])[:num_frames]
              for name in ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot", "contacts")}
    return HOISequence(**arrays, fps=first.fps, text=first.text, object_mesh=first.object_mesh,
                       object_mesh_uri=first.object_mesh_uri, object_mesh_sha256=first.object_mesh_sha256,
                       rest_offsets=first.rest_offsets, metadata=dict(first.metadata))
