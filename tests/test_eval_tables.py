"""`genhoi eval`: Tables 1-5 end to end on a tiny plan (shipped weights, untrained tiny ablations)."""

import json

import pytest
import torch

from genhoi_core.data import INTERACTIONS
from genhoi_core.data.build import build_dataset
from genhoi_core.errors import GenHOIError
from genhoi_core.evaluation.tables import (ABLATIONS, EvalPlan, EvalSplit, MAIN_ABLATION_ROWS, ensure_split,
                                           run_tables, tables_markdown, write_report)
from genhoi_core.models.contactdm import ContactDM, ContactDMConfig
from genhoi_core.representation import FEATURE_DIM, FeatureNormalizer
from genhoi_core.training.checkpoint import save_checkpoint
from genhoi_core.training.contactdm import apply_variant

_VARIANTS = {"k1": "k1", "k3": "k3", "k5": "full", "k8": "k8", "uniform": "uniform", "additive": "additive",
             "wo_ca_reference": "full", "wo_ca_keyframes": "wo_ca_keyframes"}


def _tiny_ablations(root):
    torch.manual_seed(0)
    norm = FeatureNormalizer(mean=torch.zeros(FEATURE_DIM), std=torch.ones(FEATURE_DIM))
    for name in (*ABLATIONS, *MAIN_ABLATION_ROWS):
        config = apply_variant(ContactDMConfig.small(d_model=32, num_layers=1, num_heads=2, contact_feature_dim=32),
                               _VARIANTS[name])
        save_checkpoint(root / name, model=ContactDM(config), config=config, kind="contactdm", normalizer=norm,
                        step=0)
    return root


def test_plan_is_checked():
    with pytest.raises(GenHOIError, match="num_sequences must be in"):
        EvalPlan(num_sequences=1)
    with pytest.raises(GenHOIError, match="ablation_splits must be among"):
        EvalPlan(ablation_splits=("kitchen",))
    with pytest.raises(GenHOIError, match="unknown interaction type"):
        EvalPlan(interactions=("juggle",))
    with pytest.raises(GenHOIError, match="candidates must be an integer"):
        EvalPlan(candidates=0)
    quick = EvalPlan.quick()
    assert quick.num_sequences < EvalPlan().num_sequences and quick.ablation_splits == ("unseen",)


def test_a_split_built_from_other_settings_is_refused(tmp_path):
    build_dataset(tmp_path / "test_seen", num=2, seed=7, split="seen", workers=1)
    with pytest.raises(GenHOIError, match="seed 7"):
        ensure_split(tmp_path, EvalSplit("seen", "seen", 1), 2)


def test_a_plan_restricted_to_some_types_evaluates_only_those(tmp_path):
    from genhoi_core.data.store import HOIStore

    plan = EvalPlan(num_sequences=2, reference_sequences=6, steps=1, ablation_splits=(), interactions=("push", "pull"),
                    candidates=1, finishing=False)
    store = HOIStore(ensure_split(tmp_path, EvalSplit("seen", "seen", 1), 6))
    from genhoi_core.evaluation.tables import TableRunner
    from genhoi_core.pipeline import GenHOIPipeline

    runner = TableRunner(GenHOIPipeline.from_pretrained(), plan=plan, progress=False)
    wanted = [r.interaction for r in store.records if r.interaction in ("push", "pull")][:2]
    rows = runner.evaluate_split("seen", store)
    assert rows["genhoi"]["num_sequences"] == len(wanted) >= 1
    assert sum(v["count"] for v in rows["genhoi"]["compliance_by_type"].values()) == len(wanted)
    assert set(rows["genhoi"]["compliance_by_type"]) <= {"push", "pull"}


def test_tables_one_to_five_end_to_end(tmp_path):
    plan = EvalPlan(num_sequences=2, reference_sequences=3, steps=2, ablation_splits=("unseen",))
    report = run_tables(plan, data_dir=tmp_path / "data", ablation_dir=_tiny_ablations(tmp_path / "abl"),
                        progress=False)
    assert set(report["results"]) == {"seen", "unseen", "cross_dataset"}
    assert report["ablation_variants"] == sorted((*ABLATIONS, *MAIN_ABLATION_ROWS)) and report["has_motion_metrics"]
    for split, rows in report["results"].items():
        # the paper's w/o CA and its equal-budget reference are rows of Tables 1-3: every split
        expected = {"genhoi", "genhoi_gt", "wo_ca", "interpolation", *MAIN_ABLATION_ROWS} | \
            (set(ABLATIONS) if split == "unseen" else set())
        assert set(rows) == expected
        for row in rows.values():
            assert row["num_sequences"] == 2
            assert 0.0 <= row["mean"]["r_precision_top3"] <= 1.0 and row["mean"]["fid"] >= 0.0
        # interpolation keeps the ground-truth human exactly
        assert rows["interpolation"]["mean"]["mpjpe_cm"] == pytest.approx(0.0, abs=1e-6)
        for row in rows.values():  # CHOIS-floor FS beside the z = 0 one, symmetric O_obj, text compliance
            mean = row["mean"]
            assert mean["foot_sliding_chois_cm"] >= 0.0 and mean["foot_sliding_cm"] >= 0.0
            assert 0.0 <= mean["o_obj_sym"] <= mean["o_obj"] + 1e-9
            assert 0.0 <= mean["text_compliance"] <= 1.0
            by_type = row["compliance_by_type"]
            assert sum(v["count"] for v in by_type.values()) == 2 and set(by_type) <= set(INTERACTIONS)
        gt_comp = report["ground_truth_compliance"][split]
        assert sum(v["count"] for v in gt_comp.values()) == 2
        assert all(v["rate"] == 1.0 for v in gt_comp.values())  # the rules hold on the generator's data
    # the split was built deterministically from its seed
    assert json.loads((tmp_path / "data" / "test_unseen" / "manifest.json").read_text())["seed"] == 2

    json_path, md_path = write_report(report, tmp_path / "out", command="genhoi eval --out out")
    text = md_path.read_text()
    for title in ("Table 1", "Table 2", "Table 3", "Table 4", "Table 5", "genhoi eval --out out"):
        assert title in text
    assert "K = 8" in text and "uniform sampling + cross-attention" in text
    table1 = text.split("### Table 1")[1].split("### Table 2")[0]
    assert "GenHOI w/o CA (no contact-aware encoder; stage-1 keyframes)" in table1
    assert "text + object prior (no keyframes" in table1
    assert "FS (cm, CHOIS floor)" in text and "FS (cm, z = 0)" in text and "O_obj (sym.)" in text
    assert text.count("Text compliance per interaction type") == 3 and "ground truth (the rule" in text
    assert json.loads(json_path.read_text())["plan"]["num_sequences"] == 2
    # one GenHOI row per split in each of: Tables 1-3, physical plausibility, text compliance per type
    assert tables_markdown(report, command="x").count("| GenHOI (full) |") == 9


@pytest.mark.parametrize("argv,message", [
    (["eval"], "genhoi eval needs --out DIR"),
    (["eval", "--out", "unused", "--num-sequences", "1"], "num_sequences must be in [2, reference_sequences=200]"),
    (["eval", "--out", "unused", "--interactions", "push,juggle"], "unknown interaction type(s) ['juggle']"),
])
def test_cli_refuses_bad_plans_with_one_line(argv, message, capsys, tmp_path, monkeypatch):
    from genhoi_core.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "unused").exists()  # refused before building any split
