"""Dataset build + torch views on a tiny generated dataset."""

import json

import numpy as np
import pytest
import torch

from genhoi_core import representation as rep
from genhoi_core.data.build import build_dataset
from genhoi_core.data.dataset import (CA_HUMAN_POINTS, CA_OBJECT_POINTS, AnchorFrameDataset, ContactDMDataset,
                                      contact_point_set)
from genhoi_core.data.store import HOIStore
from genhoi_core.errors import FileFormatError, GenHOIError


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    build_dataset(out, num=6, seed=7, workers=1, progress=False)
    return HOIStore(out)


@pytest.fixture(scope="module")
def embeddings(store):
    gen = torch.Generator().manual_seed(0)
    return {t: torch.randn(384, generator=gen) for t in store.all_texts()}


def test_build_is_deterministic_and_independent_of_workers(store, tmp_path):
    build_dataset(tmp_path / "again", num=6, seed=7, workers=2, progress=False)
    again = HOIStore(tmp_path / "again")
    assert [r.seed for r in again.records] == [r.seed for r in store.records]
    for i in range(6):
        a, b = store.sequence(i), again.sequence(i)
        assert np.array_equal(a.joints, b.joints) and a.text == b.text
    manifest = json.loads((tmp_path / "again" / "manifest.json").read_text())
    assert manifest["num_sequences"] == 6 and manifest["format_version"] == 1


def test_a_kick_keeps_its_foot_and_contact_frames(store):
    """The index records the kicking foot and frames (the motion library needs them), only for kicks."""
    for i, record in enumerate(store.records):
        seq = store.sequence(i)
        if record.interaction == "kick":
            foot, c0, c1 = record.foot_contact_interval
            assert foot in (0, 1) and 0 < c0 < c1 < 120
            assert seq.metadata["foot_contact_interval"] == [foot, c0, c1]
        else:
            assert record.foot_contact_interval is None and "foot_contact_interval" not in seq.metadata
    assert any(r.interaction == "kick" for r in store.records)


def test_store_refuses_non_datasets(tmp_path):
    with pytest.raises(FileFormatError, match="not a genhoi dataset"):
        HOIStore(tmp_path)


def test_unwritable_output_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(FileFormatError, match="cannot write the dataset"):
        build_dataset(blocker / "sub", num=1, workers=1, progress=False)


def test_contactdm_items(store, embeddings):
    dataset = ContactDMDataset(store, text_embeddings=embeddings, num_keyframes=5)
    item = dataset[0]
    assert item["x0"].shape == (120, rep.FEATURE_DIM)
    assert item["keyframes"].tolist() == [20, 40, 60, 80, 100]
    assert item["bps"].shape == (1024 * 3,) and item["text_emb"].shape == (384,)
    points = item["contact_points"]
    assert points.shape == (5, CA_OBJECT_POINTS + CA_HUMAN_POINTS, 4)
    assert torch.all(points[:, :CA_OBJECT_POINTS, 3] == 0) and torch.all(points[:, CA_OBJECT_POINTS:, 3] == 1)
    # Normalised features: roughly zero mean, unit spread over the dataset.
    stacked = torch.stack([dataset[i]["x0"][:, rep.HUMAN] for i in range(len(dataset))])
    assert abs(float(stacked.mean())) < 0.2 and 0.5 < float(stacked.std()) < 1.5


def test_knn_keeps_the_human_points_nearest_the_object():
    gen = torch.Generator().manual_seed(0)
    human = torch.rand(1, 3000, 3, generator=gen)
    obj = torch.zeros(1, 500, 3) + torch.tensor([0.0, 0.0, 0.0])
    chosen = contact_point_set(human, obj, num_human=100)[0, 500:, :3]
    nearest = human[0][human[0].norm(dim=1).argsort()[:100]]
    assert torch.allclose(chosen.norm(dim=1).sort().values, nearest.norm(dim=1).sort().values)
    uniform = contact_point_set(human, obj, num_human=100, sampling="uniform", generator=gen)[0, 500:, :3]
    assert uniform.norm(dim=1).mean() > chosen.norm(dim=1).mean() + 0.3


def test_single_frame_view_samples_10_fps_in_the_pose_frame(store, embeddings):
    view = AnchorFrameDataset(store, text_embeddings=embeddings)
    assert len(view) == 6 * 40  # 120 frames at 30 fps -> 40 frames at 10 fps
    item = view[7]
    assert item["human_points"].shape == (4096, 3) and item["object_keypoints"].shape == (1500, 3)
    # Pose frame: the pelvis is above the origin.
    s_i, t = view.samples[7]
    frame = view.pose_frame(s_i, t)
    pelvis = frame.to_canonical_points(store.sequence(s_i).root_pos[t])
    assert np.allclose(pelvis[:2], 0, atol=1e-5)
    rot = item["object_rot"].double()
    assert torch.allclose(rot @ rot.T, torch.eye(3, dtype=torch.float64), atol=1e-5)


def test_a_build_can_draw_from_other_types_and_keeps_the_support(tmp_path):
    """``interactions`` sets the draw; a placed object's support survives the index, so the MuJoCo
    check of a loaded sequence sees the shelf it rests on."""
    from genhoi_core.geometry.support import SupportBox
    from genhoi_core.simulation import check_plausibility

    manifest = build_dataset(tmp_path, num=1, seed=0, workers=1, progress=False,
                             interactions=("place_at_height",))
    assert manifest["interactions"] == ["place_at_height"]
    store = HOIStore(tmp_path)
    assert store.records[0].interaction == "place_at_height"
    seq = store.sequence(0)
    box = SupportBox.of(seq)
    assert box is not None and 0.2 <= box.top_m <= 0.6
    assert check_plausibility(seq).verdict == "plausible"
    del seq.metadata["support"]
    assert check_plausibility(seq).verdict != "plausible"  # without it the object floats where it was set


def test_default_build_records_no_draw_set_and_refuses_unknown_types(store, tmp_path):
    assert "interactions" not in json.loads((store.root / "manifest.json").read_text())
    assert all(r.support is None for r in store.records)
    with pytest.raises(GenHOIError, match="non-empty subset"):
        build_dataset(tmp_path, num=1, workers=1, progress=False, interactions=("juggle",))


@pytest.mark.parametrize("names", ["juggle", "push,juggle", ","])
def test_cli_unknown_interactions_are_a_one_line_error(tmp_path, capsys, names):
    from genhoi_core.cli import main

    with pytest.raises(SystemExit) as exit_info:  # argparse's usage error, before anything is generated
        main(["data", "build", "--out", str(tmp_path / "d"), "--num", "1", "--interactions", names])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--interactions" in err and "Traceback" not in err
    assert not (tmp_path / "d").exists()


def test_cli_all_interactions_are_every_registered_type():
    from genhoi_core.cli.data import _type_names
    from genhoi_core.data.types import INTERACTIONS

    assert _type_names("all") == INTERACTIONS
    assert _type_names("kick, push") == ("push", "kick")  # registration order, whatever the spelling
