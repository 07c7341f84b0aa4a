"""Kicks in stage 3: the object placed at the kicking foot, the swing restored, physics moving the object."""

import dataclasses

import numpy as np
import pytest
import trimesh

from genhoi_core.data.generator import generate_sequence
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.metrics.compliance import lowest_point, text_compliance
from genhoi_core.simulation import check_plausibility, check_plausibility_with_trace, simulate_object
from genhoi_core.stages import foot_drive, verify
from genhoi_core.stages.finishing import finish

_RADIUS = 0.028  # m, the foot capsule's


def _capsule_pushing(T=40, start=10, stop=25, travel=0.2):
    """(T, 2, 3) a horizontal capsule axis along +x at 5 cm, still, then advancing ``travel`` m."""
    x = np.interp(np.arange(T), [start, stop - 1], [0.0, travel])
    tip = np.stack([x, np.zeros(T), np.full(T, 0.05)], axis=1)
    return np.stack([tip - [0.12, 0.0, 0.0], tip], axis=1)


def test_a_kicked_box_starts_at_the_foot_and_moves_as_far_as_the_foot_pushes_it():
    box = trimesh.creation.box((0.3, 0.3, 0.3))
    surface = np.concatenate([box.vertices, box.sample(foot_drive.SURFACE_SAMPLES, seed=0)])
    capsules, drive = _capsule_pushing(), foot_drive.FootDrive(foot=1, start=10, stop=25)
    forward = foot_drive.push_direction(capsules, drive)
    np.testing.assert_allclose(forward, [1.0, 0.0, 0.0])
    path = foot_drive.kicked_path(capsules, _RADIUS, surface, np.eye(3), 0.15, drive, forward)
    assert path.shape == (40, 3)
    near_face = path[:, 0] - 0.15
    # Touching the capsule's end at first contact (surface samples ~1 cm apart: within 4 mm).
    assert abs(near_face[10] - (_RADIUS + foot_drive.CONTACT_GAP)) < 0.004
    assert np.all(np.diff(path[:, 0]) >= 0.0) and np.ptp(path[:11, 0]) < 1e-6  # still until the foot pushes
    assert abs((path[-1, 0] - path[0, 0]) - 0.2) < 0.004  # metres: the foot's travel
    np.testing.assert_allclose(path[:, 1:], np.tile([0.0, 0.15], (40, 1)), atol=1e-9)  # on the push line, on the floor
    still = _capsule_pushing(travel=0.01)
    assert foot_drive.push_direction(still, drive) is None  # under MIN_DRIVE: no kick


def test_interval_outside_the_sequence_is_no_drive():
    assert foot_drive.FootDrive.of(None, 120) is None
    assert foot_drive.FootDrive.of([1, 130, 140], 120) is None
    assert foot_drive.FootDrive.of([0, 50, 140], 120) == foot_drive.FootDrive(0, 50, 120)
    for malformed in ([2, 10, 20], [0, 20, 10], [0, "x", 20], [0, 10], "kick", [0, float("nan"), 20]):
        assert foot_drive.FootDrive.of(malformed, 120) is None, malformed


@pytest.fixture(scope="module")
def kick():
    return generate_sequence(5, interaction="kick", split="seen")


def test_the_kicking_leg_takes_the_kick_motions_rotations_around_the_drive(kick):
    other = generate_sequence(0, interaction="push", split="seen")
    foot, c0, c1 = kick.metadata["foot_contact_interval"]
    drive = foot_drive.FootDrive(foot, c0, c1)
    out = foot_drive.with_kicking_leg(other, kick, drive)
    leg = [(1, 4, 7, 10), (2, 5, 8, 11)][foot]
    rest = [j for j in range(22) if j not in leg]
    inside = np.arange(c0 - foot_drive.SWING_BEFORE, c1 + foot_drive.SWING_AFTER + 1)
    np.testing.assert_allclose(out.local_rot6d[inside][:, leg], kick.local_rot6d[inside][:, leg], atol=1e-5)
    np.testing.assert_allclose(out.local_rot6d[:, rest], other.local_rot6d[:, rest], atol=1e-5)
    far = np.r_[0:c0 - foot_drive.SWING_BEFORE - foot_drive.BLEND_FRAMES,
                c1 + foot_drive.SWING_AFTER + foot_drive.BLEND_FRAMES + 1:120]
    np.testing.assert_allclose(out.local_rot6d[far], other.local_rot6d[far], atol=1e-5)
    np.testing.assert_allclose(out.root_pos, other.root_pos)


def _standing_still(seq, mesh=None, offset=(0.05, 0.08)):
    """``seq`` with its object standing still a few cm from where the kick meets it (ContactDM's output)."""
    mesh = mesh or seq.object_mesh
    pos = np.tile([*(seq.object_pos[0, :2] + offset), mesh.extent[2] / 2], (seq.num_frames, 1))
    return dataclasses.replace(seq, object_mesh=mesh, object_pos=pos,
                               object_rot=np.tile(np.eye(3), (seq.num_frames, 1, 1)))


def test_a_known_kick_moves_the_object_and_passes_the_check(kick):
    """Finishing a motionless object with the kick's foot and frames: it is kicked 15+ cm, stays on the
    floor, is still before the foot arrives, and MuJoCo finds it plausible; without them it never moves."""
    still = _standing_still(kick)
    fc = kick.metadata["foot_contact_interval"]
    out = finish(still, foot_contact=fc, kick_motion=kick)
    assert [p["mode"] for p in out.metadata["finishing"]["phases"]] == ["kick"]
    assert out.metadata["finishing"]["object_path"] == "mujoco, rigid contacts"
    assert text_compliance(out, interaction="kick").passed
    assert np.abs(out.object_pos[:fc[1]] - out.object_pos[0]).max() < 0.003  # metres: waits for the foot
    assert not (out.contacts[:, :2] > 0.5).any()  # no hand on it
    report = check_plausibility(out)
    assert report.plausible, report.reasons
    assert not text_compliance(finish(still), interaction="kick").passed


def test_the_object_path_is_the_checks_own_physics(kick):
    """simulate_object is the dynamic check's rollout: the same object path as its trace, to the bit."""
    out = finish(_standing_still(kick), foot_contact=kick.metadata["foot_contact_interval"], kick_motion=kick)
    _, trace = check_plausibility_with_trace(out)
    pos, rot = simulate_object(out)
    np.testing.assert_array_equal(pos, trace.sim_object_pos_m)
    np.testing.assert_array_equal(rot, trace.sim_object_rot)
    rigid, rigid_rot = simulate_object(out, rigid_contacts=True)
    assert np.abs(rigid - pos).max() > 1e-4  # soft and rigid contacts differ
    # What finishing wrote (that rollout started from the object at rest; this one from its path's
    # first-frame velocity, a settling of 0.1 mm), kept on the floor where the soft floor lets it sink.
    sink = np.einsum("tij,vj->tvi", rigid_rot, np.asarray(out.object_mesh.vertices))[..., 2].min(axis=1) + rigid[:, 2]
    rigid[:, 2] -= np.minimum(sink, 0.0)
    np.testing.assert_allclose(rigid, out.object_pos, atol=1e-3)
    assert lowest_point(out).min() > -1e-3  # metres


def test_a_kick_that_fails_physics_is_finished_without_it(kick):
    """A low foot wedges a cone against the floor (the box's kick meets its sloped side): that version
    fails the check with rigid and with soft contacts, so the candidate is finished again as any motion
    is, and that one is plausible."""
    from genhoi_core.pipeline import _refinished_where_physics_fails, _text_rule

    cone, _ = ObjectMesh.from_arrays(*_arrays(trimesh.creation.cone(radius=0.2, height=0.35))).canonicalised()
    raw = _standing_still(kick, cone, offset=(0.0, 0.0))
    rule = _text_rule("kick")
    kicked = finish(raw, cone, foot_contact=kick.metadata["foot_contact_interval"], kick_motion=kick)
    results = verify.verify_candidates([kicked], mesh=cone, compliance=rule)
    assert not results[0].report.plausible
    retrieved = dataclasses.replace(kick, metadata={"library_foot_contact": kick.metadata["foot_contact_interval"]})
    [out] = _refinished_where_physics_fails(results, [raw], [retrieved], cone, rule)
    assert out.report.plausible and out.index == 0
    assert all(p["mode"] != "kick" for p in out.sequence.metadata["finishing"]["phases"])


def _arrays(mesh):
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)
