"""Compare two weights directories on default ``generate`` given the ground-truth motion.

    .venv/bin/python scripts/compare_weights.py --weights DIR_A DIR_B --data-dir eval/data --count 24 \
        [--candidates 4] [--splits unseen,cross_dataset]

For the first ``--count`` sequences of each test split (built into ``--data-dir``
as ``genhoi eval`` builds them if absent: seeds 1, 2, 3), runs
``GenHOIPipeline.generate`` with the sequence's text, object and human motion
(best of ``--candidates``, finishing, DDIM-10 + guidance, seed = index) and prints T_obj,
MPJPE, T_root, contact F1, the MuJoCo verdict and whether the result passes the text
rule of the sequence's interaction type, per weights directory ("shipped" is
genhoi_core/weights). This is what decided which fine-tuned checkpoints were
shipped (docs/training.md).
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import numpy as np


def evaluate(weights: str, data_dir: Path, count: int, candidates: int, splits: list[str]) -> dict:
    from genhoi_core.data.store import HOIStore
    from genhoi_core.evaluation.generation import sampler_options
    from genhoi_core.evaluation.tables import TEST_SPLITS, ensure_split
    from genhoi_core.metrics import evaluate_sequence
    from genhoi_core.metrics.compliance import text_compliance
    from genhoi_core.pipeline import GenHOIPipeline

    pipeline = GenHOIPipeline.from_pretrained(None if weights == "shipped" else weights)
    out = {}
    for split in (s for s in TEST_SPLITS if s.name in splits):
        store = HOIStore(ensure_split(data_dir, split, max(count, 2)))
        rows = []
        for i in range(count):
            truth, kind = store.sequence(i), store.records[i].interaction
            result = pipeline.generate(truth.text, truth.object_mesh, motion=truth, seed=i, sampler=sampler_options(10),
                                       candidates=candidates)
            m = evaluate_sequence(result.sequence, truth)
            rows.append({"kind": kind, "t_obj_cm": m["t_obj_cm"], "mpjpe_cm": m["mpjpe_cm"],
                         "t_root_cm": m["t_root_cm"], "f1": m["contact_f1"],
                         "plausible": bool(result.report.plausible),
                         "follows": bool(text_compliance(result.sequence, interaction=kind).passed)})
        out[split.name] = rows
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights", nargs="+", required=True, metavar="DIR", help='weights dirs ("shipped" allowed)')
    parser.add_argument("--data-dir", required=True, metavar="DIR", help="test splits (built there if absent)")
    parser.add_argument("--count", type=int, default=24, help="sequences per split (default 24)")
    parser.add_argument("--candidates", type=int, default=4, help="best-of-N (default 4)")
    parser.add_argument("--splits", default="unseen,cross_dataset", help="comma-separated test splits")
    args = parser.parse_args(argv)
    splits = [s.strip() for s in args.splits.split(",") if s.strip()]
    for weights in args.weights:
        for split, rows in evaluate(weights, Path(args.data_dir), args.count, args.candidates, splits).items():
            mean = {k: np.mean([r[k] for r in rows])
                    for k in ("t_obj_cm", "mpjpe_cm", "t_root_cm", "f1", "plausible", "follows")}
            by_kind = collections.defaultdict(list)
            for r in rows:
                by_kind[r["kind"]].append(r["follows"])
            print(f"{weights} {split}: T_obj {mean['t_obj_cm']:.1f} cm, MPJPE {mean['mpjpe_cm']:.2f} cm, "
                  f"T_root {mean['t_root_cm']:.1f} cm, "
                  f"contact F1 {mean['f1']:.3f}, plausible {mean['plausible']:.0%}, follows the text "
                  f"{mean['follows']:.0%} ({', '.join(f'{k} {sum(v)}/{len(v)}' for k, v in sorted(by_kind.items()))})",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
