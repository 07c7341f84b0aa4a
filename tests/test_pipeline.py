"""The pipeline with freshly initialised (untrained) networks: plumbing, not quality."""

import time

import numpy as np
import pytest
import torch
import trimesh

from genhoi_core.errors import GenHOIError
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.models.anchornet import AnchorNet, AnchorNetConfig
from genhoi_core.models.contactdm import ContactDM, ContactDMConfig
from genhoi_core.models.guidance import GuidanceConfig
from genhoi_core.pipeline import WINDOW_OVERLAP, GenerationCancelled, GenHOIPipeline, OptionsError, SamplerOptions
from genhoi_core.representation import FEATURE_DIM, FeatureNormalizer
from genhoi_core.text.validation import TextError


@pytest.fixture(scope="module")
def pipeline():
    torch.manual_seed(0)
    norm = FeatureNormalizer(mean=torch.zeros(FEATURE_DIM), std=torch.ones(FEATURE_DIM))
    tiny = dict(d_model=32, num_layers=1, num_heads=2, contact_feature_dim=32)
    return GenHOIPipeline(anchornet=AnchorNet(AnchorNetConfig.small(feature_dim=32, hidden_dim=32)),
                          contactdm=ContactDM(ContactDMConfig.small(**tiny)), contactdm_normalizer=norm,
                          prior=ContactDM(ContactDMConfig.without_contact_awareness(**tiny)), prior_normalizer=norm)


@pytest.fixture(scope="module")
def box():
    return ObjectMesh.from_trimesh(trimesh.creation.box((0.4, 0.3, 0.3)), name="box")


FAST = SamplerOptions(steps=6, guidance=GuidanceConfig(last_steps=2, iterations=2))


def test_generate_shapes_metadata_and_stages(pipeline, box):
    stages = []
    result = pipeline.generate("lift the box", box, seed=3, sampler=FAST,
                               callback=lambda stage, step, total: stages.append(stage))
    seq = result.sequence
    assert seq.num_frames == 120 and seq.joints.shape == (120, 24, 3)
    assert result.keyframes == [20, 40, 60, 80, 100]
    assert result.keyframe_object_poses.shape == (5, 4, 4)
    assert seq.metadata["seed"] == 3 and seq.metadata["motion_source"] == "prior"
    assert seq.object_mesh.sha256 == box.canonicalised()[0].sha256
    assert {"validating", "motion_prior", "keyframes", "diffusion", "guidance", "packing"} <= set(stages)


def test_same_seed_same_output_other_seed_differs(pipeline, box):
    a = pipeline.generate("lift the box", box, seed=5, sampler=FAST).sequence
    b = pipeline.generate("lift the box", box, seed=5, sampler=FAST).sequence
    c = pipeline.generate("lift the box", box, seed=6, sampler=FAST).sequence
    assert np.array_equal(a.joints, b.joints) and np.array_equal(a.object_pos, b.object_pos)
    assert not np.allclose(a.joints, c.joints)


def test_long_sequences_are_stitched_windows(pipeline, box):
    result = pipeline.generate("lift the box", box, num_frames=200, seed=1, sampler=FAST)
    assert result.sequence.num_frames == 200
    assert result.sequence.metadata["windows"] == [0, 120 - WINDOW_OVERLAP]
    assert len(result.keyframes) == 10


def test_given_motion_is_followed_at_keyframes(pipeline, box):
    motion = pipeline.generate("walk", box, seed=2, sampler=FAST).sequence
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, :3, 3] = [1.0, 2.0, 0.15]
    result = pipeline.generate("lift the box", box, motion=motion, seed=2, sampler=FAST,
                               keyframe_object_poses=poses)
    assert result.motion_source == "given"
    assert np.allclose(result.keyframe_object_poses[:, :3, 3], [1.0, 2.0, 0.15])


def test_keyframe_imputation_puts_the_object_at_its_keyframe_poses(pipeline, box):
    # An untrained denoiser ignores its keyframe inputs; imputation must still pin them.
    motion = pipeline.generate("walk", box, seed=2, sampler=FAST).sequence
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, :3, 3] = motion.root_pos[[20, 40, 60, 80, 100]] + [0.4, 0.0, 0.0]
    no_guidance = SamplerOptions(steps=6, guidance=GuidanceConfig(enabled=False))
    # Stage 2's output (before the finishing stage re-derives the object from the contacts).
    pinned = pipeline.generate("lift the box", box, motion=motion, seed=2, sampler=no_guidance,
                               keyframe_object_poses=poses, candidates=1).raw_sequence
    assert np.allclose(pinned.object_pos[[20, 40, 60, 80, 100]], poses[:, :3, 3], atol=1e-3)
    assert np.allclose(pinned.object_rot[[20, 40, 60, 80, 100]], np.eye(3), atol=1e-3)
    free = pipeline.generate("lift the box", box, motion=motion, seed=2, keyframe_object_poses=poses, candidates=1,
                             sampler=SamplerOptions(steps=6, guidance=GuidanceConfig(enabled=False),
                                                    keyframe_imputation=False)).raw_sequence
    assert np.abs(free.object_pos[[20, 40, 60, 80, 100]] - poses[:, :3, 3]).max() > 0.05


@pytest.mark.parametrize("kwargs,error,message", [
    ({"text": ""}, TextError, "text is empty"),
    ({"num_frames": 0}, OptionsError, r"num_frames must be an integer in \[1, 1800\]"),
    ({"num_frames": 10**7}, OptionsError, "num_frames"),
    ({"motion": "not a sequence"}, GenHOIError, "motion must be an HOISequence"),
])
def test_bad_requests_are_refused(pipeline, box, kwargs, error, message):
    args = {"text": "lift the box", "seed": 0, "sampler": FAST, **kwargs}
    text = args.pop("text")
    with pytest.raises(error, match=message):
        pipeline.generate(text, box, **args)


def test_sampler_options_are_checked():
    with pytest.raises(OptionsError, match=r"sampler must be one of \('ddim', 'ddpm'\)"):
        SamplerOptions(name="euler")
    with pytest.raises(OptionsError, match=r"\[1, 1000\]"):
        SamplerOptions(steps=10**6)


def test_callback_cancels(pipeline, box):
    def cancel_in_diffusion(stage, step, total):
        return not (stage == "diffusion" and step == 2)

    with pytest.raises(GenerationCancelled, match="diffusion"):
        pipeline.generate("lift the box", box, seed=0, sampler=FAST, callback=cancel_in_diffusion)
    # The pipeline is still usable afterwards.
    assert pipeline.generate("lift the box", box, seed=0, sampler=FAST).sequence.num_frames == 120


def test_stage3_mesh_data_is_prepared_while_stages_1_2_run(pipeline):
    """A new mesh's finishing geometry and MuJoCo decomposition are computed in the background: both
    are in their caches before the diffusion ends, not only once stage 3 asks for them."""
    from genhoi_core.simulation import model as sim_model
    from genhoi_core.stages import finishing

    tub = trimesh.creation.annulus(r_min=0.12, r_max=0.17, height=0.23)  # concave: decomposed
    mesh = ObjectMesh.from_trimesh(tub, name="tub")
    key = mesh.canonicalised()[0].sha256
    seen = {}

    def ready():
        with sim_model._CACHE_LOCK:
            physics = any(k[0] == key for k in sim_model._PHYSICS_CACHE)
        return key in finishing._mesh_cache and physics

    def wait_in_diffusion(stage, step, total):
        if stage == "diffusion" and not seen:
            deadline = time.monotonic() + 60.0
            while not ready() and time.monotonic() < deadline:
                time.sleep(0.02)
            seen["ready"] = ready()
        return True

    pipeline.generate("lift the tub", mesh, seed=0, sampler=FAST, candidates=2, callback=wait_in_diffusion)
    assert seen == {"ready": True}
