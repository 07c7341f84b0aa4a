"""The paper's w/o CA ablation: ContactDM without the contact-aware encoder, with keyframe poses."""

import torch

from genhoi_core import representation as rep
from genhoi_core.models.contactdm import ContactDM, ContactDMConfig
from genhoi_core.training.contactdm import apply_variant


def test_wo_ca_keyframes_uses_keyframe_poses_and_no_contact_encoder():
    config = apply_variant(ContactDMConfig.small(d_model=32, num_layers=1, num_heads=2), "wo_ca_keyframes")
    assert not config.contact_aware and config.keyframe_poses
    torch.manual_seed(0)
    model = ContactDM(config).eval()
    assert not any(name.startswith("contact_encoder") for name, _ in model.named_parameters())
    keyframes = torch.tensor([rep.keyframe_indices(rep.WINDOW_FRAMES, config.num_keyframes)])
    x0 = torch.randn(1, rep.WINDOW_FRAMES, rep.FEATURE_DIM)
    cond = model.encode_conditions(text_emb=torch.randn(1, config.text_dim), bps=torch.randn(1, config.bps_points * 3),
                                   keyframes=keyframes, keyframe_x0=x0)
    assert "contact" not in cond and cond["pose"].shape == (1, rep.WINDOW_FRAMES, cond["pose"].shape[-1])
    x_t = torch.randn(1, rep.WINDOW_FRAMES, rep.FEATURE_DIM)
    out = model(x_t, torch.tensor([500]), cond)
    assert out.shape == (1, rep.WINDOW_FRAMES, rep.FEATURE_DIM)
    # the keyframe poses reach the output: without them, another prediction
    no_pose = dict(cond, pose=torch.zeros_like(cond["pose"]))
    assert not torch.allclose(model(x_t, torch.tensor([500]), no_pose), out)
