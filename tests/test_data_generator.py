"""Physical rules of the procedural HOI generator, on a sample covering every interaction."""


import numpy as np
import pytest

from genhoi_core.data import INTERACTIONS, generate_sequence, physical_checks
from genhoi_core.sequence import HOISequence

# (interaction, seed, split): 2 per interaction, unseen and cross-dataset objects included.
SAMPLE = [(inter, seed, split) for k, inter in enumerate(INTERACTIONS)
          for seed, split in ((k, "seen"), (100 + k, ("unseen", "seen", "cross_dataset")[k % 3]))]
FS_THRESHOLD = 0.005  # m/frame, NeMF FS; see docs/data.md (measured ~1e-4 on this generator)


@pytest.fixture(scope="module")
def sample():
    out = []
    for inter, seed, split in SAMPLE:
        seq = generate_sequence(seed, interaction=inter, split=split)
        out.append((inter, seed, split, seq, physical_checks(seq, frame_stride=2)))
    return out


def test_sample_covers_every_interaction(sample):
    assert {s[3].metadata["interaction"] for s in sample} == set(INTERACTIONS)
    for inter, seed, split, seq, _ in sample:
        assert isinstance(seq, HOISequence) and seq.num_frames == 120 and seq.fps == 30.0
        assert seq.metadata["interaction"] == inter and seq.metadata["seed"] == seed
        assert seq.metadata["split"] == split
        assert seq.object_mesh is not None and seq.object_mesh_uri
        if inter == "kick":  # the foot drives the object, no hand touches it
            side, c0, c1 = seq.metadata["foot_contact_interval"]
            assert side in (0, 1) and 0 < c0 < c1 < seq.num_frames and seq.contacts[:, :2].max() == 0.0
            assert seq.contacts[c0:c1, 2 + side].max() == 0.0  # the kicking foot is off the floor
        else:
            assert seq.contacts[:, :2].max() == 1.0  # every other interaction has hand contact


def test_contact_hand_on_the_surface_and_no_penetration(sample):
    for inter, seed, split, seq, c in sample:
        if inter == "kick":  # no hand contact to measure (the foot's penetration is checked at generation)
            continue
        assert c["contact_dist_max"] <= 0.04, (inter, seed, c)  # within the 5 cm rule, with margin
        assert c["contact_dist_min"] >= 0.02, (inter, seed, c)  # the palm is not inside
        assert c["penetration_max"] < 0.01, (inter, seed, c)  # hand capsule min SDF > -1 cm


def test_contact_rule_with_the_mesh_sdf(sample):
    """The same contact figures from the ObjectMesh SDF (the metrics' SDF), on a few frames."""
    for inter, seed, split, seq, c in sample[:6]:
        held = np.nonzero(seq.contacts[:, 0] > 0.5)[0][::10]
        if len(held) == 0:
            continue
        R, p = seq.object_rot[held].astype(np.float64), seq.object_pos[held].astype(np.float64)
        local = np.einsum("tji,tj->ti", R, seq.joints[held, 22].astype(np.float64) - p)
        d = np.asarray(seq.object_mesh.signed_distance(local))
        assert np.all((d > 0.02) & (d < 0.045)), (inter, seed, d)


def test_reaching_low_squats_instead_of_folding(sample):
    """The head stays above the pelvis in every frame, and a squat keeps it well above in most
    sequences: before the planner's head-clearance cost, 65 of 100 seeds had the torso flat
    (head within 10 cm of the pelvis height) at some frame."""
    clearance = np.array([(seq.joints[:, 15, 2] - seq.joints[:, 0, 2]).min() for *_, seq, _ in sample])
    assert clearance.min() > 0.0
    assert np.mean(clearance >= 0.15) >= 0.8, np.round(clearance, 3)


def test_object_rests_on_the_floor_when_not_held(sample):
    for inter, seed, split, seq, c in sample:
        assert c["float_max"] < 0.01, (inter, seed, c)
        assert c["slide_max"] < 1e-4, (inter, seed, c)


def test_feet_planted_and_gait(sample):
    walking = 0
    for inter, seed, split, seq, c in sample:
        assert c["foot_sliding"] < FS_THRESHOLD, (inter, seed, c)
        feet = seq.contacts[:, 2:]
        assert feet.max(axis=1).min() == 1.0  # never both feet in the air (walking, no running)
        # a planted foot does not move
        for k, (ankle, toe) in enumerate(((7, 10), (8, 11))):
            planted = (feet[1:, k] > 0.5) & (feet[:-1, k] > 0.5)
            toe_step = np.linalg.norm(np.diff(seq.joints[:, toe, :2], axis=0), axis=-1)
            assert toe_step[planted].max(initial=0.0) < 0.003, (inter, seed)
        if (feet < 0.5).any():
            walking += 1
            swing_l, swing_r = feet[:, 0] < 0.5, feet[:, 1] < 0.5
            assert swing_l.any() and swing_r.any()  # alternating stance/swing
            assert seq.joints[swing_l, 7, 2].max() > 0.1  # the swing foot lifts
    assert walking >= 4


def test_joints_agree_with_rotations(sample):
    from genhoi_core import skeleton as sk

    for *_, seq, _ in sample[:4]:
        joints, _ = sk.forward_kinematics(seq.root_pos.astype(np.float64),
                                          seq.local_rot_matrices().astype(np.float64),
                                          seq.rest_offsets.astype(np.float64))
        assert np.abs(joints - seq.joints).max() < 1e-4
        # bone lengths are those of the body shape in every frame
        bones = np.linalg.norm(seq.joints[:, 1:] - seq.joints[:, list(sk.PARENTS[1:])], axis=-1)
        assert np.allclose(bones, np.linalg.norm(seq.rest_offsets[1:], axis=-1), atol=1e-4)


def test_reproducible_by_seed():
    a = generate_sequence(42, interaction="push")
    b = generate_sequence(42, interaction="push")
    for name in ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot", "contacts"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.metadata == b.metadata and a.text == b.text
    c = generate_sequence(43, interaction="push")
    assert not np.array_equal(a.joints, c.joints)


def test_texts_and_metadata():
    obj = "box_05"
    texts = {}
    for inter in ("lift_put_down", "lift_carry", "push", "pull", "rotate"):
        seq = generate_sequence(3, interaction=inter, obj=obj)
        md = seq.metadata
        assert len(md["texts"]) >= 3 and seq.text == md["texts"][0]
        assert len(set(md["texts"])) == len(md["texts"])
        assert md["object_name"] == obj and md["category"] == "box" and md["split"] == "seen"
        assert any(n in seq.text for n in ("box", "crate"))
        texts[inter] = set(md["texts"])
    names = list(texts)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not texts[a] & texts[b], (a, b)
    seq = generate_sequence(4, interaction="pick_place", obj="ball_02")
    side = seq.metadata["params"]["hand"]
    assert f"{side} hand" in seq.text


def test_bad_arguments():
    from genhoi_core.errors import GenHOIError

    with pytest.raises(GenHOIError, match="unknown interaction"):
        generate_sequence(0, interaction="juggle")
    with pytest.raises(GenHOIError, match="unknown split"):
        generate_sequence(0, split="train")
    with pytest.raises(GenHOIError, match="seed"):
        generate_sequence(-1)


# Values recorded when the posture planner started to squat before folding (2026-12-19; before,
# these pinned the move of the interaction scripts into one module per type; the cross-dataset row
# since 2026-12-20, when those objects were first turned into their stable rest pose): any change to a
# single sequence of the generator shows here.
_REGRESSION = [
    ("lift_put_down", 0, "seen", "ball_07", "Lift the ball with both hands and put it back down.",
     [0.152701, 1.338255, 0.152188], [-0.293412, 0.969066, 0.532857]),
    ("lift_carry", 101, "unseen", "stool_11", "Lift the stool and carry it while turning right and put it down.",
     [1.884472, 0.736593, 0.478561], [1.473765, -0.794547, 0.819069]),
    ("push", 2, "seen", "chair_01", "Push the chair forward.",
     [-1.123327, -0.617597, 0.439038], [-0.53937, 0.80231, 0.730984]),
    ("pull", 203, "cross_dataset", "pb_random_158", "Drag the object backwards.",
     [-0.248296, 1.050292, 0.118261], [-0.682479, 1.142764, 0.252546]),
    ("pick_place", 4, "seen", "ball_11", "Pick up the ball with your left hand and place it in front of you.",
     [0.04141, 1.030492, 0.142024], [0.272901, 1.826746, 0.743635]),
    ("rotate", 105, "unseen", "stool_07", "Rotate the stool to the right on the floor.",
     [0.68636, -1.23703, 0.384899], [1.165658, -1.523718, 0.563854]),
]


@pytest.mark.parametrize("inter, seed, split, name, text, obj_end, pelvis_60", _REGRESSION)
def test_same_sequences_as_recorded(inter, seed, split, name, text, obj_end, pelvis_60):
    seq = generate_sequence(seed, interaction=inter, split=split)
    assert seq.metadata["object_name"] == name and seq.text == text
    np.testing.assert_allclose(seq.object_pos[-1], obj_end, atol=2e-6)
    np.testing.assert_allclose(seq.joints[60, 0], pelvis_60, atol=2e-6)


def test_every_kick_passes_the_mujoco_check_and_no_ball_is_kicked():
    """A kicked object slides free of any grasp: the generator keeps a kick only where genhoi's own
    MuJoCo check agrees it stops where the script says (``physics_checked``). Without the check,
    seed 3's kick turns away under physics (checked), and before balls were excluded 9 of 9 ball
    kicks of seeds 6-29 rolled on."""
    from genhoi_core.data import objects as O
    from genhoi_core.data.generator import GenerationError
    from genhoi_core.simulation import check_plausibility

    for seed in range(6):
        seq = generate_sequence(seed, interaction="kick", split="seen")
        assert seq.metadata["category"] != "ball"
        assert check_plausibility(seq).plausible, (seed, check_plausibility(seq).reasons)
    assert "kick" not in O.get_object("ball_00").interactions
    with pytest.raises(GenerationError, match="does not support 'kick'"):
        generate_sequence(0, interaction="kick", obj="ball_00")


def test_an_object_carried_in_one_hand_hangs_from_the_arm_and_the_body_walks_upright():
    """Before 2026-12-20 the carried object's lowest point was lifted only 17-30 cm, so the hand held a
    ball 45 cm off the floor and the body walked in a squat: pelvis 0.29-0.55 m while walking (median
    0.38 m over seeds 0-9; standing straight it is 0.95 m). Now the hand hangs at its standing height."""
    from genhoi_core.data import motion as M
    from genhoi_core.data.types.carry_one_hand import hanging_hand_z

    for seed in range(4):
        seq = generate_sequence(seed, interaction="carry_one_hand", split="seen")
        side = 0 if seq.metadata["params"]["hand"] == "left" else 1
        limbs = M.Limbs.from_offsets(seq.rest_offsets)
        speed = np.linalg.norm(np.diff(seq.joints[:, 0, :2], axis=0), axis=1) * seq.fps
        walking = np.flatnonzero(speed > 0.3) + 1
        assert len(walking) >= 20
        assert np.median(seq.joints[walking, 0, 2]) > 0.65  # metres, pelvis
        hand_z = seq.joints[walking, 22 + side, 2]
        assert np.abs(np.median(hand_z) - hanging_hand_z(limbs, side)) < 0.15  # metres
