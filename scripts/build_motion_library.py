"""Build the shipped motion library (motion source (b)) from a built dataset, or extend one.

.venv/bin/python scripts/build_motion_library.py --data DIR --num 400 \
    --out genhoi_core/weights/motion_library.npz

A type the dataset does not hold (one kept out of random draws, ``InteractionType.in_training``)
is added to an existing library with motions the generator makes for it by name, on the seen
split's objects; the library's other motions stay as they are:

.venv/bin/python scripts/build_motion_library.py --base genhoi_core/weights/motion_library.npz \
    --add-type tip_over --add-count 40 --out genhoi_core/weights/motion_library.npz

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
_ADD_SPLIT = "seen"  # the split whose objects the added motions are made for (the training objects)
_MAX_SEED_TRIES = 4  # seeds tried per wanted motion before giving up (some seeds realise no attempt)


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
    parser.add_argument("--data", help="dataset directory (genhoi data build)")
    parser.add_argument("--num", type=int, default=120, help="motions to keep (the first NUM sequences of --data)")
    parser.add_argument("--base", help="an existing library to extend (instead of --data)")
    parser.add_argument("--add-type", help="interaction type whose generated motions are added")
    parser.add_argument("--add-count", type=int, default=40, help="motions of --add-type to add")
    parser.add_argument("--add-seed", type=int, default=0, help="first generator seed of the added motions")
    parser.add_argument("--out", required=True, help="output .npz")
    args = parser.parse_args()
    if (args.data is None) == (args.base is None):
        parser.error("give exactly one of --data and --base")
    encoder = make_text_encoder("minilm")
    if args.data is not None:
        store = HOIStore(args.data)
        sequences = [_with_foot_contact(store.sequence(i)) for i in range(min(args.num, len(store)))]
        library = MotionLibrary.from_sequences(sequences, encoder)
    else:
        library = MotionLibrary.load(args.base)
    if args.add_type is not None:
        from genhoi_core.data.generator import sequences_of_type

        seeds = range(args.add_seed, args.add_seed + _MAX_SEED_TRIES * args.add_count)
        added = [seq for _, seq in sequences_of_type(args.add_type, _ADD_SPLIT, seeds, args.add_count)]
        library = library.extended(MotionLibrary.from_sequences(added, encoder))
    library.save(args.out)
    kicks = int((library.foot_contacts[:, 0] >= 0).sum())
    print(f"{len(library)} motions ({kicks} kicks with their foot), {len(library.texts)} texts -> {args.out}")


if __name__ == "__main__":
    main()
