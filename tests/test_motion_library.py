"""The motion library (motion source (b)): typed, size-aware retrieval and its file format."""

import numpy as np
import pytest
import torch

from genhoi_core.data.generator import generate_sequence
from genhoi_core.errors import FileFormatError, GenHOIError
from genhoi_core.motion_library import MotionLibrary, object_size


class _HashEncoder:
    """A deterministic stand-in text encoder: a text's embedding depends on its words only."""

    name = "minilm"

    def encode(self, texts):
        rows = []
        for text in texts:
            vec = np.zeros(16)
            for word in text.lower().replace(".", "").split():
                vec[sum(map(ord, word)) % 16] += 1.0
            rows.append(vec / max(np.linalg.norm(vec), 1e-9))
        return torch.tensor(np.array(rows), dtype=torch.float32)


@pytest.fixture(scope="module")
def sequences():
    return [generate_sequence(seed, interaction=kind, split="seen")
            for seed, kind in ((0, "push"), (1, "push"), (2, "lift_carry"), (3, "rotate"), (5, "kick"))]


@pytest.fixture(scope="module")
def library(sequences):
    return MotionLibrary.from_sequences(sequences, _HashEncoder())


def test_library_knows_each_motions_type_and_object_size(library, sequences):
    assert library.interactions.tolist() == ["push", "push", "lift_carry", "rotate", "kick"]
    assert library.object_sizes.shape == (5, 3)
    np.testing.assert_allclose(library.object_sizes[2], object_size(sequences[2].object_mesh))
    assert (library.object_sizes[:, 0] >= library.object_sizes[:, 1]).all()


def test_an_object_is_sized_as_it_rests():
    """A 0.58 x 0.2 x 0.58 m slab standing on a 2 cm edge topples; retrieval sizes it as it rests
    (rest_pose: lying flat, 0.2 m high), where a hand must reach down to hold it."""
    import trimesh

    from genhoi_core.geometry.mesh import ObjectMesh
    from genhoi_core.geometry.rest_pose import rest_geometry

    slab = trimesh.creation.box(extents=(0.58, 0.2, 0.58))
    foot = slab.vertices[:, 2] < 0  # the bottom edge narrows to 2 cm at one side: it cannot stand on it
    slab.vertices[foot, 1] = np.where(slab.vertices[foot, 1] > 0, -0.08, -0.1)
    mesh = ObjectMesh.from_arrays(slab.vertices, slab.faces, name="slab").canonicalised()[0]
    np.testing.assert_allclose(object_size(mesh), [0.58, mesh.extent[1], 0.58], atol=1e-9)
    resting = object_size(mesh, rest_geometry(mesh).tilt)
    assert resting[2] < 0.25 and 0.58 <= resting[0] < 0.65  # on its slanted face


def test_retrieval_keeps_the_asked_type_and_prefers_the_closer_size(library, monkeypatch):
    from genhoi_core import motion_library

    query = _HashEncoder().encode(["push the box forward"])[0]
    ranked = library.ranked(query, interaction="push")
    assert [i for i, _, _ in ranked] == [1, 0]  # only pushes, by text ("Push the chair forward." first)
    assert library.ranked(query, interaction="push", size=library.object_sizes[1])[0][0] == 1
    # The two pushes' objects are 0.90 and 0.73 m tall: with size counting more than text, the size decides.
    monkeypatch.setattr(motion_library, "SIZE_WEIGHT", 5.0)
    assert library.ranked(query, interaction="push", size=library.object_sizes[0])[0][0] == 0
    motions = library.retrieve(query, num_frames=130, interaction="rotate", count=2)
    assert [m.metadata["library_index"] for m in motions] == [3, 3]  # one rotate: repeated
    assert motions[0].metadata["retrieved_interaction"] == "rotate" and motions[0].num_frames == 130
    everything = library.ranked(query, interaction="tip_over")  # a type the library lacks: all motions
    assert sorted(i for i, _, _ in everything) == [0, 1, 2, 3, 4]


def test_candidates_alternate_the_ranking_with_the_nearest_object_height(library):
    """Of N candidates, the second, fourth, ... are the best-ranked motions made for an object of the
    user's height: a hand that holds a 0.9 m chair's back is far above a 0.5 m crate."""
    import dataclasses

    query = _HashEncoder().encode(["push the box forward"])[0]
    size = np.array([0.5, 0.4, 0.45])  # metres: the user's object is low
    low = dataclasses.replace(library, object_sizes=library.object_sizes.copy())
    last = low.ranked(query, size=size)[-1][0]
    low.object_sizes[last] = [3.0, 3.0, 0.45]  # the motion ranked last: made for a wide object as low
    ranked = [i for i, _, _ in low.ranked(query, size=size)]
    assert len(ranked) == 5 and ranked[-1] == last  # still last: its other two sides are far off
    assert low.height_ranked(low.ranked(query, size=size), 0.45)[0][0] == last

    def picks(count, **options):
        return [m.metadata["library_index"] for m in low.retrieve(query, num_frames=10, size=size, count=count,
                                                                  **options)]

    assert picks(1) == ranked[:1]
    assert picks(3) == [ranked[0], last, ranked[1]]
    assert picks(3, by_height=False) == ranked[:3]  # a kick's candidates: the ranking alone


def test_typed_library_round_trips_and_version_1_files_still_load(library, tmp_path):
    path = tmp_path / "lib.npz"
    library.save(path)
    loaded = MotionLibrary.load(path)
    assert loaded.interactions.tolist() == library.interactions.tolist()
    np.testing.assert_allclose(loaded.object_sizes, library.object_sizes, rtol=1e-6)
    with np.load(path) as data:
        old = {k: data[k] for k in data.files if k not in ("interactions", "object_sizes", "foot_contacts")}
    old["version"] = np.array(1)
    np.savez(tmp_path / "v1.npz", **old)
    v1 = MotionLibrary.load(tmp_path / "v1.npz")
    assert v1.interactions is None and v1.foot_contacts is None and len(v1) == 5
    query = _HashEncoder().encode(["rotate it"])[0]
    assert len(v1.retrieve(query, num_frames=10, interaction="push", size=np.ones(3), count=3)) == 3
    bad = dict(old, version=np.array(2), interactions=np.array(["push"]), object_sizes=np.ones((1, 3)))
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(FileFormatError, match="interactions / object_sizes"):
        MotionLibrary.load(tmp_path / "bad.npz")


def test_a_kick_keeps_its_foot_and_contact_frames(library, sequences, tmp_path):
    """Format 3: the kicking foot and frames of each kick (the finishing stage places the object at that
    foot), -1s for every other motion; they reach the retrieved motion and survive a round trip."""
    foot, c0, c1 = sequences[4].metadata["foot_contact_interval"]
    assert foot in (0, 1) and 0 < c0 < c1 < 120
    assert library.foot_contacts.tolist() == [[-1, -1, -1]] * 4 + [[foot, c0, c1]]
    query = _HashEncoder().encode(["kick it"])[0]
    [kick] = library.retrieve(query, num_frames=120, interaction="kick")
    assert kick.metadata["library_foot_contact"] == [foot, c0, c1]
    [short] = library.retrieve(query, num_frames=c0, interaction="kick")  # the kick is past the end
    assert "library_foot_contact" not in short.metadata
    [push] = library.retrieve(query, num_frames=120, interaction="push")
    assert "library_foot_contact" not in push.metadata
    library.save(tmp_path / "lib.npz")
    assert MotionLibrary.load(tmp_path / "lib.npz").foot_contacts.tolist() == library.foot_contacts.tolist()
    with np.load(tmp_path / "lib.npz") as data:
        arrays = {k: data[k] for k in data.files}
    arrays["foot_contacts"] = arrays["foot_contacts"].copy()
    arrays["foot_contacts"][4] = [foot, c1, c0]  # contact ends before it starts
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(FileFormatError, match="foot_contacts"):
        MotionLibrary.load(tmp_path / "bad.npz")


def test_a_motion_done_with_the_other_hand_is_mirrored(tmp_path):
    """A one-hand carry whose own texts name one hand, asked for with the other: the retrieved motion is
    its mirror image (the other hand reaches); asked for with its own hand or none, it is the motion as
    stored. A kick asked for with the other foot is mirrored and kicks with that foot."""
    carry = next(s for s in (generate_sequence(seed, interaction="carry_one_hand", split="seen")
                             for seed in range(10)) if "left hand" in s.text)
    kick = generate_sequence(5, interaction="kick", split="seen")
    library = MotionLibrary.from_sequences([carry, kick], _HashEncoder())
    assert library.hand_side(0) == "left" and library.hand_side(1) is None
    query = _HashEncoder().encode(["carry it"])[0]
    [own] = library.retrieve(query, num_frames=120, interaction="carry_one_hand", hand="left")
    [plain] = library.retrieve(query, num_frames=120, interaction="carry_one_hand")
    [other] = library.retrieve(query, num_frames=120, interaction="carry_one_hand", hand="right")
    np.testing.assert_allclose(own.joints, carry.joints, atol=1e-5)
    np.testing.assert_allclose(plain.joints, carry.joints, atol=1e-5)
    assert not own.metadata["retrieval_mirrored"] and other.metadata["retrieval_mirrored"]
    lowest = lambda seq, hand: float(np.asarray(seq.joints)[:, hand, 2].min())  # noqa: E731
    assert lowest(other, 23) == pytest.approx(lowest(carry, 22), abs=1e-5)  # the right hand reaches as low
    assert lowest(other, 22) == pytest.approx(lowest(carry, 23), abs=1e-5)
    foot = kick.metadata["foot_contact_interval"][0]
    kick_query = _HashEncoder().encode(["kick it"])[0]
    [kicked] = library.retrieve(kick_query, num_frames=120, interaction="kick", foot=("right", "left")[foot])
    assert kicked.metadata["retrieval_mirrored"] and kicked.metadata["library_foot_contact"][0] == 1 - foot
    with pytest.raises(GenHOIError, match="hand must be one of"):
        library.retrieve(query, num_frames=120, hand="up")


def test_a_motion_done_with_the_asked_hand_is_taken_before_a_mirrored_one():
    """With carries of both hands in the library, a text naming the right hand gets the right-hand one,
    unmirrored, however the rest ranks: a mirror would also turn the rest round (a turn to the left
    becomes one to the right)."""
    carries = [generate_sequence(seed, interaction="carry_one_hand", split="seen") for seed in range(10)]
    left = next(s for s in carries if "left hand" in s.text)
    right = next(s for s in carries if "right hand" in s.text)
    library = MotionLibrary.from_sequences([left, right], _HashEncoder())
    for asked, expected in (("left", left), ("right", right)):
        [motion] = library.retrieve(_HashEncoder().encode([left.text])[0], num_frames=120,
                                    interaction="carry_one_hand", hand=asked)
        assert not motion.metadata["retrieval_mirrored"]
        np.testing.assert_allclose(motion.joints, expected.joints, atol=1e-5)


def test_an_extended_library_keeps_its_motions_and_retrieves_the_added_type(library, sequences, tmp_path):
    """A type random draws leave out (tip_over) is added to the shipped library without rebuilding it."""
    tip = MotionLibrary.from_sequences([generate_sequence(600, interaction="tip_over", split="seen")], _HashEncoder())
    extended = library.extended(tip)
    assert len(extended) == len(library) + 1 and extended.texts[:len(library.texts)] == library.texts
    np.testing.assert_array_equal(extended.root_pos[:len(library)], library.root_pos)
    assert set(extended.text_motion[len(library.texts):].tolist()) == {len(library)}
    assert extended.interactions[-1] == "tip_over" and tuple(extended.foot_contacts[-1]) == (-1, -1, -1)
    assert tuple(extended.foot_contacts[4]) == tuple(library.foot_contacts[4])  # the kick keeps its foot
    query = _HashEncoder().encode(["Tip the box over onto its side."])[0]
    (motion,) = extended.retrieve(query, num_frames=120, interaction="tip_over")
    assert motion.metadata["library_index"] == len(library)
    extended.save(tmp_path / "lib.npz")
    assert len(MotionLibrary.load(tmp_path / "lib.npz")) == len(library) + 1
    other = MotionLibrary.from_sequences(sequences[:1], _HashEncoder())
    other.fps = 25.0
    with pytest.raises(GenHOIError, match="cannot extend"):
        library.extended(other)


def test_a_motion_made_for_a_taller_object_counts_a_step_farther(library):
    """The arm reaches up from a lower hand, not down from a higher one: for a 0.13 m duck a motion made
    for a 0.06 m pole (7 cm lower) goes before one made for a 0.17 m ball (4 cm higher), which the plain
    distance would put first, and so does one for a 0.02 m tray (11 cm lower); one within half a step
    either way still ties with the text's ranking."""
    import dataclasses

    query = _HashEncoder().encode(["carry the duck"])[0]
    ranked = library.ranked(query)
    first, second = ranked[0][0], ranked[1][0]
    heights = dataclasses.replace(library, object_sizes=library.object_sizes.copy())
    heights.object_sizes[:, 2] = 2.0  # every other motion far off
    heights.object_sizes[first, 2], heights.object_sizes[second, 2] = 0.17, 0.06
    assert [i for i, _, _ in heights.height_ranked(ranked, 0.13)[:2]] == [second, first]
    heights.object_sizes[second, 2] = 0.02
    assert [i for i, _, _ in heights.height_ranked(ranked, 0.13)[:2]] == [second, first]
    heights.object_sizes[first, 2], heights.object_sizes[second, 2] = 0.15, 0.11  # both within 2.5 cm
    assert [i for i, _, _ in heights.height_ranked(ranked, 0.13)[:2]] == [first, second]
