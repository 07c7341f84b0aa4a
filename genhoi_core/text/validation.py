"""Validation of text commands before they reach an encoder."""

from __future__ import annotations

import unicodedata

from genhoi_core.errors import GenHOIError

MAX_TEXT_CHARS = 1000  # characters; MiniLM reads 256 tokens, so longer text is a client bug


class TextError(GenHOIError):
    """A text command that is not a non-empty, printable, bounded string."""


def validate_text(text) -> str:
    """Return the command with runs of whitespace folded, or raise TextError."""
    if not isinstance(text, str):
        raise TextError(f"text must be a str, got {type(text).__name__}")
    controls = sorted({f"U+{ord(c):04X}" for c in text
                       if unicodedata.category(c) in ("Cc", "Cf") and c not in "\t\n\r"})
    if controls:
        raise TextError(f"text contains control characters {', '.join(controls[:5])}")
    folded = " ".join(text.split())
    if not folded:
        raise TextError("text is empty; describe the interaction, e.g. 'lift the box and put it down'")
    if len(folded) > MAX_TEXT_CHARS:
        raise TextError(f"text has {len(folded)} characters; the limit is {MAX_TEXT_CHARS}")
    return folded
