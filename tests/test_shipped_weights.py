"""The weights in genhoi_core/weights load by default and do what the docs claim."""

import numpy as np
import pytest
import torch

from genhoi_core import skeleton
from genhoi_core.data.generator import generate_sequence
from genhoi_core.data.types import TRAINING_INTERACTIONS
from genhoi_core.geometry.support import SupportBox
from genhoi_core.models.anchornet import AnchorNetConfig
from genhoi_core.pipeline import DEFAULT_WEIGHTS_DIR, GenHOIPipeline, SamplerOptions
from genhoi_core.training.checkpoint import load_model


@pytest.fixture(scope="module")
def pipeline():
    return GenHOIPipeline.from_pretrained()


def test_every_shipped_model_is_safetensors_with_its_config():
    for name in ("anchornet_small", "contactdm_small", "prior_small"):
        assert (DEFAULT_WEIGHTS_DIR / name / "model.safetensors").is_file()
        assert (DEFAULT_WEIGHTS_DIR / name / "config.json").is_file()
    assert not list(DEFAULT_WEIGHTS_DIR.rglob("*.pt")) and not list(DEFAULT_WEIGHTS_DIR.rglob("*.pkl"))
    _, config, _ = load_model(DEFAULT_WEIGHTS_DIR / "anchornet_small", kind="anchornet")
    assert config == AnchorNetConfig.small()


def test_default_pipeline_generates_a_valid_sequence(pipeline):
    result = pipeline.generate("lift the box and put it down",
                               DEFAULT_WEIGHTS_DIR.parent / "assets" / "objects" / "box.obj",
                               seed=0, sampler=SamplerOptions(steps=10))
    seq = result.sequence
    assert seq.num_frames == 120 and result.motion_source == "retrieval"  # the typed library is the default
    assert seq.metadata["retrieval"]["retrieved_interaction"] == "lift_put_down"
    # The body stands on the floor: the lowest toe stays near the floor on average.
    toes = seq.joints[:, [skeleton.LEFT_FOOT, skeleton.RIGHT_FOOT], 2].min(axis=1)
    assert abs(float(np.median(toes))) < 0.15


def test_anchornet_beats_the_mean_hand_baseline_on_unseen_objects(pipeline):
    errors_net, errors_hand = [], []
    # The shipped AnchorNet was trained on the first six interaction types only (its fine-tuned
    # successor was worse end to end, docs/training.md), so it is judged on those.
    trained_on = ("lift_put_down", "lift_carry", "push", "pull", "pick_place", "rotate")
    for seed, interaction in enumerate(trained_on):
        gt = generate_sequence(seed, split="unseen", interaction=interaction)
        keyframes = np.array([20, 40, 60, 80, 100])
        mesh, _ = gt.object_mesh.canonicalised()
        geometry = pipeline.geometry.get(mesh)
        text_emb = pipeline.text_encoder.encode([gt.text])
        from genhoi_core.body import BodySurface

        with torch.no_grad():
            poses = pipeline.keyframe_object_poses(gt, keyframes, geometry, text_emb,
                                                   BodySurface(offsets=gt.rest_offsets.astype(np.float64)))
        truth = gt.object_pos[keyframes]
        hands = gt.joints[keyframes][:, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]].mean(axis=1)
        errors_net.append(np.linalg.norm(poses[:, :3, 3] - truth, axis=1).mean())
        errors_hand.append(np.linalg.norm(hands - truth, axis=1).mean())
    assert np.mean(errors_net) < np.mean(errors_hand)


def test_motion_library_retrieves_by_text(pipeline):
    library = pipeline.motion_library
    # 400 of the training data, 40 tip-overs and 40 shelf placements made by name
    assert library is not None and len(library) == 480
    assert set(library.interactions) == set(TRAINING_INTERACTIONS) | {"tip_over", "place_at_height"}
    for query, word in (("push the table forward", "push"), ("pick up the ball with your right hand", "pick")):
        index, matched, score = library.nearest(pipeline.text_encoder.encode([query])[0])
        assert word in matched.lower() and score > 0.5
    # Typed retrieval: four different motions of the asked type, the best size match first.
    box = np.array([0.4, 0.4, 0.4])
    ranked = library.ranked(pipeline.text_encoder.encode(["kick the box"])[0], interaction="kick", size=box)
    assert len(ranked) >= 4 and all(library.interactions[i] == "kick" for i, _, _ in ranked)
    result = pipeline.generate("drag the chair backwards", DEFAULT_WEIGHTS_DIR.parent / "assets" / "objects" / "box.obj",
                               motion_source="retrieval", seed=0, sampler=SamplerOptions(steps=5))
    assert result.motion_source == "retrieval" and result.sequence.num_frames == 120


@pytest.mark.parametrize("text, seed, interaction", [
    # make demo: default generate (best of 4, DDIM-50 + guidance, finishing) on the shipped box, seed 0.
    ("lift the box and put it down", 0, "lift_put_down"),
    # Before stages/tipping.py no candidate turned the box at all (0 of 4 followed the text).
    ("tip the box over onto its side", 2, "tip_over"),
    # Before the support surface the object was never put up anywhere (no shelf in the scene).
    ("Put the box up on the shelf.", 0, "place_at_height"),
])
def test_the_shipped_box_result_is_plausible_and_does_what_the_text_says(pipeline, text, seed, interaction):
    result = pipeline.generate(text, DEFAULT_WEIGHTS_DIR.parent / "assets" / "objects" / "box.obj", seed=seed)
    assert result.report.plausible, result.report.reasons
    chosen = next(c for c in result.candidates if c.chosen)
    assert chosen.compliance.interaction == interaction and chosen.compliance.passed, chosen.compliance.reason
    support = SupportBox.of(result.sequence)
    assert (support is not None) == (interaction == "place_at_height")
    if support is not None:
        assert support.top_m == pytest.approx(0.4)  # m: the default height, the box on top of it
