"""Stage 2: ContactDM fills in the dense window from the stage-1 keyframes.

The keyframe poses enter the denoiser three ways: as masked pose channels and
as contact-aware point features (the conditions it was trained with), and by
*binding* its x0 prediction at every denoising step. Binding replaces each
keyframe row with the stage-1 pose **and moves the frames around it with it**:
the correction at the keyframes is interpolated linearly between keyframes and
tapers to zero beyond the first and last one. Replacing the keyframe rows alone
(plain x0 inpainting, as MDM/CHOIS do for known frames) left every neighbour
where the network put it, so each keyframe showed as a one-frame jump of up to
tens of centimetres; with the correction spread over the gaps, the added motion
is the difference of two keyframe corrections divided by the 20-frame gap, a
slow drift rather than a seam. Guidance then acts on the bound x0 in the last
steps (CHOIS Sec. 3.3).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from genhoi_core import representation as rep
from genhoi_core import rotations
from genhoi_core.data.dataset import contact_point_set
from genhoi_core.diffusion import SamplingCancelled, sample
from genhoi_core.errors import GenHOIError
from genhoi_core.models.guidance import make_guidance_fn
from genhoi_core.sequence import HOISequence

WINDOW_OVERLAP = 30  # frames shared by consecutive windows; the new window's overlap is fixed to the old one
BOUND_CHANNELS = slice(0, rep.OBJECT.stop)  # human and object channels follow the keyframes; contacts stay free


class GenerationCancelled(GenHOIError):
    """The caller's progress callback asked to stop."""


def keyframe_weights(num_frames: int, rows, *, taper: int | None = None) -> np.ndarray:
    """(T, K) interpolation weights: linear between keyframes, tapering to 0 outside them.

    Column k is 1 at ``rows[k]`` and 0 at every other keyframe, so a correction
    ``delta @ W.T`` is exact at the keyframes and piecewise linear in between.
    Beyond the first (last) keyframe the weight falls to 0 over ``taper`` frames
    (default: the mean keyframe spacing).
    """
    rows = np.asarray(rows, np.float64)
    frames = np.arange(num_frames, dtype=np.float64)
    if taper is None:
        taper = int(np.mean(np.diff(rows))) if len(rows) > 1 else num_frames // 4
    taper = max(int(taper), 1)
    weights = np.zeros((num_frames, len(rows)))
    for k in range(len(rows)):
        weights[:, k] = np.interp(frames, rows, np.eye(len(rows))[k])
    before, after = frames < rows[0], frames > rows[-1]
    weights[before, 0] = np.clip(1.0 - (rows[0] - frames[before]) / taper, 0.0, 1.0)
    weights[after, -1] = np.clip(1.0 - (frames[after] - rows[-1]) / taper, 0.0, 1.0)
    return weights


def bind_keyframes(x0: torch.Tensor, weights: torch.Tensor, rows, values: torch.Tensor) -> torch.Tensor:
    """x0 (B, T, D) with its keyframe rows set to ``values`` (B, K, C) and the frames between following.

    ``weights`` is :func:`keyframe_weights` as a (T, K) tensor; the bound
    channels are :data:`BOUND_CHANNELS`.
    """
    out = x0.clone()
    delta = values.to(x0) - x0[:, rows, BOUND_CHANNELS]
    out[:, :, BOUND_CHANNELS] = x0[:, :, BOUND_CHANNELS] + torch.einsum("tk,bkc->btc", weights.to(x0), delta)
    return out


def run_sampler(model, cond_args: dict, *, batch: int, generator, sampler, schedule, progress: Callable,
                known_x0: torch.Tensor | None = None, binding=None, guidance_normalizer=None,
                object_points=None, stage: str = "diffusion") -> torch.Tensor:
    """Reverse diffusion for ``batch`` samples at once; returns normalised (B, T, 217) x0.

    ``known_x0`` (B, WINDOW_OVERLAP, 217) fixes the first frames (window overlap),
    ``binding`` = (weights (T, K), rows, values (B, K, C)) binds the keyframes.
    """
    device = next(model.parameters()).device
    with torch.no_grad():
        cond = model.encode_conditions(**cond_args)

    def denoise(x_t, t):
        x0 = model(x_t, t, cond)
        if binding is not None:
            x0 = bind_keyframes(x0, *binding)
        if known_x0 is not None:
            x0[:, :WINDOW_OVERLAP] = known_x0.to(x0)
        return x0

    guidance = None
    if guidance_normalizer is not None and sampler.guidance.enabled and model.config.contact_aware:
        guidance = make_guidance_fn(guidance_normalizer, object_points.to(device), sampler.guidance)

    def report(i, total, t):
        guided = guidance is not None and i >= total - sampler.guidance.last_steps
        return progress("guidance" if guided else stage, i, total)

    noise = torch.randn((batch, model.config.window, rep.FEATURE_DIM), generator=generator).to(device)
    try:
        return sample(denoise, sampler.scheduler(schedule), None, x_T=noise, callback=report,
                      guidance_fn=guidance, guidance_last_steps=sampler.guidance.last_steps)
    except SamplingCancelled as err:
        raise GenerationCancelled(str(err)) from None


def densify_windows(model, normalizer, windows: list[HOISequence], keyframes, poses: list[np.ndarray], geometry,
                    text_emb: torch.Tensor, surfaces, *, generator, sampler, schedule, progress: Callable,
                    known: list[HOISequence] | None, text: str, mesh) -> list[HOISequence]:
    """ContactDM on one window of each candidate, all candidates in one batch.

    ``windows`` are the human motions (their object channels are ignored),
    ``poses`` the (K, 4, 4) stage-1 world poses of each candidate.
    """
    device = next(model.parameters()).device
    batch = len(windows)
    frames, normalized, points = [], [], []
    for window, pose, surface in zip(windows, poses, surfaces):
        frame = rep.CanonicalFrame.of_sequence(window)
        features = torch.as_tensor(rep.sequence_to_features(window, frame))
        obj_rot_c = np.stack([frame.to_canonical_rotations(p[:3, :3]) for p in pose])
        obj_pos_c = frame.to_canonical_points(pose[:, :3, 3])
        features[keyframes, rep.OBJECT_POS] = torch.as_tensor(obj_pos_c, dtype=torch.float32)
        features[keyframes, rep.OBJECT_ROT6D] = torch.as_tensor(rotations.matrix_to_rot6d(obj_rot_c),
                                                                dtype=torch.float32)
        normalized.append(normalizer.normalize(features))  # its keyframe rows hold the stage-1 poses
        if model.config.contact_aware:
            human = frame.to_canonical_points(surface.pose_frames(window, keyframes)[0])
            ca = geometry.ca_points.double().numpy()
            obj = np.einsum("kij,mj->kmi", obj_rot_c, ca) + obj_pos_c[:, None]
            points.append(contact_point_set(torch.as_tensor(human, dtype=torch.float32),
                                            torch.as_tensor(obj, dtype=torch.float32),
                                            sampling=model.config.point_sampling, generator=generator))
        frames.append(frame)
    normalized_t = torch.stack(normalized)
    kf = torch.as_tensor(keyframes, device=device)[None].expand(batch, -1)
    cond_args = {"text_emb": text_emb[:1].expand(batch, -1).to(device),
                 "bps": geometry.bps.reshape(1, -1).expand(batch, -1).to(device)}
    if model.config.contact_aware:
        cond_args.update(keyframes=kf, contact_points=torch.stack(points).to(device))
    if model.config.keyframe_poses:
        cond_args.update(keyframes=kf, keyframe_x0=normalized_t.to(device))
    known_x0 = None
    if known is not None:
        known_x0 = torch.stack([normalizer.normalize(torch.as_tensor(rep.sequence_to_features(k, f)))
                                for k, f in zip(known, frames)])
    binding = None
    if sampler.keyframe_imputation:
        weights = torch.as_tensor(keyframe_weights(model.config.window, keyframes), dtype=torch.float32)
        binding = (weights, torch.as_tensor(keyframes), normalized_t[:, keyframes, BOUND_CHANNELS])
    x = run_sampler(model, cond_args, batch=batch, generator=generator, sampler=sampler, schedule=schedule,
                    progress=progress, known_x0=known_x0, binding=binding, guidance_normalizer=normalizer,
                    object_points=geometry.ca_points, stage="diffusion")
    features = normalizer.denormalize(x)
    return [rep.features_to_sequence(features[b], frames[b], fps=windows[b].fps, text=text, object_mesh=mesh,
                                     object_mesh_uri=mesh.source_uri, object_mesh_sha256=mesh.sha256,
                                     rest_offsets=windows[b].rest_offsets, joints_from_fk=True)
            for b in range(batch)]
