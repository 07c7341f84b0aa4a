"""How often retrieval's candidates use the other hand than the prompt names, and how little MiniLM sees it.

.venv/bin/python scripts/side_report.py --run OUT/plausibility.json --data-dir DATA
.venv/bin/python scripts/side_report.py --encoder-gap "carry the lamp in your left hand"

``--run``: for every prompt of a ``genhoi eval plausibility`` run (its ``plausibility.json``) that names a
hand (``genhoi_core.text.sides``), the shipped library's candidates as default ``genhoi generate`` takes
them, without the side (``hand=None``, retrieval before 2026-12-23) and with it; prints how many use
the other hand. ``--data-dir``: the run's ``--data-dir`` (its test splits hold the objects).
``--encoder-gap TEXT``: the best cosine similarity of TEXT to the left-hand and to the right-hand
paraphrases of the one-hand types (``TextClassifier``'s prototypes, MiniLM).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from genhoi_core.data.store import HOIStore
from genhoi_core.data.types import get_type
from genhoi_core.data.types.base import GENERIC_NOUNS
from genhoi_core.geometry.rest_pose import rest_geometry
from genhoi_core.motion_library import object_size
from genhoi_core.pipeline import _moved_by_hands, GenHOIPipeline
from genhoi_core.text.sides import named_side, SIDES

_ONE_HAND_TYPES = ("carry_one_hand", "drag_one_hand", "pick_place")


def _normalised(encoder, texts) -> np.ndarray:
    emb = encoder.encode(list(texts)).detach().numpy().astype(np.float64)
    return emb / np.linalg.norm(emb, axis=1, keepdims=True)


def encoder_gap(pipeline, text: str) -> None:
    query = _normalised(pipeline.text_encoder, [text])[0]
    for name in _ONE_HAND_TYPES:
        kind = get_type(name)
        best = {}
        for side in SIDES:
            texts = [t for params in kind.prototypes if params.get("hand") == side
                     for noun in GENERIC_NOUNS for t in kind.texts(noun, noun, params)]
            best[side] = float((_normalised(pipeline.text_encoder, texts) @ query).max())
        gap = best["left"] - best["right"]
        print(f"{name}: left {best['left']:.3f}, right {best['right']:.3f}, left - right {gap:+.3f}")


def run_report(pipeline, run: Path, data_dir: Path) -> None:
    library = pipeline.motion_library
    rows = json.loads(run.read_text())["rows"]
    prompts = wrong_before = wrong_now = 0

    def used(seq):  # the hand the motion's own texts name
        return library.hand_side(seq.metadata["library_index"])

    for row in rows:
        side = named_side(row["text"], "hand")
        split = data_dir / f"test_{row['set']}"
        if side is None or not split.exists():
            continue
        mesh = HOIStore(split).mesh(row["object"]).canonicalised()[0]
        emb = pipeline.text_encoder.encode([row["text"]])[0]
        kind = pipeline.text_interaction(row["text"])
        options = {"num_frames": 120, "count": 4, "interaction": kind, "by_height": _moved_by_hands(kind),
                   "size": object_size(mesh, rest_geometry(mesh).tilt)}
        before = library.retrieve(emb, **options)
        now = library.retrieve(emb, hand=side, **options)
        wrong_before += sum(used(s) not in (None, side) for s in before)
        wrong_now += sum(used(s) not in (None, side) and not s.metadata["retrieval_mirrored"] for s in now)
        prompts += 1
    print(f"{prompts} prompts naming a hand, {4 * prompts} candidates: the other hand's motion in "
          f"{wrong_before} without the side, {wrong_now} with it (unmirrored)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, help="plausibility.json of a genhoi eval plausibility run")
    parser.add_argument("--data-dir", type=Path, help="that run's --data-dir")
    parser.add_argument("--encoder-gap", metavar="TEXT", help="a prompt to compare with the paraphrases")
    args = parser.parse_args()
    if not (args.encoder_gap or (args.run and args.data_dir)):
        parser.error("give --run and --data-dir, or --encoder-gap TEXT")
    pipeline = GenHOIPipeline.from_pretrained()
    if args.encoder_gap:
        encoder_gap(pipeline, args.encoder_gap)
    if args.run:
        run_report(pipeline, args.run, args.data_dir)


if __name__ == "__main__":
    main()
