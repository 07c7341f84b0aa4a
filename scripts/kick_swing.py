"""Where a retrieved kick's swing goes, per candidate (docs/pipeline.md, finishing item 9).

.venv/bin/python scripts/kick_swing.py --text "kick the box across the room" --object MESH --seed 1

For each candidate of a default generation: how far the kicking foot joint travels over its contact
frames in the retrieved motion, in ContactDM's raw output and in the finished sequence; how far the
object travels; and the deepest body part in the finished sequence when the kicked object follows
MuJoCo with rigid contacts or with the check's own soft ones.
"""

from __future__ import annotations

import argparse

import numpy as np

from genhoi_core import skeleton
from genhoi_core.pipeline import GenHOIPipeline
from genhoi_core.simulation import check_plausibility
from genhoi_core.stages import finishing


def _travel_cm(seq, foot: int, c0: int, c1: int) -> float:
    joint = (skeleton.LEFT_FOOT, skeleton.RIGHT_FOOT)[foot]
    return 100.0 * float(np.linalg.norm(seq.joints[c1 - 1, joint, :2] - seq.joints[c0, joint, :2]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--text", required=True, help="a kick prompt")
    parser.add_argument("--object", required=True, help="object mesh file (metres)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the generation")
    args = parser.parse_args()
    pipeline = GenHOIPipeline.from_pretrained()
    calls = []  # (raw stage-2 sequence, finishing options) of every candidate, in batch order
    finish = finishing.finish

    def recording(seq, mesh=None, **options):
        calls.append((seq, options))
        return finish(seq, mesh, **options)

    finishing.finish = recording
    try:
        result = pipeline.generate(args.text, args.object, seed=args.seed)
    finally:
        finishing.finish = finish
    mesh = result.sequence.object_mesh
    for candidate, (raw, options) in zip(result.candidates, calls):
        motion, contact = options.get("kick_motion"), options.get("foot_contact")
        if contact is None:
            print(f"candidate {candidate.index}: the retrieved motion does not kick")
            continue
        foot, c0, c1 = contact
        depth = {rigid: check_plausibility(finish(raw, mesh, foot_contact=contact, kick_motion=motion,
                                                  rigid_contacts=rigid), mesh=mesh).max_penetration_cm
                 for rigid in (True, False)}
        print(f"candidate {candidate.index}: foot {('left', 'right')[foot]}, frames {c0}-{c1}; foot travel "
              f"{_travel_cm(motion, foot, c0, c1):.1f} cm retrieved, {_travel_cm(raw, foot, c0, c1):.1f} raw, "
              f"{_travel_cm(candidate.sequence, foot, c0, c1):.1f} returned; object travel "
              f"{100 * np.linalg.norm(np.ptp(candidate.sequence.object_pos[:, :2], axis=0)):.1f} cm; deepest part "
              f"{depth[True]:.1f} cm rigid, {depth[False]:.1f} cm soft contacts; {candidate.report.verdict}")


if __name__ == "__main__":
    main()
