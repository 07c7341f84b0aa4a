import os

import numpy as np
import pytest
import torch

from genhoi_core.text import MiniLMTextEncoder, MAX_TEXT_CHARS, make_text_encoder, validate_text
from genhoi_core.text.cache import EmbeddingCache
from genhoi_core.text.minilm import MAX_SEQ_TOKENS, MiniLM, model_dir
from genhoi_core.text.validation import TextError

_TEXTS = ["lift the box and put it down", "push the table forward", "a",
          "Carry the CHAIR to the left, then rotate it 90 degrees!", "lift " * 400]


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
    with pytest.raises(TextError, match="valid options are minilm, clip"):
        make_text_encoder("bert")


def test_minilm_embeds_offline_and_separates_actions(tmp_path, monkeypatch):
    monkeypatch.setenv("GENHOI_CACHE_DIR", str(tmp_path))
    encoder = make_text_encoder("minilm")
    emb = encoder.encode(["lift the box", "lift the box up", "push the table forward"])
    assert emb.shape == (3, 384)
    assert emb.norm(dim=1).sub(1).abs().max() < 1e-4
    same, different = float(emb[0] @ emb[1]), float(emb[0] @ emb[2])
    assert same > 0.8 and different < same - 0.2


def test_plain_torch_minilm_matches_sentence_transformers():
    """The fast path must give sentence-transformers' embeddings (batched with padding, one by one,
    and past the 256-token truncation)."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from sentence_transformers import SentenceTransformer

    reference = SentenceTransformer(str(model_dir()), device="cpu").encode(
        _TEXTS, convert_to_tensor=True, normalize_embeddings=True)
    model = MiniLM(model_dir())
    assert len(model.tokenizer.encode(_TEXTS[-1]).ids) == MAX_SEQ_TOKENS
    batched = model.encode(_TEXTS)
    single = torch.cat([model.encode([t]) for t in _TEXTS])
    assert batched.shape == (5, 384) and batched.dtype == torch.float32
    assert (batched - reference).abs().max() < 1e-5
    assert (single - reference).abs().max() < 1e-5


def test_repeated_prompt_comes_from_the_disk_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GENHOI_CACHE_DIR", str(tmp_path))
    first = MiniLMTextEncoder()
    emb = first.encode(["lift the box", "push the box"])
    assert first._model is not None
    folder = tmp_path / "text"
    assert folder.stat().st_mode & 0o777 == 0o700 and len(list(folder.glob("*.npy"))) == 2
    second = MiniLMTextEncoder()  # a new process would start like this
    again = second.encode(["push the box", "lift the box"])
    assert second._model is None  # answered from disk: the model was never loaded
    assert torch.equal(again, emb[[1, 0]])
    third = MiniLMTextEncoder(disk_cache=False)
    assert (third.encode(["lift the box"])[0] - emb[0]).abs().max() < 1e-6 and third._model is not None


def test_disk_cache_ignores_bad_entries_and_open_folders(tmp_path):
    cache = EmbeddingCache("test-encoder", dim=4, folder=tmp_path / "text")
    assert cache.enabled
    cache.put("lift", np.arange(4, dtype=np.float32))
    assert cache.get("lift").tolist() == [0.0, 1.0, 2.0, 3.0]
    assert cache.get("push") is None
    assert EmbeddingCache("other-encoder", dim=4, folder=tmp_path / "text").get("lift") is None
    (entry,) = (tmp_path / "text").glob("*.npy")
    np.save(entry, np.full(4, np.nan, np.float32))
    assert cache.get("lift") is None  # malformed: a miss, not an error
    entry.write_bytes(b"not numpy")
    assert cache.get("lift") is None
    shared = tmp_path / "shared"
    shared.mkdir(mode=0o755)
    shared.chmod(0o755)
    assert not EmbeddingCache("test-encoder", dim=4, folder=shared).enabled  # others could plant entries
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "text")
    assert not EmbeddingCache("test-encoder", dim=4, folder=link).enabled
