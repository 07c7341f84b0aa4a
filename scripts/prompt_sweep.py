"""One prompt on every held-out mesh: default generation, the MuJoCo verdict and the text rule.

.venv/bin/python scripts/prompt_sweep.py --prompt "kick the {noun} across the room" --seeds 0 1

The meshes are the developers' held-out set (genhoi_core/evaluation/heldout.py), written to
--mesh-dir; {noun} becomes each mesh's noun. "follows" applies the rule of the type the pipeline
reads from the text (printed with it), so choose a prompt whose type is not in doubt.
"""

from __future__ import annotations

import argparse
import time

from genhoi_core.evaluation.heldout import heldout_objects
from genhoi_core.pipeline import GenHOIPipeline


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--prompt", required=True, help='a prompt with "{noun}" for the object\'s noun')
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="generation seeds per mesh")
    parser.add_argument("--mesh-dir", default="/tmp/genhoi_heldout_meshes", help="where the meshes are written")
    args = parser.parse_args()
    pipeline = GenHOIPipeline.from_pretrained()
    results = []
    for obj in heldout_objects(args.mesh_dir):
        for seed in args.seeds:
            start = time.perf_counter()
            result = pipeline.generate(args.prompt.format(noun=obj.noun), str(obj.path), seed=seed)
            best = next(c for c in result.candidates if c.chosen)
            plausible = best.report.plausible
            results.append((plausible, plausible and best.follows_text))
            print(f"{obj.name} seed {seed}: {best.report.verdict}; {best.compliance.interaction} "
                  f"{'followed' if best.follows_text else 'not followed'}: {best.compliance.reason} "
                  f"({time.perf_counter() - start:.1f} s)", flush=True)
    print(f"plausible {sum(p for p, _ in results)} / {len(results)}, plausible and following the text "
          f"{sum(f for _, f in results)} / {len(results)}")


if __name__ == "__main__":
    main()
