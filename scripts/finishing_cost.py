#!/usr/bin/env python3
"""What the finishing stage does to MPJPE and T_obj: ContactDM's raw output against the finished one.

For the first ``--num`` test sequences of a split (optionally only some interaction types), runs
``GenHOIPipeline.generate`` as the Tables 1-3 evaluation does (the ground-truth motion given,
DDIM-10 + guidance, seed = index) with one candidate, and prints for the raw (stage 2) and the
finished (stage 3) sequence: MPJPE over all joints, over the six arm joints (elbows, wrists,
hands) and over the rest; T_obj; and how far the finishing stage moved the hand joints in the
frames it labels as held. Synthetic data: the split folders ``genhoi eval`` builds.

    .venv/bin/python scripts/finishing_cost.py --split DATA/test_unseen --num 16 --interactions TYPES
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from genhoi_core import skeleton  # noqa: E402
from genhoi_core.data.store import HOIStore  # noqa: E402
from genhoi_core.evaluation.generation import sampler_options  # noqa: E402
from genhoi_core.pipeline import GenHOIPipeline  # noqa: E402

_ARM_JOINTS = (18, 19, 20, 21, skeleton.LEFT_HAND, skeleton.RIGHT_HAND)  # elbows, wrists, hand joints
_CM = 100.0


def _joint_errors_cm(seq, gt) -> np.ndarray:
    """(T, J) root-relative joint errors in cm (MPJPE before the mean)."""
    pred, true = np.asarray(seq.joints, np.float64), np.asarray(gt.joints, np.float64)
    return np.linalg.norm((pred - pred[:, :1]) - (true - true[:, :1]), axis=-1) * _CM


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--split", required=True, type=Path, help="a test split folder (genhoi eval's data dir)")
    parser.add_argument("--num", type=int, default=16, help="sequences (the first ones of the split)")
    parser.add_argument("--interactions", default="", help="comma-separated types to keep (default: all)")
    args = parser.parse_args(argv)
    keep = {t for t in args.interactions.split(",") if t}
    store = HOIStore(args.split)
    chosen = [i for i, r in enumerate(store.records) if not keep or r.interaction in keep][:args.num]
    pipeline = GenHOIPipeline.from_pretrained()
    others = [j for j in range(skeleton.NUM_JOINTS) if j not in _ARM_JOINTS]
    rows = {"raw": [], "finished": []}
    moved, plausible = [], []
    for n, index in enumerate(chosen):
        gt = store.sequence(index)
        result = pipeline.generate(gt.text, gt.object_mesh, motion=gt, seed=n, sampler=sampler_options(10),
                                   candidates=1)
        plausible.append(bool(result.report.plausible))
        for name, seq in (("raw", result.raw_sequence), ("finished", result.sequence)):
            err = _joint_errors_cm(seq, gt)
            t_obj = np.linalg.norm(np.asarray(seq.object_pos) - np.asarray(gt.object_pos), axis=-1).mean() * _CM
            rows[name].append((err.mean(), err[:, list(_ARM_JOINTS)].mean(), err[:, others].mean(), t_obj))
        held = np.asarray(result.sequence.contacts)[:, :2] > 0.5
        hands = [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]
        shift = np.linalg.norm(np.asarray(result.sequence.joints)[:, hands]
                               - np.asarray(result.raw_sequence.joints)[:, hands], axis=-1)
        if held.any():
            moved.append(shift[held].mean() * _CM)
    print(f"{args.split} ({len(chosen)} sequences, one candidate, DDIM-10 + guidance)")
    for name, values in rows.items():
        mpjpe, arms, rest, t_obj = np.mean(values, axis=0)
        print(f"  {name:8s} MPJPE {mpjpe:5.2f} cm (arm joints {arms:5.2f}, others {rest:5.2f})  T_obj {t_obj:5.2f} cm")
    print(f"  hand joints moved by finishing in held frames: {np.mean(moved):.1f} cm (mean); "
          f"finished result MuJoCo-plausible: {np.mean(plausible):.0%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
