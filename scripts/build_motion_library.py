"""Build the shipped motion library (motion source (b)) from a built dataset.

.venv/bin/python scripts/build_motion_library.py --data DIR --num 120 \
    --out genhoi_core/weights/motion_library.npz
"""

from __future__ import annotations

import argparse

from genhoi_core.data.store import HOIStore
from genhoi_core.motion_library import MotionLibrary
from genhoi_core.text import make_text_encoder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, help="dataset directory (genhoi data build)")
    parser.add_argument("--num", type=int, default=120, help="motions to keep (the first NUM sequences)")
    parser.add_argument("--out", required=True, help="output .npz")
    args = parser.parse_args()
    store = HOIStore(args.data)
    sequences = [store.sequence(i) for i in range(min(args.num, len(store)))]
    library = MotionLibrary.from_sequences(sequences, make_text_encoder("minilm"))
    library.save(args.out)
    print(f"{len(library)} motions, {len(library.texts)} texts -> {args.out}")


if __name__ == "__main__":
    main()
