import pytest

from genhoi_core.text import MAX_TEXT_CHARS, make_text_encoder, validate_text
from genhoi_core.text.validation import TextError


def test_validate_text_folds_whitespace():
    assert validate_text("  lift   the box\n") == "lift the box"


@pytest.mark.parametrize("text,message", [
    ("", "text is empty"),
    ("   \n\t ", "text is empty"),
    ("x" * (MAX_TEXT_CHARS + 1), f"limit is {MAX_TEXT_CHARS}"),
    ("lift\x00 the box", "control characters U\\+0000"),
    ("lift\x1b[31m", "control characters U\\+001B"),
    (None, "text must be a str, got NoneType"),
    (b"lift", "text must be a str, got bytes"),
])
def test_bad_text_is_refused(text, message):
    with pytest.raises(TextError, match=message):
        validate_text(text)


def test_unknown_encoder_names_valid_options():
    with pytest.raises(AssertionError, match="valid options are minilm, clip"):
        make_text_encoder("bert")


def test_minilm_embeds_offline_and_separates_actions():
    encoder = make_text_encoder("minilm")
    emb = encoder.encode(["lift the box", "lift the box up", "push the table forward"])
    assert emb.shape == (3, 384)
    assert emb.norm(dim=1).sub(1).abs().max() < 1e-4
    same, different = float(emb[0] @ emb[1]), float(emb[0] @ emb[2])
    assert same > 0.8 and different < same - 0.2
