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


def _loss_batch(rot, symmetries):
    human, keypoints, text, hands = inputs(batch=1, keypoints=300)
    return {"human_points": human, "object_keypoints": keypoints, "text_emb": text, "hand_joints": hands,
            "object_rot": rot, "object_pos": torch.tensor([[0.4, 0.0, 0.1]]),
            "object_symmetries": symmetries}


def test_keypoint_loss_is_the_same_for_every_symmetric_equivalent_of_the_ground_truth(model):
    half_turn = torch.diag(torch.tensor([-1.0, -1.0, 1.0]))  # 180 degrees about z: a box's symmetry
    group = torch.stack([torch.eye(3), half_turn, torch.eye(3)])[None]  # padded with an identity
    rot = torch.tensor([[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])

    def loss(rotation, symmetries):
        total, parts = model.loss(_loss_batch(rotation, symmetries), generator=torch.Generator().manual_seed(0))
        return float(total), parts["keypoints_m2"]

    same, turned = loss(rot, group), loss(rot @ half_turn, group)
    assert same[1] == pytest.approx(turned[1], rel=1e-6)
    plain, plain_turned = loss(rot, group[:, :1]), loss(rot @ half_turn, group[:, :1])
    assert plain_turned[1] != pytest.approx(plain[1], rel=1e-4)  # without the group the two differ
    assert same[1] == pytest.approx(min(plain[1], plain_turned[1]), rel=1e-6)


def test_fine_tuning_may_change_the_loss_but_not_the_network():
    base = AnchorNetConfig.small()
    assert base.same_network(AnchorNetConfig.small(symmetric_keypoint_loss=False, offset_loss_weight=10.0))
    assert not base.same_network(AnchorNetConfig.small(feature_dim=64))
