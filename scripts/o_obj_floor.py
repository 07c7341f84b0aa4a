"""The O_obj that no predictor can beat on a split: the objects' indistinguishable quarter turns.

.venv/bin/python scripts/o_obj_floor.py --data-dir DIR [--count 32]

DIR holds the test splits as ``genhoi eval --data-dir DIR`` writes them (``test_seen``,
``test_unseen``, ``test_cross_dataset``). For each of the first COUNT sequences of each split it
finds the object's symmetry group (``genhoi_core.metrics.symmetry``), the quarter turns about the
vertical in it, and their floor (``quarter_turn_floor``): the generator draws the object's yaw
from the approach sides, and sides that look alike are equally likely, so the best any stage 1
can do is to pick one. It also checks the premise, that the ground-truth rotations are turns
about the vertical (the largest tilt of any frame), and prints the floor per split with the
number of objects with 1, 2 and 4 indistinguishable sides.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np

from genhoi_core.data.store import HOIStore
from genhoi_core.metrics.symmetry import quarter_turn_floor, quarter_turns, symmetry_group

SPLITS = ("test_seen", "test_unseen", "test_cross_dataset")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data-dir", required=True, help="the folder with the test_* splits")
    parser.add_argument("--count", type=int, default=32, help="the first COUNT sequences of each split")
    args = parser.parse_args()
    for split in SPLITS:
        store = HOIStore(Path(args.data_dir) / split)
        floors, sides, tilt_deg = [], Counter(), 0.0
        for i in range(min(args.count, len(store))):
            seq = store.sequence(i)
            group = symmetry_group(seq.object_mesh)
            floors.append(quarter_turn_floor(group))
            sides[len(quarter_turns(group))] += 1
            cos_tilt = np.clip(seq.object_rot[:, 2, 2].astype(np.float64), -1.0, 1.0)
            tilt_deg = max(tilt_deg, float(np.degrees(np.arccos(cos_tilt)).max()))
        counts = ", ".join(f"{n} side{'s' if n > 1 else ''}: {sides[n]}" for n in (1, 2, 4))
        print(f"{split}: O_obj floor {np.mean(floors):.2f} over {len(floors)} sequences ({counts}); "
              f"largest ground-truth tilt {tilt_deg:.1f} deg")


if __name__ == "__main__":
    main()
