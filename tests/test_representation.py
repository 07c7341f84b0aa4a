import numpy as np
import pytest
import torch

from genhoi_core import representation as rep
from genhoi_core import rotations, skeleton
from genhoi_core.sequence import HOISequence


def turning_sequence(num_frames=120, yaw=0.7, start=(1.5, -2.0)):
    local = np.tile(np.eye(3), (num_frames, 22, 1, 1))
    heading = yaw + np.linspace(0, 0.5, num_frames)
    local[:, 0] = rotations.axis_angle_to_matrix(np.stack([np.zeros_like(heading)] * 2 + [heading], -1))
    root = np.zeros((num_frames, 3))
    root[:, 0] = start[0] + np.linspace(0, 1, num_frames)
    root[:, 1] = start[1]
    root[:, 2] = skeleton.standing_root_height()
    contacts = np.zeros((num_frames, 4))
    contacts[30:90, :2] = 1.0
    return HOISequence.from_local_rotations(
        root_pos=root, local_rot=local, object_pos=root + [0.4, 0.0, -0.2],
        object_rot=local[:, 0], contacts=contacts)


def test_keyframes_match_public_code():
    assert list(rep.keyframe_indices(120, 5)) == [20, 40, 60, 80, 100]
    assert list(rep.keyframe_indices(120, 1)) == [60]
    assert list(rep.keyframe_indices(120, 3)) == [20, 60, 100]
    assert len(rep.keyframe_indices(120, 8)) == 8


def test_canonical_frame_starts_at_origin_facing_x():
    seq = turning_sequence()
    features = rep.sequence_to_features(seq)
    assert features.shape == (120, rep.FEATURE_DIM)
    pelvis = features[0, rep.JOINTS].reshape(24, 3)[0]
    assert np.allclose(pelvis[:2], 0, atol=1e-5)
    assert pelvis[2] == pytest.approx(skeleton.standing_root_height(), abs=1e-5)
    root_rot = rotations.rot6d_to_matrix(features[0, rep.ROT6D].reshape(22, 6)[0].astype(np.float64))
    assert np.allclose(root_rot, np.eye(3), atol=1e-5)


def test_features_round_trip_to_world():
    seq = turning_sequence()
    frame = rep.CanonicalFrame.of_sequence(seq)
    back = rep.features_to_sequence(rep.sequence_to_features(seq, frame), frame)
    for name in ("joints", "root_pos", "object_pos", "object_rot", "contacts"):
        assert np.allclose(getattr(back, name), getattr(seq, name), atol=1e-5), name
    refk = rep.features_to_sequence(rep.sequence_to_features(seq, frame), frame, joints_from_fk=True)
    assert np.allclose(refk.joints, seq.joints, atol=1e-5)


def test_normalizer_round_trip_keeps_contacts_raw():
    x = torch.randn(4, 120, rep.FEATURE_DIM) * 3 + 1
    norm = rep.FeatureNormalizer.fit(x)
    assert torch.allclose(norm.denormalize(norm.normalize(x)), x, atol=1e-5)
    assert torch.all(norm.std[rep.CONTACTS] == 1) and torch.all(norm.mean[rep.CONTACTS] == 0)
    again = rep.FeatureNormalizer.from_state_dict(norm.state_dict())
    assert torch.equal(again.mean, norm.mean)


def test_a_fine_tuning_normaliser_is_widened_only_where_its_data_never_moved():
    """An object's tilt is constant in upright-only data (std at the floor); a tipped object's tilt
    must not be divided by 1e-3 when a checkpoint trained on such data is fine-tuned."""
    from genhoi_core.representation import CONTACTS, FEATURE_DIM, FeatureNormalizer

    old_data = torch.randn(500, FEATURE_DIM)
    old_data[:, 211] = 0.0  # never moved
    old_data[:, CONTACTS] = 0.0
    old = FeatureNormalizer.fit(old_data)
    new_data = torch.randn(500, FEATURE_DIM) * 2.0
    widened, channels = old.widened_to(FeatureNormalizer.fit(new_data))
    assert channels == [211]
    assert widened.std[211] == pytest.approx(float(new_data[:, 211].std()), rel=1e-4)
    assert torch.equal(widened.std[:211], old.std[:211]) and torch.equal(widened.mean[:211], old.mean[:211])
    assert torch.equal(widened.std[CONTACTS], torch.ones_like(widened.std[CONTACTS]))
    assert old.std[211] == pytest.approx(1e-3)  # the original is not changed
