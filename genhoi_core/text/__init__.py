"""Text handling: validation of commands and pluggable sentence encoders."""

from genhoi_core.text.encoders import (MiniLMTextEncoder, TextEncoder, available_text_encoders,
                                       make_text_encoder)
from genhoi_core.text.validation import MAX_TEXT_CHARS, validate_text

__all__ = ["MAX_TEXT_CHARS", "MiniLMTextEncoder", "TextEncoder", "available_text_encoders",
           "make_text_encoder", "validate_text"]
