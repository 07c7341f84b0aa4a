"""Stage 2 keyframe binding, stage 3 finishing and best-of-N: the properties each one promises.

The finishing tests start from a ground-truth generator sequence spoiled the
way ContactDM output is spoiled (object drifting while untouched, jumping at
keyframes, joints that are not the FK of the rotations), so every property
below is false on the input and must be true on the output.
"""

import dataclasses

import numpy as np
import pytest
import torch

from genhoi_core import rotations, skeleton
from genhoi_core.data.generator import generate_sequence
from genhoi_core.metrics.physical import bone_length_range_cm, seam_frames, untouched_motion_frames
from genhoi_core.sequence import HOISequence
from genhoi_core.simulation import check_plausibility
from genhoi_core.stages import verify
from genhoi_core.stages.densify import bind_keyframes, keyframe_weights
from genhoi_core.stages.finishing import FinishingConfig, clean_mask, contact_phases, finish

KEYFRAMES = [20, 40, 60, 80, 100]


@pytest.fixture(scope="module")
def ground_truth() -> HOISequence:
    return generate_sequence(3, interaction="lift_carry", split="seen")


@pytest.fixture(scope="module")
def spoiled(ground_truth) -> HOISequence:
    """ContactDM-like damage: noisy joints, object drift while untouched, jumps at the keyframes."""
    rng = np.random.default_rng(0)
    seq = ground_truth
    joints = seq.joints + rng.normal(0.0, 0.02, seq.joints.shape)
    object_pos = seq.object_pos + np.linspace(0.0, 0.3, seq.num_frames)[:, None] * [1.0, 0.5, 0.0]
    object_pos[KEYFRAMES] += [0.12, -0.08, 0.05]
    # Arms that wobble (3 deg per frame at shoulders and elbows): the hands are not on a grasp.
    local = rotations.rot6d_to_matrix(seq.local_rot6d.astype(np.float64))
    wobble = rotations.axis_angle_to_matrix(rng.normal(0.0, np.radians(3.0), (seq.num_frames, 4, 3)))
    local[:, [16, 17, 18, 19]] = local[:, [16, 17, 18, 19]] @ wobble
    return HOISequence(joints=joints, local_rot6d=rotations.matrix_to_rot6d(local), root_pos=seq.root_pos,
                       object_pos=object_pos,
                       object_rot=seq.object_rot, contacts=seq.contacts, fps=seq.fps, text=seq.text,
                       object_mesh=seq.object_mesh, rest_offsets=seq.rest_offsets)


@pytest.fixture(scope="module")
def finished(spoiled) -> HOISequence:
    return finish(spoiled)


def test_the_spoiled_input_breaks_every_property(spoiled):
    assert bone_length_range_cm(spoiled.joints) > 2.0
    assert len(seam_frames(spoiled.object_pos)) >= 5
    assert untouched_motion_frames(spoiled) > 10
    assert not check_plausibility(spoiled).plausible


def test_finished_body_is_the_fk_of_its_rotations(finished):
    assert bone_length_range_cm(finished.joints) < 0.1  # constant to 1 mm
    fk, _ = skeleton.forward_kinematics(finished.root_pos.astype(np.float64),
                                        rotations.rot6d_to_matrix(finished.local_rot6d.astype(np.float64)),
                                        finished.rest_offsets.astype(np.float64))
    assert np.abs(fk - finished.joints).max() < 1e-3


def test_finished_object_has_no_seams_and_rests_between_contacts(finished):
    assert len(seam_frames(finished.object_pos)) == 0
    assert untouched_motion_frames(finished) == 0
    phases = finished.metadata["finishing"]["phases"]
    assert phases and phases[0]["hands"] == [0, 1]
    held = np.zeros(finished.num_frames, bool)
    for phase in phases:
        held[phase["start"]:phase["stop"]] = True
    free = np.flatnonzero(~held)
    lowest = finished.object_points_world(finished.object_mesh.vertices)[..., 2].min(axis=1)
    # Still and on the floor whenever no hand holds it (up to the 1 mm resting lift).
    for start, stop in [(free[0], phases[0]["start"]), (phases[-1]["stop"], free[-1] + 1)]:
        if stop - start > 1:
            assert np.ptp(finished.object_pos[start:stop], axis=0).max() < 1e-6
            assert np.abs(lowest[start:stop]).max() < 2e-3


def test_grasp_is_rigid_in_the_object_frame_during_each_phase(finished):
    for phase in finished.metadata["finishing"]["phases"]:
        frames = slice(phase["start"], phase["stop"])
        hands = finished.joints[frames][:, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]]
        local = np.einsum("tji,tkj->tki", finished.object_rot[frames], hands - finished.object_pos[frames, None])
        for k in phase["hands"]:
            assert np.ptp(local[:, k], axis=0).max() < 2e-3  # metres
        labels = finished.contacts[frames, :2] > 0.5
        assert labels[:, phase["hands"]].all()
        # Palms on the surface: the hand joints sit the palm offset (3.3 cm) out of the object.
        gap = finished.object_mesh.signed_distance(local[:, phase["hands"]].reshape(-1, 3).astype(np.float64))
        assert np.all((np.asarray(gap) > 0.025) & (np.asarray(gap) < 0.045))


def test_finished_sequence_is_plausible_and_still_lifts(ground_truth, finished):
    report = check_plausibility(finished)
    assert report.plausible, report.reasons
    assert finished.object_pos[:, 2].max() - finished.object_pos[0, 2] > 0.15  # the lift survives


def test_contact_phases_close_gaps_and_drop_blips():
    mask = np.zeros(60, bool)
    mask[10:30] = True
    mask[33:40] = True  # 3-frame gap: closed
    mask[50:53] = True  # 3-frame blip: dropped
    cleaned = clean_mask(mask, max_gap=6, min_run=8)
    assert cleaned[10:40].all() and not cleaned[40:].any() and not cleaned[:10].any()
    contacts = np.zeros((60, 4))
    contacts[10:40, 1] = 0.9
    phases = contact_phases(contacts, FinishingConfig())
    assert [(p.start, p.stop, p.hands) for p in phases] == [(10, 40, (1,))]


def test_keyframe_binding_is_exact_at_keyframes_and_moves_the_neighbours():
    weights = torch.as_tensor(keyframe_weights(120, KEYFRAMES), dtype=torch.float32)
    assert weights.shape == (120, 5)
    assert torch.allclose(weights[KEYFRAMES], torch.eye(5))
    x0 = torch.zeros(1, 120, 217)
    values = torch.ones(1, 5, 213) * torch.tensor([1.0, 2.0, 3.0, 2.0, 1.0])[None, :, None]
    bound = bind_keyframes(x0, weights, torch.as_tensor(KEYFRAMES), values)
    assert torch.allclose(bound[0, KEYFRAMES, 0], torch.tensor([1.0, 2.0, 3.0, 2.0, 1.0]))
    assert torch.isclose(bound[0, 30, 0], torch.tensor(1.5))  # halfway between keyframes 20 and 40
    assert bound[0, 0, 0] == 0 and torch.isclose(bound[0, 119, 0], torch.tensor(0.05))  # tapers to 0 over 20 frames
    assert (bound[0, :, 213:] == 0).all()  # contact channels are not bound
    assert len(seam_frames(bound[0, :, :3].numpy())) == 0


def test_best_of_n_picks_the_plausible_candidate(ground_truth, spoiled):
    good = check_plausibility(ground_truth)
    assert good.plausible, good.reasons
    candidates = verify.verify_candidates([spoiled, ground_truth, spoiled])
    best = verify.choose(candidates)
    assert best.index == 1 and best.chosen and best.report.plausible
    assert [c.chosen for c in candidates] == [False, True, False]
    assert [c.to_dict()["verdict"] for c in candidates] == ["implausible", "plausible", "implausible"]
    assert candidates[0].to_dict()["reasons"]  # the losers say why
    # With no plausible candidate, the lowest score wins and the result says it is implausible.
    only_bad = verify.verify_candidates([spoiled, spoiled])
    assert not verify.choose(only_bad).report.plausible


def test_best_of_n_prefers_the_candidate_that_does_what_the_text_asks(ground_truth):
    from genhoi_core.metrics.compliance import ComplianceResult

    verdicts = iter([False, True])  # both candidates plausible; only the second one lifts

    def rule(sequence):
        passed = next(verdicts)
        return ComplianceResult(interaction="lift_put_down", passed=passed, reason="lifted" if passed else "no lift")

    candidates = verify.verify_candidates([ground_truth, ground_truth], compliance=rule)
    assert verify.choose(candidates).index == 1
    assert candidates[0].to_dict()["text_compliance"] == {"interaction": "lift_put_down", "passed": False,
                                                          "reason": "no lift"}


@pytest.mark.parametrize("interaction, seed", [("rotate", 5), ("push", 2)])
def test_finishing_keeps_the_object_path_and_the_texts_intent(interaction, seed):
    """Where the hands are on the object, the finished object follows the given path (ContactDM's),
    so a turn still turns and a push still travels; the grasp goes where the hands already were."""
    from genhoi_core.metrics.compliance import text_compliance

    truth = generate_sequence(seed, interaction=interaction, split="seen")
    out = finish(truth)
    phases = out.metadata["finishing"]["phases"]
    assert phases and all(p["mode"] == "object" for p in phases)
    held = np.concatenate([np.arange(p["start"], p["stop"]) for p in phases])
    error = np.linalg.norm(out.object_pos[held] - truth.object_pos[held], axis=-1)
    assert error.mean() < 0.03 and error.max() < 0.08  # metres
    assert text_compliance(truth, interaction=interaction).passed
    assert text_compliance(out, interaction=interaction).passed
    hands = [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]
    moved = np.linalg.norm(out.joints[held][:, hands] - truth.joints[held][:, hands], axis=-1)
    assert np.median(moved) < 0.05  # the arms are re-solved a few cm at most


def test_a_kicked_object_slides_with_the_foot_instead_of_resting():
    """A foot on the object while it moves (no hand on it) is a foot-driven phase: the object keeps its
    slide (the kick's text rule holds), on the floor, then rests."""
    from genhoi_core.metrics.compliance import text_compliance

    truth = generate_sequence(5, interaction="kick", split="seen")
    out = finish(truth)
    phases = out.metadata["finishing"]["phases"]
    assert [p["mode"] for p in phases] == ["foot"] and phases[0]["hands"] == []
    assert text_compliance(out, interaction="kick").passed
    assert np.abs(out.object_pos - truth.object_pos).max() < 0.03  # metres
    assert not (out.contacts[:, :2] > 0.5).any()  # no hand is labelled on it


def test_a_two_hand_turn_follows_the_line_between_the_hands():
    """ContactDM under-turns the object (its heading follows stage 1's keyframe orientations); held in
    two hands, the object turns as the line between the hands turns."""
    from genhoi_core.metrics.compliance import _yaw_change_deg

    truth = generate_sequence(5, interaction="rotate", split="seen")
    yaw = np.arctan2(truth.object_rot[:, 1, 0], truth.object_rot[:, 0, 0])
    lag = np.unwrap(yaw - yaw[0]) * -0.6  # keep 40 % of the turn
    c, s = np.cos(lag), np.sin(lag)
    spin = np.zeros((truth.num_frames, 3, 3))
    spin[:, 0, 0], spin[:, 0, 1], spin[:, 1, 0], spin[:, 1, 1], spin[:, 2, 2] = c, -s, s, c, 1.0
    under = HOISequence.from_local_rotations(
        root_pos=truth.root_pos, local_rot=rotations.rot6d_to_matrix(truth.local_rot6d.astype(np.float64)),
        object_pos=truth.object_pos, object_rot=spin @ truth.object_rot, contacts=truth.contacts,
        rest_offsets=truth.rest_offsets, fps=truth.fps, text=truth.text, object_mesh=truth.object_mesh)
    assert _yaw_change_deg(under).max() < 0.5 * _yaw_change_deg(truth).max()
    out = finish(under)
    assert abs(_yaw_change_deg(out).max() - _yaw_change_deg(truth).max()) < 5.0  # degrees


def _held_frames(out) -> np.ndarray:
    return np.concatenate([np.arange(p["start"], p["stop"]) for p in out.metadata["finishing"]["phases"]])


def test_a_held_object_takes_the_middle_of_contactdms_object_path_and_the_hands_path():
    """ContactDM's object path and its hands are two estimates of one motion; while held, the object
    goes halfway (``hand_path_weight``) between them, so neither error is passed on whole."""
    truth = generate_sequence(2, interaction="push", split="seen")
    phase = finish(truth).metadata["finishing"]["phases"][0]
    s, e = phase["start"], phase["stop"]
    drift = np.zeros((truth.num_frames, 3))  # the object path runs 10 cm sideways from the hands
    drift[s:, 1] = 0.10 * np.clip((np.arange(s, truth.num_frames) - s) / (e - s), 0.0, 1.0)
    drifting = HOISequence.from_local_rotations(
        root_pos=truth.root_pos, local_rot=rotations.rot6d_to_matrix(truth.local_rot6d.astype(np.float64)),
        object_pos=truth.object_pos + drift, object_rot=truth.object_rot, contacts=truth.contacts,
        rest_offsets=truth.rest_offsets, fps=truth.fps, text=truth.text, object_mesh=truth.object_mesh)
    for weight, kept in ((0.5, 0.05), (0.0, 0.10)):
        out = finish(drifting, config=FinishingConfig(hand_path_weight=weight))
        assert out.metadata["finishing"]["phases"][0]["mode"] == "object"
        moved = out.object_pos[e - 1, 1] - out.object_pos[s, 1]
        truth_moved = truth.object_pos[e - 1, 1] - truth.object_pos[s, 1]
        assert abs((moved - truth_moved) - kept) < 0.015  # metres


def test_the_grasp_keeps_contactdms_own_wrist_rotation():
    """The hands are put on the surface where ContactDM had them, turned as ContactDM turned them (their
    mean in the object frame, fixed over the phase): a hand spun 25 degrees in the surface plane stays so."""
    from genhoi_core.data import motion as M

    truth = generate_sequence(3, interaction="lift_carry", split="seen")
    local = rotations.rot6d_to_matrix(truth.local_rot6d.astype(np.float64))
    palm = M.Limbs.from_offsets(np.asarray(truth.rest_offsets, np.float64)).palm
    for side, wrist in enumerate((20, 21)):
        local[:, wrist] = local[:, wrist] @ rotations.axis_angle_to_matrix(palm[side] * np.radians(25.0))
    spun = HOISequence.from_local_rotations(
        root_pos=truth.root_pos, local_rot=local, object_pos=truth.object_pos, object_rot=truth.object_rot,
        contacts=truth.contacts, rest_offsets=truth.rest_offsets, fps=truth.fps, text=truth.text,
        object_mesh=truth.object_mesh)
    out = finish(spun)
    held = _held_frames(out)

    def wrists(seq):
        g = rotations.rot6d_to_matrix(seq.local_rot6d.astype(np.float64))
        for j in range(1, 22):
            g[:, j] = g[:, skeleton.PARENTS[j]] @ g[:, j]
        return g[held][:, [20, 21]]

    angle = np.degrees(rotations.rotation_angle(wrists(out), wrists(spun)))
    assert np.median(angle) < 6.0  # degrees; a palm squared to the surface from scratch is ~25 off


def test_a_hand_tipped_into_the_surface_is_turned_flat_and_nothing_else():
    """ContactDM's wrist rotation with the hand capsule tipped 30 degrees into the surface: the grasp keeps
    that rotation but for the tilt, so the capsule's far end stays out of the object."""
    from genhoi_core.data import motion as M
    from genhoi_core.stages.finishing import _flattened_grip

    limbs = M.Limbs.from_offsets(skeleton.REST_OFFSETS)
    normal = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # object frame, per hand
    flat = M.hand_rotation(limbs, np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]), normal)  # fingers along the face
    tip = rotations.axis_angle_to_matrix(np.array([[0.0, np.radians(30.0), 0.0], [np.radians(30.0), 0.0, 0.0]]))
    tipped = tip @ flat
    for k in (0, 1):
        assert abs((tipped[k] @ limbs.hand_axis[k]) @ normal[k]) == pytest.approx(0.5, abs=1e-6)  # sin 30 deg
    out = _flattened_grip(limbs, (0, 1), tipped, normal)
    for k in (0, 1):
        assert abs((out[k] @ limbs.hand_axis[k]) @ normal[k]) < 1e-9
    np.testing.assert_allclose(np.degrees(rotations.rotation_angle(out, tipped)), 30.0, atol=1e-6)
    np.testing.assert_allclose(np.degrees(rotations.rotation_angle(out, flat)), 0.0, atol=1e-5)


def test_finishing_geometry_is_computed_once_per_mesh(ground_truth):
    from genhoi_core.geometry.rest_pose import rest_geometry
    from genhoi_core.stages.finishing import mesh_geometry

    mesh = ground_truth.object_mesh
    first = mesh_geometry(mesh)
    assert mesh_geometry(mesh) is first  # every candidate and every re-finish shares it
    np.testing.assert_array_equal(first.rest.tilt, rest_geometry(mesh).tilt)
    assert np.abs(first.sdf(np.asarray(mesh.vertices)[:50])).max() < 0.02  # ~0 on the surface (cell ~1 cm)


def test_a_trunk_folded_below_the_pelvis_is_pitched_back_and_the_rest_stays(ground_truth):
    """ContactDM's fold (head lower than the pelvis) is undone at spine1: legs, pelvis and the
    frames away from the fold are unchanged, and finish() returns no head below the pelvis."""

    from genhoi_core.metrics.physical import head_below_pelvis_frames
    from genhoi_core.stages.finishing import _pose, unfolded

    seq = ground_truth
    local = rotations.rot6d_to_matrix(seq.local_rot6d.astype(np.float64))
    root, offsets = seq.root_pos.astype(np.float64), seq.rest_offsets.astype(np.float64)
    _, global_rot = _pose(root, local, offsets)
    fold = np.zeros(seq.num_frames)
    fold[40:80] = np.radians(100.0) * np.sin(np.linspace(0.0, np.pi, 40))  # forward, down to 100 deg
    folded = local.copy()
    for t in np.flatnonzero(fold):
        pelvis = global_rot[t, 0]
        heading = pelvis[:, 0] * [1.0, 1.0, 0.0]
        turn = rotations.axis_angle_to_matrix(np.cross([0.0, 0.0, 1.0], heading / np.linalg.norm(heading)) * fold[t])
        folded[t, 3] = pelvis.T @ turn @ pelvis @ local[t, 3]
    before, _ = _pose(root, folded, offsets)
    assert head_below_pelvis_frames(before) >= 20
    after, _ = _pose(root, unfolded(root, folded, offsets), offsets)
    assert (after[:, 15, 2] - after[:, 0, 2]).min() >= 0.02 - 1e-9
    legs = [0, 1, 2, 4, 5, 7, 8, 10, 11]
    np.testing.assert_allclose(after[:, legs], before[:, legs], atol=1e-9)
    np.testing.assert_allclose(after[:30], before[:30], atol=1e-9)  # well before the fold: untouched
    finished = finish(dataclasses.replace(seq, local_rot6d=rotations.matrix_to_rot6d(folded).astype(np.float32),
                                          joints=before.astype(np.float32)))
    assert head_below_pelvis_frames(finished.joints) == 0


def test_a_type_that_keeps_the_object_on_the_floor_is_never_lifted_by_contactdms_rise():
    """ContactDM raises a pushed box 12 cm while the hands are on it: by its own path finishing lifts it
    (a push read as a lift); told the text's type keeps it on the floor, it slides at rest height."""
    from genhoi_core.data.types import get_type, INTERACTIONS
    from genhoi_core.metrics.compliance import lowest_point, text_compliance

    truth = generate_sequence(2, interaction="push", split="seen")
    phase = finish(truth).metadata["finishing"]["phases"][0]
    s, e = phase["start"], phase["stop"]
    rise = np.zeros((truth.num_frames, 3))
    rise[s:e, 2] = 0.12 * np.sin(np.linspace(0.0, np.pi, e - s))  # metres
    rising = dataclasses.replace(truth, object_pos=truth.object_pos + rise)
    lifted = finish(rising)
    assert lifted.metadata["finishing"]["phases"][0]["lifts"]
    assert lowest_point(lifted).max() > 0.04  # metres (halfway between the raised path and the hands)
    kept = finish(rising, interaction="push")
    assert not kept.metadata["finishing"]["phases"][0]["lifts"]
    assert lowest_point(kept).max() < 0.005  # metres
    assert text_compliance(kept, interaction="push").passed
    floor_types = {name for name in INTERACTIONS if get_type(name).stays_on_floor}
    assert floor_types == {"push", "pull", "rotate", "drag_one_hand", "kick", "tip_over"}
    assert {name for name in INTERACTIONS if not get_type(name).moved_by_hands} == {"kick"}


def test_a_type_that_lifts_the_object_raises_it_to_the_asked_height():
    """ContactDM's path of a lift-and-carry rises only 5 cm: by its own path finishing leaves it under the
    15 cm lift rule; told the text's type lifts it, the phase lifts (at least LIFT_ASKED_M between
    pick-up and put-down; here the hands' own path carries it higher), the hands stay on it, and MuJoCo
    still passes it."""
    from genhoi_core.data.types import get_type, INTERACTIONS
    from genhoi_core.metrics.compliance import LIFT_ASKED_M, LIFT_MIN_M, lowest_point, surface_distance
    from genhoi_core.simulation import check_plausibility

    truth = generate_sequence(0, interaction="lift_put_down", split="seen")
    phase = finish(truth).metadata["finishing"]["phases"][0]
    s, e = phase["start"], phase["stop"]
    low = truth.object_pos.copy()
    low[s:e, 2] = low[s, 2] + 0.05 * np.sin(np.linspace(0.0, np.pi, e - s))  # metres: ContactDM's timid lift
    timid = dataclasses.replace(truth, object_pos=low)
    own = finish(timid)
    assert lowest_point(own).max() - lowest_point(own)[0] < LIFT_MIN_M
    asked = finish(timid, interaction="lift_put_down")
    rise = lowest_point(asked) - lowest_point(asked)[0]
    assert asked.metadata["finishing"]["phases"][0]["lifts"] and rise.max() > LIFT_ASKED_M - 0.01  # metres
    assert rise[:s].max() < 1e-6 and rise[-1] < 0.005  # at rest before the pick-up, put down at the end
    held = np.asarray(asked.contacts[:, :2] > 0.5).any(axis=1) & (rise > 0.01)
    assert surface_distance(asked, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND])[held].min(axis=1).max() < 0.05
    assert check_plausibility(asked).plausible
    lifting = {name for name in INTERACTIONS if get_type(name).lift_min_m > 0}
    assert lifting == {"lift_carry", "lift_put_down", "pick_place", "carry_one_hand", "place_at_height"}


def test_the_asked_lift_ramps_in_after_the_pick_up_and_out_before_the_put_down():
    from genhoi_core.stages.finishing import _LIFT_RAMP_FRAMES, _lift_envelope

    env = _lift_envelope(60, put_down=True)
    assert env[0] == 0.0 and env[-1] == 0.0 and _LIFT_RAMP_FRAMES == 15
    np.testing.assert_allclose(env[15:45], 1.0)
    assert (np.diff(env[:16]) > 0).all() and (np.diff(env[44:]) < 0).all()
    held = _lift_envelope(60, put_down=False)  # still held at the end of the sequence
    np.testing.assert_allclose(held[15:], 1.0)
    np.testing.assert_allclose(_lift_envelope(9, put_down=True)[[0, 3, 8]], [0.0, 1.0, 0.0])  # short: n // 3


def test_a_held_object_waits_for_a_late_hand_before_it_moves(monkeypatch):
    """The body steps in 20 cm late (it stands back until 10 frames into the pick-up) while the object
    path and the contact labels keep their time, as when ContactDM lifts before its hands are there.
    Without waiting the object rises ahead of the hand and the MuJoCo check, which takes hold only
    within 5 cm, drops it; finishing keeps it at rest until the hand reaches its grasp."""
    from genhoi_core.metrics.compliance import lowest_point, surface_distance
    from genhoi_core.stages import finishing

    truth = generate_sequence(1, interaction="pick_place", split="seen")
    start = contact_phases(truth.contacts, FinishingConfig())[0].start
    away = truth.root_pos[start, :2] - truth.object_pos[start, :2]
    back = 0.2 * np.clip((start + 10 - np.arange(truth.num_frames)) / 8.0, 0.0, 1.0)  # metres
    root = truth.root_pos.copy()
    root[:, :2] += back[:, None] * away / np.linalg.norm(away)
    late = HOISequence.from_local_rotations(
        root_pos=root, local_rot=rotations.rot6d_to_matrix(truth.local_rot6d.astype(np.float64)),
        object_pos=truth.object_pos, object_rot=truth.object_rot, contacts=truth.contacts,
        rest_offsets=truth.rest_offsets, fps=truth.fps, text=truth.text, object_mesh=truth.object_mesh)
    out = finish(late)
    waits = out.metadata["finishing"]["object_waits_frames"]
    assert list(waits) == [str(start)] and 3 <= waits[str(start)] <= 10
    resting = out.object_pos[start:start + waits[str(start)] - 2] - out.object_pos[start - 1]
    assert np.abs(resting).max() < 1e-3  # metres (the last 2 frames ease in: the path's 2-frame smoothing)
    hands = np.asarray(out.contacts[:, :2] > 0.5)
    far = (surface_distance(out, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]) > 0.05) & hands  # (T, 2)
    assert not (far.any(axis=1) & (lowest_point(out) > 0.01)).any()  # off the floor only in the hands
    assert check_plausibility(out).plausible
    monkeypatch.setattr(finishing, "_MAX_WAIT_FRACTION", 0.0)  # the same without waiting
    hurried = finish(late)
    assert hurried.metadata["finishing"]["object_waits_frames"] == {}
    assert not check_plausibility(hurried).plausible


def test_a_foot_moves_the_object_only_when_the_text_may_ask_for_it():
    """ContactDM moving the object along a foot with no hand on it is a foot phase (a kick); when the
    text's type has the hands move the object, finishing does not read it so, and the object rests."""
    truth = generate_sequence(5, interaction="kick", split="seen")
    for text_type in (None, "kick"):
        assert [p["mode"] for p in finish(truth, interaction=text_type).metadata["finishing"]["phases"]] == ["foot"]
    out = finish(truth, interaction="push")
    assert out.metadata["finishing"]["phases"] == []
    assert np.abs(out.object_pos - out.object_pos[0]).max() < 1e-6  # metres


def test_a_free_hand_is_kept_above_the_floor(monkeypatch):
    """Some shipped library motions squat so deep that the hand not on the object goes through the
    floor (the MuJoCo check cannot see it: the body does not collide with the floor). Finishing
    raises such a hand to the clearance and leaves the frames away from it as they were."""
    from pathlib import Path

    import trimesh

    from genhoi_core.geometry.mesh import ObjectMesh
    from genhoi_core.motion_library import MotionLibrary
    from genhoi_core.stages import finishing

    library = MotionLibrary.load(Path(finishing.__file__).parents[1] / "weights" / "motion_library.npz")
    hands = [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]
    motion = next(m for m in (library._motion(i, "", 0.0, num_frames=120) for i in range(len(library)))
                  if m.joints[:, hands, 2].min() < -0.05)  # metres below the floor
    box = trimesh.creation.box((0.3, 0.3, 0.3))
    far = dataclasses.replace(motion, object_pos=np.tile([8.0, 8.0, 0.15], (motion.num_frames, 1)),
                              object_mesh=ObjectMesh.from_arrays(box.vertices, box.faces))
    out = finish(far)
    assert out.metadata["finishing"]["phases"] == []
    clearance = finishing._HAND_FLOOR_CLEARANCE
    assert out.joints[:, hands, 2].min() >= clearance - 1e-3
    monkeypatch.setattr(finishing, "_HAND_FLOOR_CLEARANCE", -np.inf)  # the same without the clearance
    through = finish(far)
    assert through.joints[:, hands, 2].min() < -0.05
    low = (through.joints[:, hands, 2] < clearance).any(axis=1)  # the raised frames, then 9 of ramp
    clear = ~np.convolve(low, np.ones(19), mode="same").astype(bool)
    assert low.any() and clear.sum() > 20
    np.testing.assert_allclose(out.joints[clear], through.joints[clear], atol=1e-6)


def _lagging_carry(seed: int) -> HOISequence:
    """A generator one-hand carry spoiled as the shipped ContactDM spoils the hanging carries it was not
    trained on: its object rises only half as high as the hand, and its contact label ends 14 frames
    (0.47 s) early while the hand is still up."""
    truth = generate_sequence(seed, interaction="carry_one_hand", split="seen")
    start = contact_phases(truth.contacts, FinishingConfig())[0].start
    lagging = truth.object_pos.copy()
    lagging[start:, 2] = truth.object_pos[start, 2] + 0.5 * (truth.object_pos[start:, 2] - truth.object_pos[start, 2])
    contacts = truth.contacts.copy()
    contacts[-14:, :2] = 0.0
    return dataclasses.replace(truth, object_pos=lagging, contacts=contacts)


@pytest.mark.parametrize("seed, stop", [(0, 114), (4, 120)])
def test_a_one_hand_carry_is_held_until_it_is_set_down(seed, stop):
    """The arm cannot reach ContactDM's low object path, so the object follows the hand's frame; it is
    let go where the hand has set it down (the ball of seed 0 near the end), or carried to the end of
    the sequence (seed 4, whose hand never comes down): not dropped in mid-air. The hanging arm's
    hand stays 3.4 cm from the surface (the palm offset; the last frames ease onto the floor) and the
    result passes the MuJoCo check and the text's rule. Before, the early label pulled the object to
    the floor under the hand, no grasp reached it, and it was left where it lay."""
    from genhoi_core.metrics.compliance import surface_distance, text_compliance

    out = finish(_lagging_carry(seed), interaction="carry_one_hand")
    finishing = out.metadata["finishing"]
    assert finishing["unreachable_phases_dropped"] == []
    (phase,) = finishing["phases"]
    assert phase["mode"] == "hands" and phase["stop"] == stop
    hand = [skeleton.LEFT_HAND, skeleton.RIGHT_HAND][phase["hands"][0]]
    held = surface_distance(out, [hand])[phase["start"] + 10:stop - 3, 0]  # after the reach, before the release
    assert held.max() < 0.04  # metres
    assert text_compliance(out, interaction="carry_one_hand").passed
    assert check_plausibility(out).plausible


def test_where_a_carry_is_let_go():
    from genhoi_core.stages.finishing import _SET_DOWN_HEIGHT, _set_down_stop

    raised = np.r_[np.zeros(10), np.full(20, 0.5), np.linspace(0.5, 0.0, 11), np.zeros(9)]  # (50,) metres
    assert _SET_DOWN_HEIGHT == 0.05
    assert _set_down_stop(raised, 8, 50) == 8  # on the floor at its label's end: kept
    assert _set_down_stop(raised, 20, 50) == 40  # first frame within 5 cm, after the label's end
    assert _set_down_stop(raised, 20, 35) is None  # still up when the next phase begins: held through the gap
    assert _set_down_stop(np.full(50, 0.5), 20, 50) == 50  # never set down: carried to the end


def test_a_slanted_pole_is_grasped_at_its_side_near_the_middle():
    """A 1 m pole 30 degrees off the hand's direction: the hand meets its side 5 cm from its axis,
    not its far end (0.43 m along that direction), so its centre is placed within reach."""
    import trimesh

    from genhoi_core.stages.finishing import _depth_toward

    pole = trimesh.creation.box((1.0, 0.05, 0.05))
    rotation = rotations.axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(30.0)]))
    depth = _depth_toward(pole, rotation, np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(depth, 0.025 / np.sin(np.radians(30.0)), atol=1e-6)  # metres
    assert np.abs(pole.vertices @ rotation.T @ [1.0, 0.0, 0.0]).max() > 0.43


@pytest.mark.parametrize("seed", [0, 3])
def test_a_push_in_the_hands_frame_starts_beyond_the_palms(seed):
    """A push whose object follows the hands' frame (where ContactDM's own path is out of reach) starts
    with the object's near face at the palms, as ContactDM's object lies beyond them, not centred
    between them (a lift held from the sides), which put the hands inside it. The palms stay 3.3 cm
    off its surface (the palm offset), and MuJoCo passes the push."""
    from genhoi_core.data.types import get_type
    from genhoi_core.metrics.compliance import text_compliance
    from genhoi_core.stages import finishing

    truth = generate_sequence(seed, interaction="push", split="seen")
    start = contact_phases(truth.contacts, FinishingConfig())[0].start
    out, unreachable, _ = finishing._finish_once(truth, truth.object_mesh, FinishingConfig(), {start: "hands"},
                                                 None, get_type("push"), {})
    assert unreachable == [] and out.metadata["finishing"]["phases"][0]["mode"] == "hands"
    hands = out.joints[:, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]]
    local = np.einsum("tji,thj->thi", out.object_rot, hands - out.object_pos[:, None])
    depth = finishing.mesh_geometry(truth.object_mesh).sdf(local.reshape(-1, 3)).reshape(-1, 2)
    np.testing.assert_allclose(depth[start], 0.033, atol=0.002)  # metres
    assert depth[start:].min() > 0.03
    assert text_compliance(out, interaction="push").passed and check_plausibility(out).plausible


def test_a_gap_in_the_label_with_the_object_in_the_air_is_not_a_release():
    """ContactDM's label of the carry above breaks for 10 frames mid-walk (a gap longer than the 6 frames
    that phases close by themselves), with the hand up: the object is held through it, as one phase,
    instead of being lowered to the floor under the hand and dropped."""
    from genhoi_core.metrics.compliance import text_compliance

    spoiled = _lagging_carry(4)
    contacts = spoiled.contacts.copy()
    contacts[60:70, :2] = 0.0
    assert len(contact_phases(contacts, FinishingConfig())) == 2
    out = finish(dataclasses.replace(spoiled, contacts=contacts), interaction="carry_one_hand")
    (phase,) = out.metadata["finishing"]["phases"]
    assert phase["mode"] == "hands" and phase["stop"] == out.num_frames
    assert out.metadata["finishing"]["unreachable_phases_dropped"] == []
    assert text_compliance(out, interaction="carry_one_hand").passed and check_plausibility(out).plausible


def test_a_one_hand_phase_labelled_with_both_hands_is_held_by_the_asked_hand(ground_truth):
    """ContactDM labels both hands in a one-hand carry (as it does on objects unlike its training ones):
    finishing holds the object with the hand the text names, and the other hand's label is cleared; with
    no hand named, a one-hand type keeps the hand labelled longer. A two-hand type keeps both."""
    from genhoi_core.metrics.compliance import text_compliance

    truth = generate_sequence(0, interaction="carry_one_hand", split="seen")
    hand = ("left", "right").index(next(s for s in ("left", "right") if f"{s} hand" in truth.text))
    both = truth.contacts.copy()
    both[:, 1 - hand] = np.where(np.arange(truth.num_frames) % 3 == 0, 0.0, both[:, hand])  # labelled less often
    out = finish(dataclasses.replace(truth, contacts=both), interaction="carry_one_hand")
    (phase,) = out.metadata["finishing"]["phases"]
    assert phase["hands"] == [hand]
    assert out.contacts[:, 1 - hand].max() == 0.0 and out.contacts[:, hand].max() == 1.0
    assert text_compliance(out, interaction="carry_one_hand").passed
    unnamed = finish(dataclasses.replace(truth, contacts=both, text="Carry it in one hand."),
                     interaction="carry_one_hand")
    assert [p["hands"] for p in unnamed.metadata["finishing"]["phases"]] == [[hand]]
    two = ground_truth.contacts.copy()
    assert [p.hands for p in contact_phases(two, FinishingConfig())] == [(0, 1)]
    assert [p["hands"] for p in finish(ground_truth, interaction="lift_carry").metadata["finishing"]["phases"]] \
        == [[0, 1]]


def test_a_pick_and_place_is_set_down_at_least_the_asked_distance_away():
    """ContactDM's path puts the object down 5 cm from where it was taken (the rule asks 10; halfway to the
    hands' path, finishing alone would set it down 11 cm away): finishing sets it down 15 cm away
    (PLACE_ASKED_M), along that path's own displacement, and the result passes the rule. A type that
    does not place the object elsewhere (lift and put down) keeps the shorter displacement."""
    from genhoi_core.metrics.compliance import PLACE_ASKED_M, text_compliance

    truth = generate_sequence(2, interaction="pick_place", split="seen")
    start, end = truth.object_pos[0, :2], truth.object_pos[-1, :2]
    shrink = 0.05 / np.linalg.norm(end - start)
    short = truth.object_pos.copy()
    short[:, :2] = start + (truth.object_pos[:, :2] - start) * shrink
    seq = dataclasses.replace(truth, object_pos=short)
    out = finish(seq, interaction="pick_place")
    moved = out.object_pos[-1, :2] - out.object_pos[0, :2]
    assert np.linalg.norm(moved) == pytest.approx(PLACE_ASKED_M, abs=0.01)
    assert np.dot(moved, end - start) > 0.0  # the way ContactDM's path went
    assert text_compliance(out, interaction="pick_place").passed
    kept = finish(seq, interaction="lift_put_down")
    assert np.linalg.norm(kept.object_pos[-1, :2] - kept.object_pos[0, :2]) < PLACE_ASKED_M - 0.02


def test_a_hand_not_holding_the_object_is_moved_out_of_it(ground_truth):
    """A box whose face is 1 cm behind the left hand joint of a walking body in frames 30-60, no grasp:
    the hand is pushed out along the box's normal until its capsule clears the surface (the check would
    see it inside, and a light object pushed), and the frames away from the box keep the motion."""
    import trimesh

    from genhoi_core import body
    from genhoi_core.data import motion as M
    from genhoi_core.geometry.mesh import ObjectMesh
    from genhoi_core.stages import finishing as F

    box = trimesh.creation.box(extents=(0.16, 0.16, 0.16))
    mesh = ObjectMesh(vertices=box.vertices, faces=box.faces, name="box16")
    sdf = F.mesh_geometry(mesh).sdf
    seq = ground_truth
    offsets = np.asarray(seq.rest_offsets, np.float64)
    local = rotations.rot6d_to_matrix(np.asarray(seq.local_rot6d, np.float64))
    root = np.asarray(seq.root_pos, np.float64)
    joints, global_rot = F._pose(root, local, offsets)
    T = seq.num_frames
    obj_pos = np.full((T, 3), 50.0)  # far away, except around the left hand in frames 30-60
    obj_pos[30:61] = joints[30:61, skeleton.LEFT_HAND] + [0.07, 0.0, 0.0]
    obj_rot = np.tile(np.eye(3), (T, 1, 1))
    hand_target, hand_rot = joints[:, list(F._HANDS)].copy(), global_rot[:, list(F._WRISTS)].copy()
    weight = np.zeros((T, 2))
    limbs = M.Limbs.from_offsets(offsets)
    F._keep_reaching_hands_out(sdf, limbs, joints, global_rot, root, offsets, hand_target, hand_rot, weight,
                               obj_pos, obj_rot)
    assert weight[30:61, 0].min() == 1.0 and weight[:20, 0].max() == 0.0 and weight[:, 1].max() == 0.0
    _, posed, arm_rot = F.solve_arms(limbs, joints, global_rot, root, hand_target, hand_rot, weight)
    hand_part = F._ARM_PARTS[0][2]
    axes = F._capsule_axes(posed, arm_rot, offsets)[:, hand_part]
    gap = sdf(axes - obj_pos[:, None]).min(axis=1) - body.capsule_radii()[hand_part]
    before = sdf(F._capsule_axes(joints, global_rot, offsets)[:, hand_part] - obj_pos[:, None]).min(axis=1)
    assert (before[30:61] - body.capsule_radii()[hand_part]).max() < 0.0  # inside the box before
    assert gap[30:61].min() > 0.0  # outside it after (the push, 5 mm, less the grid's interpolation)
    np.testing.assert_allclose(posed[:20], joints[:20], atol=1e-9)


def test_a_tip_over_turns_the_held_object_past_balance_and_physics_lays_it_down():
    """Finishing keeps an object upright, turned about the vertical only: a tip_over text got an object that
    never left its face. Told the type, the longest held phase turns it over the bottom edge away from the
    body until it is past balance, the hands let go, and MuJoCo lays it on its side; the hands are on it
    while they hold it, the check passes it and the text rule holds."""
    from genhoi_core.metrics.compliance import surface_distance, text_compliance

    truth = generate_sequence(600, interaction="tip_over", split="seen")
    # The generator's own object path is not what finishing follows: it starts from ContactDM's, here upright.
    standing = dataclasses.replace(truth, object_pos=np.repeat(truth.object_pos[:1], truth.num_frames, axis=0),
                                   object_rot=np.repeat(truth.object_rot[:1], truth.num_frames, axis=0))
    upright = finish(standing)
    assert not text_compliance(upright, interaction="tip_over").passed
    out = finish(standing, interaction="tip_over")
    (phase,) = out.metadata["finishing"]["phases"]
    assert phase["mode"] == "tip" and phase["hands"] == [0, 1]
    assert out.metadata["finishing"]["object_path"] == "mujoco, rigid contacts"
    assert phase["stop"] < truth.metadata["contact_intervals"][0][1]  # let go before the generator's hands do
    up = out.object_rot[:, 2, :]  # the object-frame direction that points up in the world at frame 0
    turned = np.degrees(np.arccos(np.clip(np.einsum("ti,i->t", up, up[0]), -1.0, 1.0)))
    assert turned[:phase["start"]].max() < 1.0 and turned[-1] > 80.0  # degrees: upright, then on its side
    away = out.object_pos[-1, :2] - out.object_pos[0, :2]
    toward_object = out.object_pos[0, :2] - out.root_pos[phase["start"], :2]
    assert away @ toward_object > 0.0  # the top went away from the person
    gap = surface_distance(out, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND])[phase["start"] + 3:phase["stop"]]
    assert gap.max() < 0.05  # metres: the hand joints stay on the turning surface (the palm offset is 3 cm)
    assert text_compliance(out, interaction="tip_over").passed
    assert check_plausibility(out).plausible


def test_a_tip_the_arms_cannot_follow_is_dropped_whole():
    """The tip phase ends at the release, before its labels do: dropped as unreachable, the rest of its labels
    went with it only in part, and the 9 frames left became a grasp of an upright object that never tips."""
    from genhoi_core.geometry.mesh import ObjectMesh

    truth = generate_sequence(600, interaction="tip_over", split="seen")
    big = truth.object_mesh.to_trimesh()
    big.apply_scale(1.6)  # a 0.9 m object: the side grasp moves too far for the motion's arms
    standing = dataclasses.replace(truth, object_pos=np.repeat(truth.object_pos[:1], truth.num_frames, axis=0),
                                   object_rot=np.repeat(truth.object_rot[:1], truth.num_frames, axis=0),
                                   object_mesh=ObjectMesh.from_arrays(np.asarray(big.vertices), np.asarray(big.faces)))
    out = finish(standing, interaction="tip_over")
    (dropped,) = out.metadata["finishing"]["unreachable_phases_dropped"]
    assert dropped["mode"] == "tip"
    assert out.metadata["finishing"]["phases"] == [] and out.contacts[:, :2].max() == 0.0
