"""Object-AnchorNet: shapes, the Kabsch pose it returns, and bad-input errors."""

import pytest
import torch

from genhoi_core.errors import GenHOIError
from genhoi_core.models.anchornet import AnchorNet, AnchorNetConfig


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return AnchorNet(AnchorNetConfig.small(feature_dim=32, hidden_dim=32)).eval()


def inputs(batch=2, human=3200, keypoints=200):
    gen = torch.Generator().manual_seed(1)
    return (torch.randn(batch, human, 3, generator=gen) * 0.4, torch.randn(batch, keypoints, 3, generator=gen) * 0.1,
            torch.randn(batch, 384, generator=gen), torch.randn(batch, 2, 3, generator=gen) * 0.3)


def test_outputs_are_a_rigid_pose_of_the_template(model):
    human, keypoints, text, hands = inputs()
    with torch.no_grad():
        out = model(human, keypoints, text, hands)
    assert out["keypoints"].shape == (2, 200, 3) and out["center"].shape == (2, 3)
    rot = out["rotation"]
    assert torch.allclose(rot @ rot.transpose(1, 2), torch.eye(3).expand(2, 3, 3), atol=1e-4)
    assert torch.allclose(torch.linalg.det(rot), torch.ones(2), atol=1e-4)


def test_centre_is_a_residual_from_the_hands(model):
    human, keypoints, text, hands = inputs()
    with torch.no_grad():
        a = model(human, keypoints, text, hands)["center"]
        b = model(human, keypoints, text, hands + torch.tensor([1.0, 0.0, 0.0]))["center"]
    assert torch.allclose(b - a, torch.tensor([1.0, 0.0, 0.0]).expand(2, 3), atol=1e-5)


@pytest.mark.parametrize("change,message", [
    (lambda h, k, t, hj: (h[:, :, :2], k, t, hj), r"human_points must be a \(B, N, 3\) tensor"),
    (lambda h, k, t, hj: (h.clone().index_fill_(1, torch.tensor([3]), float("nan")), k, t, hj), "human_points has NaN"),
    (lambda h, k, t, hj: (h, k[:, :0], t, hj), "object_keypoints is empty"),
    (lambda h, k, t, hj: (h, k, "lift the box", hj), "text_emb must be a"),
    (lambda h, k, t, hj: (h[:, :100], k, t, hj), "needs >= 3000 points"),
    (lambda h, k, t, hj: (h, k, t, hj[:, :1]), r"hand_joints must be a \(B, 2, 3\)"),
])
def test_bad_inputs_get_clear_errors(model, change, message):
    with pytest.raises(GenHOIError, match=message):
        model(*change(*inputs()))
