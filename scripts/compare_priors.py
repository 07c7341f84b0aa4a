"""How often the motion prior alone does what the text asks, for two prior checkpoints.

    .venv/bin/python scripts/compare_priors.py --priors genhoi_core/weights/prior_small runs/prior_ft10 \
        --data-dir eval/data --count 16

Samples the prior (DDIM-20, seed = index, started at the ground truth's first
frame) for the text and object of the first ``--count`` sequences of the
unseen and cross-dataset test splits and applies the text rule of each
sequence's interaction type; also prints the fraction of frames with the head
joint below the pelvis. The rest of the pipeline is not involved.
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from genhoi_core import representation as rep
    from genhoi_core import skeleton
    from genhoi_core.data.store import HOIStore
    from genhoi_core.evaluation.tables import TEST_SPLITS, ensure_split
    from genhoi_core.metrics.compliance import text_compliance
    from genhoi_core.models.loading import load_model
    from genhoi_core.pipeline import GenHOIPipeline, SamplerOptions

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--priors", nargs="+", required=True, metavar="DIR", help="prior checkpoint dirs")
    parser.add_argument("--data-dir", required=True, metavar="DIR", help="test splits (built there if absent)")
    parser.add_argument("--count", type=int, default=16, help="sequences per split (default 16)")
    args = parser.parse_args(argv)
    pipeline = GenHOIPipeline.from_pretrained()
    head = skeleton.JOINT_NAMES.index("head")
    for directory in args.priors:
        prior, _, extras = load_model(directory, kind="prior")
        pipeline.prior, pipeline.prior_normalizer = prior.eval(), extras["normalizer"]
        passed, below = collections.defaultdict(list), []
        for split in (s for s in TEST_SPLITS if s.name in ("unseen", "cross_dataset")):
            store = HOIStore(ensure_split(Path(args.data_dir), split, max(args.count, 2)))
            for i in range(args.count):
                truth, kind = store.sequence(i), store.records[i].interaction
                seq = pipeline.sample_prior(truth.text, truth.object_mesh, seed=i, sampler=SamplerOptions(steps=20),
                                            start=rep.CanonicalFrame.of_sequence(truth))
                passed[kind].append(text_compliance(seq, interaction=kind).passed)
                below.append(float(np.mean(seq.joints[:, head, 2] < seq.joints[:, 0, 2])))
        every = [x for v in passed.values() for x in v]
        print(f"{directory}: follows the text {sum(every)}/{len(every)} "
              f"({', '.join(f'{k} {sum(v)}/{len(v)}' for k, v in sorted(passed.items()))}); "
              f"head below the pelvis in {np.mean(below):.0%} of frames", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
