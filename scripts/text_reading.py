"""How often the text encoder reads a prompt as the interaction type it was written for.

.venv/bin/python scripts/text_reading.py [--data DIR ...] [--first-reading-only]

Prompt sets: the held-out prompts of genhoi_core/evaluation/heldout.py and two more lists written
by the developers (below; the second was written before the classifier's second reading was added
and not used to tune it), each with six nouns; and, with --data, every text of each built dataset
(the generator's own phrasings). Prints the accuracy per set and the confusions.
"""

from __future__ import annotations

import argparse
import collections

from genhoi_core.data.store import HOIStore
from genhoi_core.evaluation.heldout import PROMPTS
from genhoi_core.metrics.compliance import TextClassifier
from genhoi_core.text import make_text_encoder

NOUNS = ("box", "lamp", "trash can", "bunny", "crate", "chair")
MORE_PROMPTS = {  # written 2026-12-20 after reading the classifier's mistakes on the held-out prompts
    "lift_put_down": ["raise the {noun} off the ground, then lower it again",
                      "lift the {noun} briefly and set it back where it was"],
    "lift_carry": ["pick the {noun} up and walk forward with it", "carry the {noun} over there in both arms"],
    "push": ["push the {noun} forward along the ground", "slide the {noun} away from you"],
    "pull": ["pull the {noun} toward you across the floor", "haul the {noun} back a bit"],
    "pick_place": ["pick up the {noun} and put it down somewhere else", "relocate the {noun} a little to the left"],
    "rotate": ["turn the {noun} around without lifting it", "twist the {noun} a quarter turn on the floor"],
    "lift_overhead": ["raise the {noun} over your head", "lift the {noun} high above you"],
    "carry_one_hand": ["carry the {noun} in one hand as you walk", "walk away with the {noun} in your left hand"],
    "drag_one_hand": ["drag the {noun} behind you using one hand",
                      "tow the {noun} along the ground with a single hand"],
    "kick": ["kick the {noun} away from you", "send the {noun} sliding with your foot"],
    "tip_over": ["tip the {noun} onto its side", "knock the {noun} over"],
    "place_at_height": ["put the {noun} up on the table", "place the {noun} on the shelf"],
}
UNTUNED_PROMPTS = {  # written 2026-12-20 before the second reading; never used to tune anything
    "lift_put_down": ["hold the {noun} up for a second and put it back", "lift the {noun} and place it down again"],
    "lift_carry": ["carry the {noun} a short distance", "take the {noun} in your arms and walk ahead"],
    "push": ["nudge the {noun} forward with your hands", "push the {noun} a metre across the room"],
    "pull": ["pull the {noun} closer to you", "drag the {noun} toward your body"],
    "pick_place": ["pick the {noun} up and set it down a step to the right",
                   "lift the {noun} and put it in a new spot"],
    "rotate": ["rotate the {noun} in place", "turn the {noun} to face the other way"],
    "lift_overhead": ["lift the {noun} over your head with both arms", "press the {noun} up overhead"],
    "carry_one_hand": ["hold the {noun} at your side in one hand and walk", "carry the {noun} single-handed"],
    "drag_one_hand": ["drag the {noun} across the floor with one hand",
                      "walk forward dragging the {noun} with your right hand"],
    "kick": ["kick the {noun}", "use your foot to kick the {noun} forward"],
    "tip_over": ["tip the {noun} over", "push the {noun} so it falls onto its side"],
    "place_at_height": ["lift the {noun} onto the table", "set the {noun} on top of the shelf"],
}


def _pairs(prompts: dict) -> list[tuple[str, str]]:
    return [(p.format(noun=n), kind) for kind, ps in prompts.items() for p in ([ps] if isinstance(ps, str) else ps)
            for n in NOUNS]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", nargs="*", default=[], help="built dataset directories (genhoi data build)")
    parser.add_argument("--first-reading-only", action="store_true",
                        help="read each text as written only (the classifier before its second reading)")
    args = parser.parse_args()
    classifier = TextClassifier(make_text_encoder("minilm"), second_reading=not args.first_reading_only)
    sets = {"held-out prompts": _pairs(PROMPTS), "more prompts": _pairs(MORE_PROMPTS),
            "untuned prompts": _pairs(UNTUNED_PROMPTS)}
    for directory in args.data:
        store = HOIStore(directory)
        sets[f"texts of {directory}"] = [(t, r.interaction) for r in store.records for t in r.texts]
    for name, pairs in sets.items():
        read = classifier.classify([t for t, _ in pairs])
        wrong = collections.Counter((kind, got) for (_, kind), got in zip(pairs, read) if got != kind)
        right = len(pairs) - sum(wrong.values())
        print(f"{name}: {right}/{len(pairs)} = {100 * right / len(pairs):.0f} % read as written for; "
              f"confused (written, read): {dict(wrong.most_common(6))}")


if __name__ == "__main__":
    main()
