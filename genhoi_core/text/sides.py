"""Which hand or foot a command names: "with your left hand", "right-handed", "one hand (left)".

The interaction type comes from the text encoder (``metrics.compliance.TextClassifier``), but
MiniLM does not tell the sides apart: against the one-hand types' paraphrases, "...with your
left hand..." and "...right hand..." differ by about 0.01 in cosine similarity, often the wrong
way round ("Pick up the suitcase with your left hand and place it in front of you" is nearer
the right-hand paraphrases). So the side is read from the words next to the limb's name.
"""

from __future__ import annotations

import re

from genhoi_core.errors import GenHOIError

SIDES = ("left", "right")
_LIMB_WORDS = {"hand": "hand|handed|arm", "foot": "foot|footed|leg"}


def _patterns(limb: str) -> tuple[re.Pattern, re.Pattern]:
    words = _LIMB_WORDS[limb]
    return (re.compile(rf"\b(left|right)[\s-]*(?:{words})\b", re.IGNORECASE),  # "left hand", "right-handed"
            re.compile(rf"\b(?:{words})\s*\(\s*(left|right)\s*\)", re.IGNORECASE))  # "one hand (left)"


_PATTERNS = {limb: _patterns(limb) for limb in _LIMB_WORDS}


def named_side(text: str, limb: str) -> str | None:
    """"left" or "right" when ``text`` names that side's ``limb`` ("hand" or "foot") and not the other's,
    else None ("with one hand", "place it to your right", or both sides named)."""
    if limb not in _PATTERNS:
        raise GenHOIError(f"limb must be one of {sorted(_PATTERNS)}, got {limb!r}")
    found = {m.group(1).lower() for pattern in _PATTERNS[limb] for m in pattern.finditer(text or "")}
    return found.pop() if len(found) == 1 else None
