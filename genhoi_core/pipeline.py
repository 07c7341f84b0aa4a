"""The GenHOI pipeline: text + object mesh (+ optional human motion) -> HOISequence.

    motion  = given | retrieved from the motion library | sampled from the prior
    stage 1 = Object-AnchorNet: the object pose at K keyframes of that motion
              (genhoi_core.stages.keyframes)
    stage 2 = ContactDM: the dense 120-frame window from the keyframes, with
              keyframe binding and reconstruction guidance (genhoi_core.stages.densify)
    stage 3 = the contact-consistent finishing stage (genhoi_core.stages.finishing)
              and the MuJoCo best-of-N verifier (genhoi_core.stages.verify)

N candidates (``candidates``, default 4) go through stages 1-2 as one tensor
batch; each is finished, checked in MuJoCo, and the best one is returned with
every candidate's verdict. Longer sequences are made of 120-frame windows that
overlap by ``WINDOW_OVERLAP`` frames; the overlap of each new window is fixed
to the previous window's result (x0 replacement), so the seams are continuous.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from genhoi_core import representation as rep
from genhoi_core.body import BodySurface
from genhoi_core.data.dataset import ObjectGeometryCache
from genhoi_core.diffusion import DDIMScheduler, DDPMScheduler, NoiseSchedule
from genhoi_core.errors import GenHOIError, SequenceError
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.models.guidance import GuidanceConfig
from genhoi_core.sequence import HOISequence
from genhoi_core.stages import keyframes as stage1
from genhoi_core.stages import densify as stage2
from genhoi_core.stages import finishing as stage3
from genhoi_core.stages import placing, verify
from genhoi_core.stages.densify import WINDOW_OVERLAP, GenerationCancelled
from genhoi_core.text import make_text_encoder, validate_text
from genhoi_core.text.sides import named_side

DEFAULT_WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
SAMPLERS = ("ddim", "ddpm")
MAX_FRAMES = 1800  # frames (60 s at 30 fps): longer requests are refused, not queued for minutes
MAX_SAMPLER_STEPS = 1000  # the diffusion has T = 1000 steps
MOTION_SOURCES = ("given", "retrieval", "prior")
DEFAULT_CANDIDATES = 4  # best-of-N: candidates generated as one batch and checked in MuJoCo
MAX_CANDIDATES = 16  # more would only cost time; the batch grows linearly

ProgressFn = Callable[[str, int, int], "bool | None"]  # (stage, step, total) -> False cancels


class OptionsError(GenHOIError):
    """Sampler options or frame counts outside their valid range."""


@dataclass
class SamplerOptions:
    name: str = "ddim"  # "ddim" (default, 50 steps) or "ddpm" (1000 steps, as CHOIS samples)
    steps: int = 50  # DDIM steps; DDPM always runs all 1000
    eta: float = 0.0  # DDIM stochasticity
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    # Replace the human and object rows of x0_hat at the keyframes with the stage-1
    # keyframe poses at every step (inpainting, as MDM/CHOIS do for known frames): the
    # masked pose channels alone only condition the denoiser, they do not bind it.
    # The frames around each keyframe follow it (stages.densify.bind_keyframes), so no seam.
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
    sequence: HOISequence  # the chosen candidate, finished (stage 3): what every consumer gets
    keyframes: list[int]  # frame indices (whole sequence) where AnchorNet placed the object
    keyframe_object_poses: np.ndarray  # (K_total, 4, 4) world poses from stage 1 of the chosen candidate
    motion_source: str
    seed: int
    timings_s: dict[str, float]
    candidates: list[verify.CandidateResult] = field(default_factory=list)  # all of them, the chosen one marked
    report: object | None = None  # the chosen candidate's PlausibilityReport (None when not verified)
    raw_sequence: HOISequence | None = None  # the chosen candidate before finishing (stage 2 output)


def _frames_of(motion: HOISequence, start: int, count: int) -> HOISequence:
    """``count`` frames from ``start``, padding past the end by holding the last frame."""
    idx = np.minimum(np.arange(start, start + count), motion.num_frames - 1)
    return HOISequence(joints=motion.joints[idx], local_rot6d=motion.local_rot6d[idx], root_pos=motion.root_pos[idx],
                       object_pos=motion.object_pos[idx], object_rot=motion.object_rot[idx],
                       contacts=motion.contacts[idx], fps=motion.fps, rest_offsets=motion.rest_offsets)


def _prepare_stage3(mesh: ObjectMesh, *, finishing: bool, verify_physics: bool) -> threading.Thread:
    """Start computing stage 3's per-mesh data (finishing geometry, the MuJoCo convex decomposition) in
    a thread while stages 1-2 run: a new mesh costs 0.1-1.9 s there that would otherwise be paid after
    the diffusion. Both are cached per mesh, so stage 3 then finds them ready."""

    def work():
        try:
            if finishing:
                stage3.mesh_geometry(mesh)
            if verify_physics:
                verify.prepare(mesh)
        except Exception:  # noqa: BLE001 - stage 3 recomputes it and raises the error where it belongs
            pass

    # Not a daemon: a thread still inside torch or trimesh when the interpreter finalises can crash
    # it, so exit waits for it (at most the seconds above) when a generation ended early.
    thread = threading.Thread(target=work, name="genhoi-stage3-mesh")
    thread.start()
    return thread


def _support_height(text: str, interaction: str | None, asked_m: float | None, default_m: float) -> float:
    """The support height (m) for finishing: that of :func:`.placing.support_height` for a text whose
    type puts the object up on a support (so only such a text's written height can be refused), else
    the one asked for or the default, which finishing does not use."""
    from genhoi_core.data.types import get_type

    if interaction is not None and get_type(interaction).places_on_support:
        return placing.support_height(text, asked_m, default_m)
    return default_m if asked_m is None else asked_m


def _checked_candidates(candidates) -> int:
    if isinstance(candidates, bool) or not isinstance(candidates, (int, np.integer)) \
            or not 1 <= candidates <= MAX_CANDIDATES:
        raise OptionsError(f"candidates must be an integer in [1, {MAX_CANDIDATES}], got {candidates!r}")
    return int(candidates)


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
        self._classifier = None  # text -> interaction type, built on first use (metrics.compliance)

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
                 candidates: int = DEFAULT_CANDIDATES, finishing: bool = True, verify_physics: bool = True,
                 support_height_m: float | None = None,
                 default_support_height_m: float = placing.DEFAULT_SUPPORT_HEIGHT_M) -> GenerationResult:
        """Generate one interaction, the best of ``candidates``.

        Args:
            text: the command, e.g. "lift the box and put it down".
            mesh: an ObjectMesh or a path to a mesh file (metres).
            motion: a human motion to follow (its object channels are ignored).
                Without it the motion comes from ``motion_source``: "retrieval"
                from the motion library (by the text's interaction type and the
                object's size) or "prior"; default: :meth:`default_motion_source`.
            num_frames: output length at 30 fps, 1..MAX_FRAMES.
            seed: seeds every random draw, so equal inputs give equal outputs.
            sampler: DDIM/DDPM and guidance options.
            callback: ``(stage, step, total)``; returning False cancels.
            keyframe_object_poses: (K_total, 4, 4) world object poses to use in
                place of AnchorNet's (the paper's GenHOI-GT evaluation).
            candidates: N, generated as one batch (1..MAX_CANDIDATES).
            finishing: run stage 3's finishing on every candidate (off: the raw
                ContactDM output, for ablations).
            verify_physics: check every candidate in MuJoCo and return the best
                (a plausible one first); off: the first candidate, unchecked.
            support_height_m: the height (m) of the shelf or table that a text asking to put the
                object up on one places it on (finishing adds the box to the scene under the object,
                ``metadata["support"]``); other texts ignore it. None: the height the text writes
                out ("the 70 cm shelf", :func:`.placing.height_in_text`), else
                ``default_support_height_m``.
        """
        timings: dict[str, float] = {}
        start = time.perf_counter()
        sampler = sampler or SamplerOptions()
        text = validate_text(text)
        if isinstance(num_frames, bool) or not isinstance(num_frames, (int, np.integer)) \
                or not 1 <= num_frames <= MAX_FRAMES:
            raise OptionsError(f"num_frames must be an integer in [1, {MAX_FRAMES}], got {num_frames!r}")
        num_frames = int(num_frames)
        count = _checked_candidates(candidates)
        if support_height_m is not None:
            placing.check_support_height(support_height_m)
        placing.check_support_height(default_support_height_m)
        mesh = mesh if isinstance(mesh, ObjectMesh) else ObjectMesh.load(mesh)
        mesh, _ = mesh.canonicalised()
        geometry = self.geometry.get(mesh)
        preparing = _prepare_stage3(mesh, finishing=finishing, verify_physics=verify_physics)
        text_emb = self.text_encoder.encode([text]).to(self.device)
        generator = torch.Generator(device="cpu").manual_seed(int(seed))
        source = "given" if motion is not None else motion_source or self.default_motion_source()
        if motion is None and source not in MOTION_SOURCES[1:]:
            raise OptionsError(f"motion_source must be one of {MOTION_SOURCES[1:]}, got {source!r}")
        # The type the text asks for, read once: typed retrieval, finishing and the verifier's text rule use it.
        interaction = self.text_interaction(text) if verify_physics or finishing or source == "retrieval" \
            else None
        support_height = _support_height(text, interaction, support_height_m, default_support_height_m)
        self._report(callback, "validating", 1, 1)
        timings["validate"] = time.perf_counter() - start

        t0 = time.perf_counter()
        if motion is not None:
            if not isinstance(motion, HOISequence):
                raise SequenceError(f"motion must be an HOISequence, got {type(motion).__name__}")
            motions = [motion] * count
        else:
            motions = self._motions_from_source(source, text_emb, geometry, num_frames, generator, sampler,
                                                callback, count, interaction=interaction, mesh=mesh, text=text)
        timings["motion"] = time.perf_counter() - t0

        raw, all_keyframes, all_poses = self._stages_1_2(text, mesh, geometry, text_emb, motions, num_frames,
                                                         generator, sampler, callback, keyframe_object_poses,
                                                         timings)
        t0 = time.perf_counter()
        preparing.join()
        self._report(callback, "finishing", 0, count)
        # A retrieved kick knows its kicking foot and frames: the finishing stage places the object at that foot.
        finished = [stage3.finish(seq, mesh, foot_contact=motion.metadata.get("library_foot_contact"),
                                  kick_motion=motion, interaction=interaction, support_height_m=support_height)
                    if finishing else seq
                    for seq, motion in zip(raw, motions)]
        timings["finishing"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self._report(callback, "verifying", 0, count)
        if verify_physics:
            rule = _text_rule(interaction)
            results = _refinished_where_physics_fails(verify.verify_candidates(finished, mesh=mesh, compliance=rule), raw,
                                               motions, mesh, rule, interaction)
        else:
            results = [verify.CandidateResult(index=i, sequence=s, report=None, score=math.inf)
                       for i, s in enumerate(finished)]
        best = verify.choose(results)
        timings["verify"] = time.perf_counter() - t0
        self._report(callback, "packing", 1, 1)
        sequence = best.sequence
        sequence.metadata.update({
            "seed": int(seed), "sampler": sampler.name, "sampler_steps": sampler.steps if sampler.name == "ddim" else 1000,
            "guidance": sampler.guidance.enabled, "keyframes": all_keyframes, "motion_source": source,
            "windows": [int(s) for s in self._window_starts(num_frames)], "finishing":
            sequence.metadata.get("finishing") if finishing else None, "candidates": [c.to_dict() for c in results],
        })
        retrieved = {k: v for k, v in motions[best.index].metadata.items() if k.startswith(("retrieved_", "retrieval_",
                                                                                            "library_"))}
        if retrieved:
            sequence.metadata["retrieval"] = retrieved
        timings["total"] = time.perf_counter() - start
        sequence.metadata["timings_s"] = {k: round(v, 4) for k, v in timings.items()}
        return GenerationResult(sequence=sequence, keyframes=all_keyframes,
                                keyframe_object_poses=all_poses[best.index], motion_source=source,
                                seed=int(seed), timings_s=timings, candidates=results, report=best.report,
                                raw_sequence=raw[best.index])

    # -- stages 1 and 2, all candidates in one batch --------------------------

    def _stages_1_2(self, text, mesh, geometry, text_emb, motions, num_frames, generator, sampler, callback,
                    given_poses, timings):
        count = len(motions)
        surfaces = [BodySurface(offsets=m.rest_offsets.astype(np.float64)) for m in motions]
        windows = self._window_starts(num_frames)
        pieces = [[] for _ in range(count)]
        poses_of = [[] for _ in range(count)]
        all_keyframes: list[int] = []
        previous = None
        timings["keyframes"] = timings["diffusion"] = 0.0
        keyframe_local = rep.keyframe_indices(rep.WINDOW_FRAMES, self.contactdm.config.num_keyframes)
        for w, window_start in enumerate(windows):
            batch = [_frames_of(m, window_start, rep.WINDOW_FRAMES) for m in motions]
            t0 = time.perf_counter()
            self._report(callback, "keyframes", w, len(windows))
            if given_poses is not None:
                k = len(keyframe_local)
                poses = [np.asarray(given_poses, np.float64)[w * k:(w + 1) * k]] * count
            else:
                poses = stage1.keyframe_object_poses_batch(self.anchornet, batch, keyframe_local, geometry, text_emb,
                                                           surfaces)
            timings["keyframes"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            known = None
            if previous is not None:
                known = [p.sliced(p.num_frames - WINDOW_OVERLAP, p.num_frames) for p in previous]
            results = stage2.densify_windows(
                self.contactdm, self.contactdm_normalizer, batch, keyframe_local, poses, geometry, text_emb, surfaces,
                generator=generator, sampler=sampler, schedule=self.schedule,
                progress=lambda stage, i, total: self._report(callback, stage, i, total), known=known, text=text,
                mesh=mesh)
            timings["diffusion"] += time.perf_counter() - t0
            keep_from = 0 if previous is None else WINDOW_OVERLAP
            for b, result in enumerate(results):
                pieces[b].append(result.sliced(keep_from, result.num_frames))
                poses_of[b].append(poses[b])
            all_keyframes.extend(int(window_start + k) for k in keyframe_local)
            previous = results
        raw = [_concatenate(p, num_frames) for p in pieces]
        return raw, all_keyframes, [np.concatenate(p) for p in poses_of]

    def text_interaction(self, text: str) -> str:
        """The interaction type ``text`` asks for (nearest paraphrase set through the text encoder)."""
        from genhoi_core.metrics import compliance

        if self._classifier is None:
            self._classifier = compliance.TextClassifier(self.text_encoder)
        return self._classifier.classify([text])[0]

    def keyframe_object_poses(self, window: HOISequence, keyframes, geometry, text_emb, surface) -> np.ndarray:
        """(K, 4, 4) world object poses at ``keyframes`` of ``window`` (stage 1, AnchorNet)."""
        return stage1.keyframe_object_poses(self.anchornet, window, keyframes, geometry, text_emb, surface)

    # -- motion sources ------------------------------------------------------

    def default_motion_source(self) -> str:
        """"retrieval" when the motion library knows each motion's interaction type and object size
        (typed retrieval follows the text far more often than the prior: docs/evaluation.md), else
        "prior" when one is installed, else "retrieval"."""
        typed = self.motion_library is not None and self.motion_library.interactions is not None
        return "retrieval" if typed or self.prior is None else "prior"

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
        seq = self._motions_from_source("prior", self.text_encoder.encode([text]).to(self.device),
                                        self.geometry.get(mesh), num_frames, generator, sampler or SamplerOptions(),
                                        None, 1, start=start)[0]
        seq.text, seq.object_mesh, seq.object_mesh_sha256 = text, mesh, mesh.sha256
        return seq

    def _motions_from_source(self, source, text_emb, geometry, num_frames, generator, sampler, callback, count,
                             start: rep.CanonicalFrame | None = None, interaction: str | None = None,
                             mesh: ObjectMesh | None = None, text: str = "") -> list[HOISequence]:
        if source == "retrieval":
            from genhoi_core.motion_library import object_size
            from genhoi_core.geometry.rest_pose import rest_geometry

            if self.motion_library is None:
                raise OptionsError("no motion library is installed; pass a motion or use the prior")
            # The candidates are the best-ranked motions of the type the text asks for, made for an object
            # of about this size, alternating with those of its height where hands move it (one motion per
            # candidate, so best-of-N chooses among different motions). Its size as it rests on the floor,
            # where finishing puts it: the library's objects stand upright, so theirs is their canonical one.
            # Motions done with the hand or foot the text names come first (mirrored only where none is).
            return self.motion_library.retrieve(
                text_emb[0].cpu(), num_frames=num_frames, count=count,
                interaction=interaction, by_height=_moved_by_hands(interaction),
                hand=named_side(text, "hand"), foot=named_side(text, "foot"),
                size=object_size(mesh, rest_geometry(mesh).tilt) if mesh is not None else None)
        if self.prior is None:
            raise OptionsError("no motion prior is installed; pass a motion or use retrieval")
        pieces, previous = [[] for _ in range(count)], None
        prior_sampler = SamplerOptions(name=sampler.name, steps=sampler.steps, eta=sampler.eta,
                                       guidance=GuidanceConfig(enabled=False))
        first = start or rep.CanonicalFrame(yaw_rot=np.eye(3), offset=np.zeros(3))
        normalizer = self.prior_normalizer
        cond_args = {"text_emb": text_emb[:1].expand(count, -1),
                     "bps": geometry.bps.reshape(1, -1).expand(count, -1).to(self.device)}
        for _ in self._window_starts(num_frames):
            frames = [first] * count if previous is None else [
                rep.CanonicalFrame.of_sequence(p, p.num_frames - WINDOW_OVERLAP) for p in previous]
            known_x0 = None
            if previous is not None:
                known_x0 = torch.stack([normalizer.normalize(torch.as_tensor(rep.sequence_to_features(
                    p.sliced(p.num_frames - WINDOW_OVERLAP, p.num_frames), f))) for p, f in zip(previous, frames)])
            x = stage2.run_sampler(self.prior, cond_args, batch=count, generator=generator, sampler=prior_sampler,
                                   schedule=self.schedule, known_x0=known_x0, stage="motion_prior",
                                   progress=lambda stage, i, total: self._report(callback, stage, i, total))
            features = normalizer.denormalize(x)
            results = [rep.features_to_sequence(features[b], frames[b], joints_from_fk=True) for b in range(count)]
            for b, result in enumerate(results):
                pieces[b].append(result.sliced(0 if previous is None else WINDOW_OVERLAP, result.num_frames))
            previous = results
        return [_concatenate(p, num_frames) for p in pieces]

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


def _text_rule(interaction: str):
    """``sequence -> ComplianceResult``: the text-compliance rule of ``interaction``."""
    from genhoi_core.metrics import compliance

    return lambda sequence: compliance.text_compliance(sequence, interaction=interaction)


def _moved_by_hands(interaction: str | None) -> bool:
    """Whether a hand moves the object in the text's interaction type (not a foot, as in a kick)."""
    from genhoi_core.data.types import get_type

    return interaction is None or get_type(interaction).moved_by_hands


def _refinished_where_physics_fails(results, raw, motions, mesh, rule, interaction: str | None = None):
    """``results`` where each candidate whose object MuJoCo moves (a kick, or a tip after the hands let go)
    and that fails the check is finished again, first with the check's own soft contacts for that object
    (rigid ones can send a rolling object elsewhere), then, for a kick, without it (the object stays
    where it stands, as for any motion): physics comes before the text, and a foot can wedge an object
    against the floor (a cone) or pass over it (a disk) where the retrieved kick met a box. The best
    version is kept (:func:`verify.rank`). ``interaction``: the type the text asks for, as finishing
    takes it."""
    out = []
    for result, seq, motion in zip(results, raw, motions):
        foot_contact = motion.metadata.get("library_foot_contact")
        retries = [{"foot_contact": foot_contact, "kick_motion": motion, "rigid_contacts": False,
                    "interaction": interaction}]
        if foot_contact is not None:
            retries.append({"interaction": interaction})
        for options in retries:
            phases = result.sequence.metadata.get("finishing", {}).get("phases", [])
            if result.report is None or result.report.plausible or not any(p["mode"] in ("kick", "tip")
                                                                           for p in phases):
                break
            [again] = verify.verify_candidates([stage3.finish(seq, mesh, **options)], mesh=mesh, compliance=rule)
            again.index = result.index
            result = min(result, again, key=verify.rank)
        out.append(result)
    return out


def _concatenate(pieces: list[HOISequence], num_frames: int) -> HOISequence:
    first = pieces[0]
    arrays = {name: np.concatenate([getattr(p, name) for p in pieces])[:num_frames]
              for name in ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot", "contacts")}
    return HOISequence(**arrays, fps=first.fps, text=first.text, object_mesh=first.object_mesh,
                       object_mesh_uri=first.object_mesh_uri, object_mesh_sha256=first.object_mesh_sha256,
                       rest_offsets=first.rest_offsets, metadata=dict(first.metadata))
