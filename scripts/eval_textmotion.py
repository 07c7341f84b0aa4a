"""Sanity numbers of a text-motion feature extractor on ground-truth data (docs/evaluation.md).

    .venv/bin/python scripts/eval_textmotion.py --data data/test_seen --other data/test_unseen

Prints JSON: top-3 R-precision of the ground-truth motions of --data (seed 0,
and mean/std over --repeats shuffles, as Guo et al. 2022 repeat it), and FIDs
between --data and --other versus between the two halves of --data (which
should be much smaller: same distribution). FID is biased upward for small
sets, so the half-set comparisons use equal sizes (N/2 vs N/2) over --repeats
random halvings, and one more compares half of --data with the other half
jittered by JITTER_M of per-frame joint noise (a typical generation artifact).
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import torch

from genhoi_core.data.store import HOIStore
from genhoi_core.evaluation.text_motion import (DEFAULT_WEIGHTS, frechet_distance, load_text_motion, motion_embeddings,
                                                r_precision, text_embeddings)
from genhoi_core.training.loop import load_text_embeddings

JITTER_M = 0.02  # std of the Gaussian noise added to every joint coordinate of every frame, metres


def _embed(model, root):
    store = HOIStore(root)
    sequences = [store.sequence(i) for i in range(len(store))]
    table = load_text_embeddings(root, [s.text for s in sequences], encoder=model.config.text_encoder,
                                 dim=model.config.text_dim, write=False)
    text = text_embeddings(model, torch.stack([table[s.text] for s in sequences]))
    return sequences, text, motion_embeddings(model, sequences)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights", default=str(DEFAULT_WEIGHTS), help="extractor checkpoint directory")
    parser.add_argument("--data", required=True, help="dataset whose ground-truth R-precision is measured")
    parser.add_argument("--other", required=True, help="a differently distributed dataset, for FID")
    parser.add_argument("--repeats", type=int, default=20,
                        help="R-precision shuffles (seeds 0..N-1) and FID random halvings")
    args = parser.parse_args()
    torch.set_num_threads(1)
    model = load_text_motion(args.weights)
    sequences, text, motion = _embed(model, args.data)
    _, other_text, other = _embed(model, args.other)
    half = len(motion) // 2
    runs = [r_precision(text, motion, seed=s) for s in range(args.repeats)]
    rng = np.random.default_rng(0)
    jittered = motion_embeddings(model, [
        dataclasses.replace(s, joints=s.joints + rng.normal(0, JITTER_M, s.joints.shape).astype(np.float32))
        for s in sequences])
    same, across, noisy = [], [], []
    for _ in range(args.repeats):
        a, b = np.split(rng.permutation(len(motion))[:2 * half], 2)
        same.append(frechet_distance(motion[a], motion[b]))
        across.append(frechet_distance(motion[a], other[rng.permutation(len(other))[:half]]))
        noisy.append(frechet_distance(motion[a], jittered[b]))
    report = {
        "sequences": {"data": len(motion), "other": len(other)},
        "r_precision_top3_gt": r_precision(text, motion, seed=0),
        "r_precision_top3_gt_mean": float(np.mean(runs)), "r_precision_top3_gt_std": float(np.std(runs)),
        "r_precision_top3_gt_other": r_precision(other_text, other, seed=0),
        "chance": 3 / 32,
        "fid_data_vs_other": frechet_distance(motion, other),
        "fid_data_first_vs_second_half": frechet_distance(motion[:half], motion[half:2 * half]),
        **{f"fid_data_half_vs_{name}_half": {"mean": float(np.mean(v)), "std": float(np.std(v))}
           for name, v in (("data", same), ("other", across), ("jittered_data", noisy))},
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
