"""FID and R-precision of human motions (Guo et al. 2022), with the text-motion extractor.

The extractor (``genhoi_core.models.text_motion``: motion features, network)
maps a motion and its description to L2-normalised embeddings; the shipped one
is ``genhoi_core/weights/textmotion_small`` (trained by ``genhoi train
textmotion``). Its training objective ranks by cosine similarity, which on the
unit sphere is the ranking by Euclidean distance used by :func:`r_precision`.
FID is therefore in squared units of that sphere (0..4 for the mean term).

    model = load_text_motion()
    motion_metrics(model, generated, ground_truth, texts)
    # {"fid": ..., "r_precision_top3": ..., "r_precision_top3_gt": ...}
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import scipy.linalg
import torch

from genhoi_core.errors import GenHOIError
from genhoi_core.models.text_motion import TextMotionConfig, TextMotionEncoder, motion_features

DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "weights" / "textmotion_small"
R_PRECISION_BATCH = 32  # texts each motion is ranked among (its own + 31 others), as in Guo et al. 2022
FID_EPS = 1e-6  # added to the covariance diagonals when their product has no finite square root

__all__ = ["DEFAULT_WEIGHTS", "TextMotionConfig", "TextMotionEncoder", "frechet_distance",
           "load_text_motion", "motion_embeddings", "motion_features", "motion_metrics", "r_precision",
           "text_embeddings"]


# --------------------------------------------------------------------------- embeddings

def load_text_motion(path: str | Path = DEFAULT_WEIGHTS, *, device: str = "cpu") -> TextMotionEncoder:
    """The extractor of a checkpoint directory (default: the shipped one), in eval mode."""
    from genhoi_core.models.loading import load_model

    return load_model(path, kind="text_motion", device=device)[0]


@torch.no_grad()
def motion_embeddings(model: TextMotionEncoder, sequences, *, batch_size: int = 64) -> np.ndarray:
    """(N, embed_dim) embeddings of the human motion of ``sequences`` (HOISequences)."""
    model.eval()
    device = model.feature_mean.device
    feats = []
    for i, seq in enumerate(sequences):
        if abs(seq.fps - model.config.fps) > 1e-3:
            raise GenHOIError(f"sequence {i} is at {seq.fps:g} fps; the extractor was trained at "
                              f"{model.config.fps:g} fps: resample it first")
        if seq.num_frames < model.min_frames:
            raise GenHOIError(f"sequence {i} has {seq.num_frames} frames; the extractor needs >= {model.min_frames}")
        feats.append(motion_features(seq.joints, fps=seq.fps))
    out = np.zeros((len(feats), model.config.embed_dim), np.float32)
    for length in sorted({f.shape[0] for f in feats}):  # one length per batch: no padding in the GRU
        idx = [i for i, f in enumerate(feats) if f.shape[0] == length]
        for start in range(0, len(idx), batch_size):
            chunk = idx[start:start + batch_size]
            batch = torch.as_tensor(np.stack([feats[i] for i in chunk]), device=device)
            out[chunk] = model.encode_motion(batch).cpu().numpy()
    return out


@torch.no_grad()
def text_embeddings(model: TextMotionEncoder, text_emb) -> np.ndarray:
    """(N, text_dim) sentence embeddings (of ``model.config.text_encoder``) -> (N, embed_dim)."""
    model.eval()
    device = model.feature_mean.device
    return model.encode_text(torch.as_tensor(np.asarray(text_emb), dtype=torch.float32, device=device)).cpu().numpy()


# --------------------------------------------------------------------------- metrics

def frechet_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Fréchet distance between Gaussian fits of (N, D) and (M, D) embedding sets."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if not (a.ndim == b.ndim == 2 and a.shape[1] == b.shape[1]):
        raise ValueError(f"need (N, D) and (M, D), got {a.shape}, {b.shape}")
    if not (len(a) >= 2 and len(b) >= 2):
        raise ValueError("a covariance needs at least 2 samples per set")
    mu_a, mu_b = a.mean(0), b.mean(0)
    cov_a, cov_b = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    root = scipy.linalg.sqrtm(cov_a @ cov_b)
    if not np.isfinite(root).all():  # singular product (fewer samples than dimensions): regularise
        eye = FID_EPS * np.eye(a.shape[1])
        root = scipy.linalg.sqrtm((cov_a + eye) @ (cov_b + eye))
    if np.iscomplexobj(root):  # round-off gives tiny imaginary parts; large ones mean a broken input
        if np.abs(root.imag).max() > 1e-3 * max(1.0, np.abs(root.real).max()):
            warnings.warn(f"sqrtm has an imaginary part of {np.abs(root.imag).max():.3g}; keeping the real part")
        root = root.real
    return float(np.sum((mu_a - mu_b) ** 2) + np.trace(cov_a) + np.trace(cov_b) - 2.0 * np.trace(root))


def r_precision(text_emb: np.ndarray, motion_emb: np.ndarray, *, top_k: int = 3,
                batch_size: int = R_PRECISION_BATCH, seed: int = 0) -> float:
    """Fraction of motions whose own text is among the ``top_k`` nearest of ``batch_size`` texts.

    ``text_emb[i]`` describes ``motion_emb[i]``. The pairs are shuffled (``seed``)
    and cut into batches; in each, every motion ranks the batch's texts by
    Euclidean distance (ties count in its favour). When N is not a multiple of
    the batch size, the last batch is the last ``batch_size`` shuffled pairs and
    only its not yet scored motions count, so every motion is scored once against
    ``batch_size - 1`` others. A set smaller than ``batch_size`` is one batch of
    all N (chance is then ``top_k / N`` instead of ``top_k / batch_size``).
    """
    text_emb, motion_emb = np.asarray(text_emb, np.float64), np.asarray(motion_emb, np.float64)
    n = len(motion_emb)
    if not (text_emb.shape == motion_emb.shape and n >= 1):
        raise ValueError(f"need matching (N, D) text and motion embeddings, got {text_emb.shape}, {motion_emb.shape}")
    order = np.random.default_rng(seed).permutation(n)
    size = min(batch_size, n)
    hits = 0
    for start in range(0, n, size):
        begin = min(start, n - size)
        idx = order[begin:begin + size]
        dist = np.linalg.norm(motion_emb[idx, None] - text_emb[None, idx], axis=-1)  # (motion, text)
        rank = (dist < np.diag(dist)[:, None]).sum(axis=1)  # texts strictly nearer than the true one
        hits += int((rank[start - begin:] < top_k).sum())  # the motions no earlier batch scored
    return hits / n


def motion_metrics(model: TextMotionEncoder, generated, ground_truth, texts, *, seed: int = 0) -> dict:
    """FID and top-3 R-precision of ``generated`` against ``ground_truth`` (lists of HOISequences).

    ``texts``: (N, text_dim) sentence embeddings, or N strings (encoded with the
    model's text encoder); ``texts[i]`` describes ``generated[i]`` and
    ``ground_truth[i]``. Keys: ``fid`` (generated vs ground-truth motion
    embeddings), ``r_precision_top3`` (generated) and ``r_precision_top3_gt``
    (ground truth: the upper reference). All unitless.
    """
    if len(texts) and isinstance(texts[0], str):
        from genhoi_core.text import make_text_encoder

        texts = make_text_encoder(model.config.text_encoder).encode(list(texts))
    text = text_embeddings(model, texts)
    gen, gt = motion_embeddings(model, generated), motion_embeddings(model, ground_truth)
    if not len(text) == len(gen) == len(gt):
        raise GenHOIError(f"need one text per sequence: {len(text)} texts, {len(gen)} generated, "
                          f"{len(gt)} ground-truth sequences")
    return {"fid": frechet_distance(gen, gt), "r_precision_top3": r_precision(text, gen, top_k=3, seed=seed),
            "r_precision_top3_gt": r_precision(text, gt, top_k=3, seed=seed)}

