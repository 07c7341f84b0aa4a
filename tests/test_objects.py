import numpy as np
import pytest

from genhoi_core.data import objects as O
from genhoi_core.data.types import get_type
from genhoi_core.errors import GenHOIError


def test_splits_are_disjoint():
    names = {split: set(O.split_object_names(split)) for split in O.SPLITS}
    assert not names["seen"] & names["unseen"]
    assert not names["seen"] & names["cross_dataset"]
    assert not names["unseen"] & names["cross_dataset"]
    cats = {split: set(O.split_categories(split)) for split in O.SPLITS}
    assert not cats["seen"] & cats["unseen"]
    # sampling never leaves its split
    rng = np.random.default_rng(0)
    for split in ("seen", "unseen"):
        for _ in range(40):
            obj = O.sample_object(split, rng)
            assert obj.split == split and obj.name in names[split]


def test_random_urdf_indices_stay_below_500():
    idx = [int(n[len("pb_random_"):]) for n in O.split_object_names("cross_dataset") if n.startswith("pb_random_")]
    assert len(idx) == 500 and max(idx) == 499 and min(idx) == 0
    rng = np.random.default_rng(1)
    drawn = [O.sample_object_name("cross_dataset", rng) for _ in range(2000)]
    rand = [int(n[len("pb_random_"):]) for n in drawn if n.startswith("pb_random_")]
    assert len(rand) > 500 and max(rand) < 500
    assert set(drawn) <= set(O.split_object_names("cross_dataset"))
    with pytest.raises(GenHOIError):
        O.get_object("pb_random_500")
    with pytest.raises(GenHOIError):
        O.get_object("pb_random_999")


def test_sampling_is_deterministic():
    a = [O.sample_object("seen", np.random.default_rng(5)).name for _ in range(3)]
    assert len(set(a)) == 1
    seq1 = [O.sample_object("unseen", r).name for r in [np.random.default_rng(9)] for _ in range(6)]
    seq2 = [O.sample_object("unseen", r).name for r in [np.random.default_rng(9)] for _ in range(6)]
    assert seq1 == seq2


@pytest.mark.parametrize("category", O.SEEN_CATEGORIES + O.UNSEEN_CATEGORIES)
def test_procedural_objects_are_centred_metric_meshes(category):
    for index in (0, 7):
        obj = O.procedural_object(category, index)
        v = obj.vertices
        assert np.allclose(obj.mesh.centroid(), 0.0, atol=1e-6)  # canonical frame = centroid
        assert 0.1 <= obj.extent.max() <= 1.6  # metres, handleable
        # analytic SDF agrees with the mesh SDF away from facets (sample surface points)
        pts, nrm = obj.candidates()
        assert len(pts) > 100
        probe = pts[:200] + 0.02 * nrm[:200]
        analytic = obj.sdf(probe)
        mesh_sd = np.asarray(obj.mesh.signed_distance(probe))
        assert np.abs(analytic - mesh_sd).max() < 0.005
        assert obj.uri == f"genhoi://library/{obj.name}"
        assert obj.mass in ("small", "large") and obj.interactions and obj.nouns
        assert np.isclose(-v[:, 2].min(), obj.rest_height(np.eye(3)))


def test_size_variation_within_a_category():
    ext = np.array([O.procedural_object("box", i).extent for i in range(O.INSTANCES_PER_CATEGORY)])
    assert (ext.max(0) - ext.min(0)).min() > 0.1


@pytest.mark.parametrize("name", ["pb_table", "pb_duck", "pb_jenga", "pb_random_007", "pb_random_499"])
def test_cross_dataset_objects_are_rescaled(name):
    obj = O.get_object(name)
    lo, hi = O.CROSS_EXTENT_RANGE
    assert lo - 1e-6 <= obj.extent.max() <= hi + 1e-6
    assert obj.split == "cross_dataset" and "pybullet_data" in obj.uri
    assert np.allclose(obj.mesh.centroid(), 0.0, atol=1e-6)
    pts, nrm = obj.candidates()
    assert len(pts) > 50 and np.allclose(np.linalg.norm(nrm, axis=1), 1.0)


@pytest.mark.parametrize("name", ["pb_random_212", "pb_random_391", "pb_duck", "pb_random_300"])
def test_cross_dataset_objects_are_loaded_as_they_rest(name):
    """Standing as its file has it, random_urdfs 212 (a 0.58 m slab on a 0.2 m edge) and 391 topple in
    MuJoCo before anyone touches them; loaded, each is in its stable pose, so what the generator
    shows at rest stays at rest, and its interactions are chosen for its resting height."""
    from genhoi_core.geometry.rest_pose import rest_geometry

    obj = O.get_object(name)
    tilt = rest_geometry(obj.mesh).tilt
    np.testing.assert_allclose(tilt[2], [0.0, 0.0, 1.0], atol=1e-6)  # at most a turn about the vertical
    if name == "pb_random_212":
        np.testing.assert_allclose(sorted(obj.extent), [0.2, 0.58, 0.58], atol=0.01)
        assert obj.extent[2] == pytest.approx(0.2, abs=0.01)  # lies flat: no one-hand drag (too low)
        assert not get_type("drag_one_hand").supports(obj)


def test_a_pybullet_file_without_a_usable_mesh_is_skipped_by_the_sampler(monkeypatch):
    from genhoi_core.data import objects as O

    with pytest.raises(O.UnusableObjectError, match="168"):
        O.cross_dataset_object("pb_random_168")  # loads as an empty mesh
    names = iter(["pb_random_168", "pb_random_001"])
    monkeypatch.setattr(O, "sample_object_name", lambda split, rng: next(names))
    assert O.sample_object("cross_dataset", 0).name == "pb_random_001"


def test_a_type_few_objects_take_searches_the_whole_split(monkeypatch):
    """Turned into their rest poses, few cross-dataset objects stand 0.5 m tall for a one-hand drag;
    when the random draws find none, the split is searched in an rng-drawn order (deterministic)."""
    monkeypatch.setattr(O, "_RANDOM_DRAWS", 0)
    first = O.sample_object("seen", 7, interaction="drag_one_hand")
    assert "drag_one_hand" in first.interactions
    assert O.sample_object("seen", 7, interaction="drag_one_hand").name == first.name
    with pytest.raises(GenHOIError, match="supports interaction"):
        O.sample_object("seen", 7, interaction="no_such_type")
