"""genhoi eval plausibility: the held-out set and the per-set summary, with a tiny untrained pipeline."""

import numpy as np
import pytest
import torch

from genhoi_core.evaluation import plausibility as plaus
from genhoi_core.evaluation.heldout import EXTENT_RANGE_M, PROMPTS, heldout_items
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.models.anchornet import AnchorNet, AnchorNetConfig
from genhoi_core.models.contactdm import ContactDM, ContactDMConfig
from genhoi_core.models.guidance import GuidanceConfig
from genhoi_core.pipeline import GenHOIPipeline, SamplerOptions
from genhoi_core.representation import FEATURE_DIM, FeatureNormalizer


@pytest.fixture(scope="module")
def heldout(tmp_path_factory):
    return heldout_items(tmp_path_factory.mktemp("heldout"), per_object=3)


def test_heldout_set_covers_every_type_with_user_mesh_files(heldout):
    objects = {it.obj.name: it.obj for it in heldout}
    assert len(objects) == 16 and len(heldout) == 48
    assert {it.interaction for it in heldout} == set(PROMPTS)
    assert {p.path.suffix for p in objects.values()} == {".obj", ".stl"}
    for obj in objects.values():
        mesh = ObjectMesh.load(obj.path)  # the file a user would pass
        assert EXTENT_RANGE_M[0] - 1e-6 <= mesh.max_extent <= EXTENT_RANGE_M[1] + 1e-6
    # None of them is a library or split object: their names are ours, the random_urdfs ones are >= 500.
    assert all(int(n.split("_")[1]) >= 500 for n in objects if n.startswith("random_"))


FAST = SamplerOptions(steps=4, guidance=GuidanceConfig(last_steps=1, iterations=1))


def test_run_reports_every_result_and_summarises_per_set(heldout):
    torch.manual_seed(0)
    norm = FeatureNormalizer(mean=torch.zeros(FEATURE_DIM), std=torch.ones(FEATURE_DIM))
    tiny = dict(d_model=32, num_layers=1, num_heads=2, contact_feature_dim=32)
    pipe = GenHOIPipeline(anchornet=AnchorNet(AnchorNetConfig.small(feature_dim=32, hidden_dim=32)),
                          contactdm=ContactDM(ContactDMConfig.small(**tiny)), contactdm_normalizer=norm,
                          prior=ContactDM(ContactDMConfig.without_contact_awareness(**tiny)), prior_normalizer=norm)
    items = plaus.heldout_plausibility_items(heldout[0].obj.path.parent, per_object=1)[:2]
    seen = []
    report = plaus.run(pipe, items, candidates=2, sampler=FAST,
                       progress=lambda done, total, row: seen.append((done, total)))
    assert seen == [(1, 2), (2, 2)]
    rows = report["rows"]
    assert [r["object"] for r in rows] == [items[0].object_name, items[1].object_name]
    assert all(r["candidates_plausible"] in (0, 1, 2) for r in rows)
    assert all(r["bone_length_range_cm"] < 0.1 for r in rows)  # the finished body is one body
    summary = report["sets"]["heldout"]
    assert summary["count"] == 2 and summary["plausible"] == np.mean([r["plausible"] for r in rows])
    assert all(r["read_as"] in PROMPTS or r["read_as"] in ("tip_over", "place_at_height") for r in rows)
    assert summary["text_read_correctly"] == np.mean([r["read_as"] == r["kind"] for r in rows])
    assert summary["plausible_and_follows_text"] <= min(summary["plausible"], summary["follows_text"])
    text = plaus.markdown(report, command="genhoi eval plausibility --out x")
    assert "| heldout | 2 |" in text and "best of 2" in text


def test_one_type_alone_every_heldout_object_and_generated_split_sequences(heldout):
    """`--interaction tip_over`: the built splits hold no tip_over (random draws leave it out), so its split
    items are made for it by the generator on that split's objects; every held-out object gets its prompt."""
    from genhoi_core.data.objects import split_object_names
    from genhoi_core.errors import GenHOIError
    from genhoi_core.evaluation.heldout import EXTRA_PROMPTS
    from genhoi_core.evaluation.tables import TEST_SPLITS

    directory = heldout[0].obj.path.parent
    items = plaus.heldout_plausibility_items(directory, interaction="tip_over", seed=5)
    assert len(items) == 16 and {it.kind for it in items} == {"tip_over"}
    assert items[0].text == EXTRA_PROMPTS["tip_over"].format(noun=heldout[0].obj.noun) and items[3].seed == 8
    with pytest.raises(GenHOIError, match="no held-out prompt for 'juggle'"):
        heldout_items(directory, interaction="juggle")
    place = heldout_items(directory, interaction="place_at_height")  # every type has a held-out prompt now
    assert {it.interaction for it in place} == {"place_at_height"} and "cabinet" in place[0].text
    unseen = next(s for s in TEST_SPLITS if s.name == "unseen")
    (item,) = plaus.generated_items("unseen", unseen, "tip_over", 1, seed=3)
    assert item.kind == "tip_over" and item.seed == 3 and item.set_name == "unseen"
    assert item.object_name in split_object_names("unseen")
    assert "over" in item.text.lower() and item.mesh.num_vertices > 0
