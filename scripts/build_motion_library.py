"""Build the shipped motion library (motion source (b)) from a built dataset.

.venv/bin/python scripts/build_motion_library.py --data DIR --num 400 \
    --out genhoi_core/weights/motion_library.npz

A kick's foot and contact frames are in the dataset's index since 2026-12-20. For
data built before, they are taken from the generator again (the record's seed and
split), and only if the regenerated motion is the stored one.
"""

from __future__ import annotations

import argparse

import numpy as np

from genhoi_core.data.store import HOIStore
from genhoi_core.errors import GenHOIError
from genhoi_core.motion_library import MotionLibrary
from genhoi_core.text import make_text_encoder

_SAME_MOTION_M = 1e-4  # m; a regenerated root path this close to the stored one is the same motion


def _with_foot_contact(seq):
    """``seq`` with the generator's ``foot_contact_interval`` when it is a kick that lacks it."""
    meta = seq.metadata
    if meta.get("interaction") != "kick" or "foot_contact_interval" in meta:
        return seq
    from genhoi_core.data.generator import generate_sequence

    again = generate_sequence(int(meta["seed"]), split=meta["split"])
    if np.abs(again.root_pos - seq.root_pos).max() > _SAME_MOTION_M:
        raise GenHOIError(f"seed {meta['seed']} no longer generates the stored kick (the generator changed "
                          f"since the data was built); rebuild the dataset")
    meta["foot_contact_interval"] = again.metadata["foot_contact_interval"]
    return seq


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, help="dataset directory (genhoi data build)")
    parser.add_argument("--num", type=int, default=120, help="motions to keep (the first NUM sequences)")
    parser.add_argument("--out", required=True, help="output .npz")
    args = parser.parse_args()
    store = HOIStore(args.data)
    sequences = [_with_foot_contact(store.sequence(i)) for i in range(min(args.num, len(store)))]
    library = MotionLibrary.from_sequences(sequences, make_text_encoder("minilm"))
    library.save(args.out)
    kicks = int((library.foot_contacts[:, 0] >= 0).sum())
    print(f"{len(library)} motions ({kicks} kicks with their foot), {len(library.texts)} texts -> {args.out}")


if __name__ == "__main__":
    main()
