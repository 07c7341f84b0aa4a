"""Text-motion feature extractor: FID, R-precision, features, training, shipped weights."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from genhoi_core.evaluation.text_motion import (DEFAULT_WEIGHTS, TextMotionConfig,
                                                frechet_distance, load_text_motion, motion_embeddings,
                                                motion_features, motion_metrics, r_precision, text_embeddings)

torch.set_num_threads(1)


def _unit(rng, n, d):
    x = rng.standard_normal((n, d))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_frechet_distance_of_a_set_with_itself_is_zero():
    a = np.random.default_rng(0).standard_normal((500, 8))
    assert abs(frechet_distance(a, a)) < 1e-8


def test_frechet_distance_of_shifted_gaussians_is_the_squared_mean_shift():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((2000, 6)) @ rng.standard_normal((6, 6))  # correlated, full rank
    shift = np.array([0.5, -1.0, 0.0, 2.0, 0.1, 0.0])
    assert frechet_distance(a, a + shift) == pytest.approx(float(shift @ shift), rel=1e-6)
    # independent samples of N(0, I) and N(shift, I): the same up to sampling noise
    b = rng.standard_normal((4000, 6)) + shift
    assert frechet_distance(rng.standard_normal((4000, 6)), b) == pytest.approx(float(shift @ shift), abs=0.1)


def test_frechet_distance_survives_fewer_samples_than_dimensions():
    a = np.random.default_rng(2).standard_normal((10, 32))  # singular covariances
    value = frechet_distance(a, a + 1.0)
    assert np.isfinite(value) and value == pytest.approx(32.0, abs=1e-2)


@pytest.mark.parametrize("n", [10, 32, 100])  # smaller than, equal to, not a multiple of the batch
def test_r_precision_is_one_for_identical_distinct_embeddings(n):
    emb = _unit(np.random.default_rng(n), n, 16)
    assert r_precision(emb, emb) == 1.0
    assert r_precision(emb, emb, top_k=1, seed=5) == 1.0


def test_r_precision_of_random_embeddings_is_chance_and_seeded():
    rng = np.random.default_rng(3)
    text, motion = _unit(rng, 3200, 16), _unit(rng, 3200, 16)
    value = r_precision(text, motion, seed=7)
    assert value == pytest.approx(3 / 32, abs=0.02)
    assert r_precision(text, motion, seed=7) == value
    small = [r_precision(t, m) for t, m in ((_unit(rng, 8, 16), _unit(rng, 8, 16)) for _ in range(300))]
    assert np.mean(small) == pytest.approx(3 / 8, abs=0.05)  # a set below 32 is ranked as a whole


def test_motion_features_ignore_start_position_and_heading_and_see_turns():
    t = np.arange(60) / 30.0
    yaw = 0.5 * t  # turning left (counter-clockwise about z) at 0.5 rad/s
    rest = np.random.default_rng(4).standard_normal((24, 3)) * 0.3
    rest[0] = 0.0
    rest[1], rest[2] = [0, 0.1, -0.1], [0, -0.1, -0.1]  # left hip at +y: facing +x
    rest[16], rest[17] = [0, 0.2, 0.4], [0, -0.2, 0.4]
    rot = np.stack([np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) for a in yaw])
    joints = rest @ rot.transpose(0, 2, 1) + np.array([0, 0, 0.9])
    feats = motion_features(joints, fps=30.0)
    assert feats.shape == (60, 67)
    np.testing.assert_allclose(feats[:, 66], 0.5, atol=1e-5)  # heading rate, rad/s
    np.testing.assert_allclose(feats[:, 63], 0.9, atol=1e-6)  # pelvis height, m
    np.testing.assert_allclose(feats[:, :63], feats[:1, :63].repeat(60, 0), atol=1e-5)  # same pose in heading frame
    world = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # another start heading and place
    np.testing.assert_allclose(motion_features(joints @ world.T + [3.0, -2.0, 0.0], fps=30.0), feats, atol=1e-5)


def test_tiny_training_lowers_the_loss_and_writes_a_loadable_checkpoint(data_dir, tmp_path):
    from genhoi_core.cli.train_textmotion import main
    from genhoi_core.data.store import HOIStore
    from genhoi_core.training.checkpoint import load_model

    config_path = tmp_path / "tiny.json"
    config_path.write_text(TextMotionConfig(hidden_dim=32, embed_dim=16, dropout=0.0).to_json())
    out = tmp_path / "run"
    assert main(["--data", str(data_dir), "--out", str(out), "--config", str(config_path), "--steps", "40",
                 "--batch-size", "6", "--lr", "3e-3", "--log-every", "1", "--threads", "1", "--no-progress"]) == 0
    losses = [json.loads(line)["loss"] for line in (out / "log.jsonl").read_text().splitlines()]
    assert len(losses) == 40 and np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])
    model, config, extras = load_model(out, kind="text_motion")
    assert config.embed_dim == 16 and extras["meta"]["command_line"].startswith("genhoi train textmotion")
    store = HOIStore(data_dir)
    emb = motion_embeddings(model, [store.sequence(i) for i in range(len(store))])
    assert emb.shape == (len(store), 16) and np.allclose(np.linalg.norm(emb, axis=1), 1.0, atol=1e-5)


def test_cli_help_says_what_it_trains_and_writes(capsys):
    import argparse

    from genhoi_core.cli.train_textmotion import add_parser

    parser = argparse.ArgumentParser(prog="genhoi train")
    add_parser(parser.add_subparsers(dest="kind"))
    with pytest.raises(SystemExit):
        parser.parse_args(["textmotion", "--help"])
    text = capsys.readouterr().out
    assert "R-precision" in text and "InfoNCE" in text and "model.safetensors" in text


def test_shipped_extractor_ranks_ground_truth_texts_far_above_chance(data_dir, monkeypatch):
    import genhoi_core.text
    from genhoi_core.data.store import HOIStore

    model = load_text_motion(DEFAULT_WEIGHTS)
    assert sum(p.numel() for p in model.parameters()) < 1_000_000  # "small": a few MB of weights
    store = HOIStore(data_dir)
    by_text = {}
    for seq in (store.sequence(i) for i in range(len(store))):  # one per description: duplicates would tie
        by_text.setdefault(seq.text, seq)
    texts, sequences = list(by_text), list(by_text.values())
    assert len(texts) >= 4
    encoder = genhoi_core.text.make_text_encoder("minilm")  # loaded once (seconds)
    monkeypatch.setattr(genhoi_core.text, "make_text_encoder", lambda name: encoder)
    metrics = motion_metrics(model, sequences, sequences, texts)  # strings: encoded with the model's encoder
    assert set(metrics) == {"fid", "r_precision_top3", "r_precision_top3_gt"}
    assert abs(metrics["fid"]) < 1e-3 and metrics["r_precision_top3"] == metrics["r_precision_top3_gt"]
    text_emb = encoder.encode(texts)
    text = text_embeddings(model, text_emb)
    top1 = r_precision(text, motion_embeddings(model, sequences), top_k=1)
    assert top1 >= 0.75, f"top-1 R-precision {top1} among {len(texts)} texts (chance {1 / len(texts):.2f})"
