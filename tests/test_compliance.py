"""Text compliance (metrics/compliance.py), the symmetry group and the symmetry-aware O_obj."""

import dataclasses

import numpy as np
import pytest

from genhoi_core.data import INTERACTIONS, generate_sequence, get_object, get_type
from genhoi_core.errors import GenHOIError
from genhoi_core.metrics import compliance as C
from genhoi_core.metrics.motion import object_rotation_error, object_rotation_error_symmetric
from genhoi_core.metrics.symmetry import symmetry_group

# one ground-truth sequence per type: (seed, split); unseen and cross-dataset objects included
_GT = {name: (300 + k, ("seen", "unseen", "cross_dataset")[k % 3]) for k, name in enumerate(INTERACTIONS)}


@pytest.fixture(scope="module")
def ground_truth():
    return {name: generate_sequence(seed, interaction=name, split=split) for name, (seed, split) in _GT.items()}


@pytest.fixture(scope="module")
def classifier():
    from genhoi_core.text.encoders import make_text_encoder

    return C.TextClassifier(make_text_encoder("minilm"))


def _replace(seq, **arrays):
    return dataclasses.replace(seq, **arrays)


def test_every_type_passes_its_rule_on_ground_truth(ground_truth):
    for name, seq in ground_truth.items():
        check = get_type(name).compliance(seq)
        assert check.passed, (name, seq.metadata["object_name"], check.reason)


def test_a_still_object_fails_every_rule_that_needs_motion(ground_truth):
    for name, seq in ground_truth.items():
        still = _replace(seq, object_pos=np.repeat(seq.object_pos[:1], seq.num_frames, 0),
                         object_rot=np.repeat(seq.object_rot[:1], seq.num_frames, 0))
        check = get_type(name).compliance(still)
        assert not check.passed, (name, check.reason)


def test_rules_measure_the_right_quantity(ground_truth):
    lift = ground_truth["lift_put_down"]
    assert "lowest point rose" in C.lifted()(lift).reason
    # never put down: the object stays up after the peak -> "ends on the floor" fails
    peak = int(np.argmax(C.lowest_point(lift)))
    held = _replace(lift, object_pos=np.concatenate([lift.object_pos[:peak + 1],
                                                     np.repeat(lift.object_pos[peak:peak + 1],
                                                               lift.num_frames - peak - 1, 0)]))
    assert C.lifted()(held).passed and not C.ends_on_floor()(held).passed
    # a push played backwards moves toward the person: push fails, the pull direction passes
    push = ground_truth["push"]
    back = _replace(push, object_pos=push.object_pos[::-1].copy(), root_pos=push.root_pos[::-1].copy())
    assert C.moved_away_from_body()(push).passed and not C.moved_away_from_body()(back).passed
    # rotate: a turn of 20 degrees is not enough
    rot = ground_truth["rotate"]
    yaw = np.radians(20.0) * np.linspace(0, 1, rot.num_frames)
    rz = np.stack([np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]]) for a in yaw])
    small = _replace(rot, object_rot=np.einsum("tij,jk->tik", rz, rot.object_rot[0]).astype(np.float32))
    assert not C.turned()(small).passed and "20 deg" in C.turned()(small).reason


def test_text_type_comes_from_the_encoder(classifier, ground_truth):
    for name, seq in ground_truth.items():
        assert classifier.classify(seq.metadata["texts"]) == [name] * len(seq.metadata["texts"]), name
    # phrasings in no template and no phrase, nouns in no prototype: 9 of these 13 are right (docs/data.md)
    free = [("Could you spin the crate around a bit while it stays on the ground?", "rotate"),
            ("give the wardrobe a good shove so it slides off", "push"),
            ("drag the bench over to where you are", "pull"),
            ("hoist the chest off the ground, then lower it again", "lift_put_down"),
            ("walk across the room holding the bin", "lift_carry"),
            ("use your left hand to move the mug a bit to the left", "pick_place"),
            ("turn the barrel around", "rotate"), ("tug the cart backwards", "pull"),
            ("lug the crate along with you", "lift_carry"), ("raise the crate high over your head", "lift_overhead"),
            ("knock the bin over", "tip_over"), ("carry the bag in one hand", "carry_one_hand"),
            ("walk along pulling the chair beside you with one hand", "drag_one_hand")]
    right = sum(p == t for p, (_, t) in zip(classifier.classify([q for q, _ in free]), free))
    assert right >= 8, right
    result = C.text_compliance(ground_truth["push"], classifier=classifier)
    assert result.interaction == "push" and result.passed


def test_the_second_reading_keeps_the_noun_from_deciding(classifier):
    """A lamp is tall, so "lift the lamp" reads as an overhead lift as written; read a second time
    with the noun as "object" and averaged, the action decides. Only the first noun phrase goes:
    "on the table" is what a placement at height is about."""
    assert C.first_noun_as_object("Lift the lamp with both hands and put it back down.") == \
        "Lift the object with both hands and put it back down."
    assert C.first_noun_as_object("put the trash can on the table") == "put the object on the table"
    assert C.first_noun_as_object("hoist the crate up above your head") == "hoist the object up above your head"
    assert C.first_noun_as_object("kick it") == "kick it"
    text = "Lift the lamp with both hands and put it back down."
    assert C.TextClassifier(classifier.encoder, second_reading=False).classify([text]) == ["lift_overhead"]
    assert classifier.classify([text]) == ["lift_put_down"]


def test_text_compliance_needs_a_type_or_a_classifier(ground_truth):
    with pytest.raises(GenHOIError, match="TextClassifier"):
        C.text_compliance(ground_truth["push"])
    with pytest.raises(GenHOIError, match="unknown interaction"):
        C.text_compliance(ground_truth["push"], interaction="juggle")


@pytest.mark.parametrize("name, size, turn_deg", [("box_00", 4, 180.0), ("chair_00", 1, None),
                                                   ("cylinder_00", 72, 90.0), ("stool_01", 4, 90.0)])
def test_symmetry_group_of_library_objects(name, size, turn_deg):
    group = symmetry_group(get_object(name).mesh)
    assert group.shape == (size, 3, 3) and np.allclose(group[0], np.eye(3))
    assert np.allclose(np.einsum("gij,gkj->gik", group, group), np.eye(3), atol=1e-9)  # rotations
    if turn_deg is not None:
        a = np.radians(turn_deg)
        rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
        assert np.any(np.all(np.isclose(group, rz, atol=1e-9), axis=(1, 2)))


def test_symmetric_o_obj():
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    gt = Rotation.random(30, random_state=1).as_matrix()
    group = symmetry_group(get_object("box_00").mesh)
    flipped = np.einsum("tij,jk->tik", gt, group[1])  # the same pose of a symmetric box
    assert object_rotation_error(flipped, gt) > 1.9  # a 180 degree turn: 2*sqrt(2)
    assert object_rotation_error_symmetric(flipped, gt, group) == pytest.approx(0.0, abs=1e-9)
    pred = Rotation.random(30, random_state=2).as_matrix()
    assert object_rotation_error_symmetric(pred, gt, np.eye(3)[None]) == pytest.approx(
        object_rotation_error(pred, gt), abs=1e-12)
    assert object_rotation_error_symmetric(pred, gt, group) <= object_rotation_error(pred, gt)
    with pytest.raises(GenHOIError, match="symmetry group"):
        object_rotation_error_symmetric(pred, gt, rng.normal(size=(3, 3)))


@pytest.mark.parametrize("name, floor", [("box_00", 2 * np.sqrt(2) / 2), ("chair_00", 0.0),
                                         ("cylinder_00", (2 + 2 * np.sqrt(2) + 2) / 4), ("stool_01", 1.7071)])
def test_quarter_turn_floor_of_library_objects(name, floor):
    from genhoi_core.metrics.symmetry import quarter_turn_floor

    assert quarter_turn_floor(symmetry_group(get_object(name).mesh)) == pytest.approx(floor, abs=1e-4)


def test_quarter_turn_floor_is_what_guessing_one_of_the_equivalent_sides_scores():
    from genhoi_core.metrics.symmetry import quarter_turn_floor

    group = symmetry_group(get_object("box_00").mesh)  # 180 degrees about z: two sides look alike
    gt = np.stack([np.eye(3), group[[np.allclose(g, np.diag([-1.0, -1, 1])) for g in group].index(True)]])
    guess = np.eye(3)[None].repeat(2, 0)  # always the first side: right half the time
    assert object_rotation_error(guess, gt) == pytest.approx(quarter_turn_floor(group), abs=1e-9)


def test_the_side_a_text_names_is_read_from_its_words():
    from genhoi_core.text.sides import named_side

    assert named_side("Drag the bin beside you with your right hand, bearing left.", "hand") == "right"
    assert named_side("With one hand (left), pick the box up and set it down to your right.", "hand") == "left"
    assert named_side("carry it right-handed", "hand") == "right"
    assert named_side("Pick it up and place it to your left.", "hand") is None  # a direction, not a hand
    assert named_side("move it from the left hand to the right hand", "hand") is None  # both: none
    assert named_side("kick it with your LEFT foot", "foot") == "left"
    assert named_side("kick it with your left foot", "hand") is None
    with pytest.raises(GenHOIError, match="limb must be one of"):
        named_side("left knee", "knee")


def test_a_one_hand_rule_fails_the_other_hand_than_the_text_names(ground_truth):
    """carry_one_hand / drag_one_hand / pick_place / kick: done with the side the text names passes; the
    same sequence with the text naming the other side fails, and names both sides in its reason."""
    for name, limb in (("carry_one_hand", "hand"), ("drag_one_hand", "hand"), ("pick_place", "hand"),
                       ("kick", "foot")):
        seq = ground_truth[name]
        own = next(s for s in ("left", "right") if f"{s} {limb}" in seq.text)
        other = {"left": "right", "right": "left"}[own]
        assert get_type(name).compliance(seq).passed, name
        swapped = _replace(seq, text=seq.text.replace(f"{own} {limb}", f"{other} {limb}"))
        check = get_type(name).compliance(swapped)
        assert not check.passed and f"the text names the {other}" in check.reason, (name, check.reason)
        unnamed = _replace(seq, text=f"Do it with one {limb}.")
        assert get_type(name).compliance(unnamed).passed, name
