"""genhoi batch: SPEC expansion, the index, and real local-Ray runs with tiny models.

The Ray tests start one private local Ray (2 CPUs) for the module, and tiny
random-weight checkpoints (written with save_checkpoint, loaded by the workers
with from_pretrained): the plumbing is real, the sequences are not meant to be good.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from genhoi_core.batch import (BatchIndex, BatchSpecError, RunnerConfig, export_flat, iter_sequences, load_flat,
                               load_spec, read_index, run_batch, write_report)
from genhoi_core.batch.spec import BatchOptions
from genhoi_core.errors import FileFormatError, GenHOIError
from genhoi_core.sequence import HOISequence

ROOT = Path(__file__).resolve().parents[1]
OPTIONS = "options: {frames: 30, steps: 2}\n"  # short and cheap: plumbing, not quality


def _write_box(path: Path, size=(0.4, 0.3, 0.3)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(size).export(path)
    return path


def _spec(tmp_path: Path, body: str, name: str = "spec.yaml") -> Path:
    path = tmp_path / name
    path.write_text(body)
    return path


# ------------------------------------------------------------------ SPEC (no Ray)

def test_spec_expands_globs_nouns_and_seeds(tmp_path):
    _write_box(tmp_path / "meshes" / "big_box.obj")
    _write_box(tmp_path / "meshes" / "crate.obj", (0.3, 0.3, 0.3))
    spec = load_spec(_spec(tmp_path, "objects: ['meshes/*.obj', {path: meshes/crate.obj, noun: tote}]\n"
                                     "prompts: ['lift the {noun}', 'push it']\ncount: 2\n" + OPTIONS))
    # 3 object entries x 2 prompts x 2 seeds, less "push it" on crate.obj a second time (same mesh, same text).
    assert len(spec.items) == 10 and len({i.key for i in spec.items}) == 10
    assert spec.options == BatchOptions(frames=30, steps=2)
    first = spec.items[0]
    assert (first.object_name, first.prompt, first.seed) == ("big_box", "lift the big box", 0)
    assert Path(first.object_path).is_absolute()
    assert {i.prompt for i in spec.items if i.object_name == "crate"} == {"lift the crate", "lift the tote",
                                                                          "push it"}
    # The same item in another run (or another SPEC) has the same key; the seed and the options enter it.
    again = load_spec(_spec(tmp_path, "objects: [meshes/big_box.obj]\nprompts: ['lift the {noun}']\nseeds: [1]\n"
                                      + OPTIONS, "other.yaml"))
    assert again.items[0].key == spec.items[1].key
    other_options = load_spec(_spec(tmp_path, "objects: [meshes/big_box.obj]\nprompts: ['lift the {noun}']\n"
                                              "seeds: [1]\noptions: {frames: 31, steps: 2}\n", "o.yaml"))
    assert other_options.items[0].key != again.items[0].key


def test_jsonl_spec_groups_are_merged_without_repeats(tmp_path):
    _write_box(tmp_path / "box.obj")
    group = {"objects": ["box.obj"], "prompts": ["lift the {noun}"], "seeds": [0, 1], "options": {"steps": 2}}
    lines = [json.dumps(group), "", json.dumps(dict(group, seeds=[1, 2]))]
    spec = load_spec(_spec(tmp_path, "\n".join(lines), "spec.jsonl"))
    assert [i.seed for i in spec.items] == [0, 1, 2]


@pytest.mark.parametrize("body, message", [
    ("prompts: [x]\n", "needs objects and prompts"),
    ("objects: [nothing/*.obj]\nprompts: [x]\n", "matches no file"),
    ("objects: [box.obj]\nprompts: []\n", "prompts must be a non-empty list"),
    ("objects: [box.obj]\nprompts: [x]\nseeds: [-1]\n", "seeds must be"),
    ("objects: [box.obj]\nprompts: [x]\nseeds: [1]\ncount: 2\n", "either seeds or count"),
    ("objects: [box.obj]\nprompts: [x]\noptions: {speed: 2}\n", "unknown option"),
    ("objects: [box.obj]\nprompts: [x]\noptions: {sampler: euler}\n", "options.sampler"),
    ("objects: [box.obj]\nprompts: [x]\nextra: 1\n", "unknown key"),
    ("objects: [box.obj\n", "not valid YAML"),
])
def test_bad_specs_are_refused_with_a_reason(tmp_path, body, message):
    _write_box(tmp_path / "box.obj")
    with pytest.raises(BatchSpecError, match=message):
        load_spec(_spec(tmp_path, body))


def test_jsonl_groups_must_share_options(tmp_path):
    _write_box(tmp_path / "box.obj")
    lines = [json.dumps({"objects": ["box.obj"], "prompts": ["a"], "options": {"steps": s}}) for s in (2, 3)]
    with pytest.raises(BatchSpecError, match="same options"):
        load_spec(_spec(tmp_path, "\n".join(lines), "spec.jsonl"))


# ------------------------------------------------------------------ index (no Ray)

def _row(key, status="kept"):
    return {"key": key, "status": status, "object": "box", "prompt": "p", "seed": 0}


def test_index_skips_a_torn_last_line_and_compacts_to_one_row_per_key(tmp_path):
    index = BatchIndex(tmp_path)
    for row in (_row("a"), _row("b", "failed"), _row("b", "discarded"), _row("c", "failed")):
        index.append(row)
    with open(tmp_path / "index.jsonl", "a") as stream:
        stream.write('{"key": "d", "sta')  # a run killed in the middle of a write
    reopened = BatchIndex(tmp_path)
    assert reopened.finished() == {"a", "b"}  # c failed: a later run retries it; d never finished
    reopened.compact(["c", "b", "a"])
    rows = read_index(tmp_path / "index.jsonl")
    assert [(r["key"], r["status"]) for r in rows] == [("c", "failed"), ("b", "discarded"), ("a", "kept")]
    (tmp_path / "index.jsonl").write_text('{"key": "a", "status": "kept"}\nnot json\n{"key": "b", "status": "kept"}\n')
    with pytest.raises(FileFormatError, match=":2 is not a JSON row"):
        read_index(tmp_path / "index.jsonl")


def test_cli_refuses_a_foreign_or_other_spec_out_folder(tmp_path, capsys):
    from genhoi_core.cli import main

    _write_box(tmp_path / "box.obj")
    spec = _spec(tmp_path, "objects: [box.obj]\nprompts: [lift it]\n")
    foreign = tmp_path / "photos"
    foreign.mkdir()
    (foreign / "cat.jpg").write_text("x")
    assert main(["batch", str(spec), "--out", str(foreign)]) == 2
    assert "not a genhoi batch output" in capsys.readouterr().err
    other = tmp_path / "other"
    other.mkdir()
    (other / "batch.json").write_text(json.dumps({"spec": "elsewhere.yaml", "spec_sha256": "0" * 64}))
    assert main(["batch", str(spec), "--out", str(other)]) == 2
    assert "another SPEC" in capsys.readouterr().err
    assert main(["batch", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "new")]) == 2
    assert "does not exist" in capsys.readouterr().err and not (tmp_path / "new").exists()


# ------------------------------------------------------------------ local Ray, tiny models

@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory):
    from genhoi_core.models.anchornet import AnchorNet, AnchorNetConfig
    from genhoi_core.models.contactdm import ContactDM, ContactDMConfig
    from genhoi_core.representation import FEATURE_DIM, FeatureNormalizer
    from genhoi_core.training.checkpoint import save_checkpoint

    torch.manual_seed(0)
    root = tmp_path_factory.mktemp("tiny_weights")
    tiny = dict(d_model=32, num_layers=1, num_heads=2, contact_feature_dim=32)
    norm = FeatureNormalizer(mean=torch.zeros(FEATURE_DIM), std=torch.ones(FEATURE_DIM))
    anchor = AnchorNetConfig.small(feature_dim=32, hidden_dim=32)
    dm, prior = ContactDMConfig.small(**tiny), ContactDMConfig.without_contact_awareness(**tiny)
    save_checkpoint(root / "anchornet_small", model=AnchorNet(anchor), config=anchor, kind="anchornet", step=0)
    save_checkpoint(root / "contactdm_small", model=ContactDM(dm), config=dm, kind="contactdm", normalizer=norm,
                    step=0)
    save_checkpoint(root / "prior_small", model=ContactDM(prior), config=prior, kind="prior", normalizer=norm,
                    step=0)
    return root


@pytest.fixture(scope="module")
def local_ray():
    import ray

    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    try:
        yield ray
    finally:
        ray.shutdown()


def test_killed_run_resumes_to_exactly_one_row_per_item(tmp_path, tiny_weights, local_ray):
    _write_box(tmp_path / "box.obj")
    spec_path = _spec(tmp_path, "objects: [box.obj]\nprompts: ['lift the {noun}', 'push the {noun}']\ncount: 2\n"
                                + OPTIONS)
    out = tmp_path / "out"
    # A real kill: the CLI in its own process (its own local Ray), SIGKILLed once the first row is in.
    proc = subprocess.Popen([sys.executable, "-m", "genhoi_core.cli", "batch", str(spec_path), "--out", str(out),
                             "--keep", "all", "--workers", "1", "--chunk", "1", "--weights", str(tiny_weights),
                             "--no-report"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    index = out / "index.jsonl"
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if index.exists() and index.read_text().count("\n") >= 1:
                break
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and the local Ray it started
        output = proc.communicate()[0]
    before = read_index(index)
    assert 1 <= len(before) < 4, output
    spec = load_spec(spec_path)
    with open(index, "a") as stream:
        stream.write('{"key": "' + spec.items[-1].key + '", "status": "ke')  # killed mid-append as well
    rows_seen = []
    summary = run_batch(spec, out, RunnerConfig(keep="all", chunk_size=1, weights_dir=str(tiny_weights), mcap=True),
                        on_item=rows_seen.append)
    assert summary.skipped == len(before) and summary.done == 4 - len(before) == len(rows_seen)
    rows = read_index(index)
    assert [r["key"] for r in rows] == [i.key for i in spec.items]  # exactly one row per item, in SPEC order
    assert {r["key"] for r in before} & {r["key"] for r in rows_seen} == set()  # nothing done twice
    assert all(r["mcap"] is None for r in before) and all((out / r["mcap"]).is_file() for r in rows_seen)
    for row in rows:
        assert row["status"] == "kept" and row["verdict"] in ("plausible", "implausible")
        assert set(row["metrics"]) >= {"max_penetration_cm", "tracking_position_error_mean_cm"}
        assert (out / row["thumbnail"]).is_file()
    loaded = list(iter_sequences(out))
    assert len(loaded) == 4 and all(isinstance(s, HOISequence) and s.num_frames == 30 for _, s in loaded)
    assert loaded[0][1].text == "lift the box" and loaded[0][1].object_mesh is not None
    flat = load_flat(export_flat(out))
    assert flat["joints"].shape == (4, 30, 24, 3) and flat["local_rot"].shape == (4, 30, 22, 3, 3)
    assert flat["object_quat_xyzw"].shape == (4, 30, 4) and list(flat["num_frames"]) == [30] * 4
    assert np.allclose(flat["joints"][2], loaded[2][1].joints, atol=1e-6)
    assert [r["key"] for r in flat["items"]] == [r["key"] for r in rows]
    page = write_report(out).read_text()
    assert "4 items: 4 kept" in page and "plausible_by_object.png" in page and (out / "report" /
                                                                                "penetration_hist.png").is_file()
    # A third run has nothing left to do.
    assert run_batch(spec, out, RunnerConfig(weights_dir=str(tiny_weights))).skipped == 4


def test_dead_worker_is_replaced_and_its_task_retried(tmp_path, tiny_weights, local_ray):
    _write_box(tmp_path / "box.obj")
    (tmp_path / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    spec = load_spec(_spec(tmp_path, "objects: [box.obj, flat.obj]\nprompts: ['lift the {noun}']\ncount: 2\n"
                                     + OPTIONS))
    killed = []

    def kill_the_worker_once(row):
        if row["status"] != "error" and not killed:
            os.kill(row["worker_pid"], signal.SIGKILL)
            killed.append(row["worker_pid"])

    out = tmp_path / "out"
    summary = run_batch(spec, out, RunnerConfig(workers=1, chunk_size=1, keep="plausible",
                                                weights_dir=str(tiny_weights)), on_item=kill_the_worker_once)
    rows = read_index(out / "index.jsonl")
    assert len(rows) == 4 and summary.retries >= 1 and summary.failed == 0
    boxes = [r for r in rows if r["object"] == "box"]
    assert all(r["status"] in ("kept", "discarded") for r in boxes)
    assert boxes[0]["worker_pid"] == killed[0] and {r["worker_pid"] for r in boxes[1:]} != {killed[0]}
    assert any(r["attempts"] == 2 for r in boxes[1:])  # the task sent to the dead worker ran again
    flat_rows = [r for r in rows if r["object"] == "flat"]
    assert [r["status"] for r in flat_rows] == ["error"] * 2 and "flat" in flat_rows[0]["reasons"][0].lower()
    for row in boxes:  # --keep plausible: only plausible sequences are written
        assert (row["file"] is not None) == (row["verdict"] == "plausible") == (row["status"] == "kept")


def test_workers_that_cannot_load_their_models_stop_the_job_with_the_reason(tmp_path, local_ray):
    _write_box(tmp_path / "box.obj")
    spec = load_spec(_spec(tmp_path, "objects: [box.obj]\nprompts: ['lift the {noun}']\n" + OPTIONS))
    with pytest.raises(GenHOIError, match="batch workers could not start: .*anchornet_small"):
        run_batch(spec, tmp_path / "out", RunnerConfig(workers=1, weights_dir=str(tmp_path / "no_weights")))
    assert read_index(tmp_path / "out" / "index.jsonl") == []  # nothing was recorded as done
