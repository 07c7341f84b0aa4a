"""Training infrastructure: loops, safetensors checkpoints, resume, CLI (tiny models, < 60 s)."""

from __future__ import annotations

import json

import pytest
import torch

from genhoi_core.errors import GenHOIError, WeightsError
from genhoi_core.models import anchornet as anchornet_module
from genhoi_core.models import contactdm as contactdm_module
from genhoi_core.models.anchornet import AnchorNetConfig
from genhoi_core.models.contactdm import ContactDMConfig
from genhoi_core.nn.pointnet2 import MSGLayerSpec, PointNet2Config

torch.set_num_threads(1)

TINY_POINTNET = PointNet2Config(
    sa_layers=(MSGLayerSpec(num_centroids=16, radii=(0.3,), num_samples=(8,), mlps=((16,),)),),
    global_mlp=(32,), name="tiny_test")


def tiny_cdm(**overrides) -> ContactDMConfig:  # configs check their PointNet name: build after the patch
    return ContactDMConfig(**{"d_model": 32, "num_layers": 1, "num_heads": 2, "pointnet": "tiny",
                              "contact_feature_dim": 32, **overrides})


def tiny_prior() -> ContactDMConfig:
    return ContactDMConfig.without_contact_awareness(d_model=32, num_layers=1, num_heads=2)


def tiny_anchor() -> AnchorNetConfig:
    return AnchorNetConfig(feature_dim=16, hidden_dim=32, pointnet="tiny", local_points=256)

FAST = dict(progress=False, log_every=2, save_every=1000)


@pytest.fixture(autouse=True)
def tiny_pointnet(monkeypatch):
    monkeypatch.setitem(contactdm_module.POINTNET_CONFIGS, "tiny", TINY_POINTNET)
    monkeypatch.setitem(anchornet_module.POINTNET_CONFIGS, "tiny", TINY_POINTNET)


def _batch(dataset, n=2):
    return torch.utils.data.default_collate([dataset[i] for i in range(n)])


def _contactdm_dataset(data_dir, config):
    from genhoi_core.training.contactdm import _build_dataset
    from genhoi_core.training.loop import DistContext

    return _build_dataset(data_dir, config, DistContext(), None)[1]


def _assert_same_weights(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def _denoise(model, batch):
    """Deterministic ContactDM output on a batch (eval mode, fixed x_t and t)."""
    from genhoi_core.training.contactdm import ContactDMLoss
    from genhoi_core.diffusion import NoiseSchedule

    wrapper = ContactDMLoss(model, NoiseSchedule.cosine(10))
    model.eval()
    g = torch.Generator().manual_seed(7)
    x_t = torch.randn(batch["x0"].shape, generator=g)
    t = torch.tensor([3, 900])[: x_t.shape[0]]
    with torch.no_grad():
        return model(x_t, t, wrapper.conditions(batch))


# --------------------------------------------------------------------------- losses go down

def test_contactdm_overfits_a_fixed_batch(data_dir):
    from genhoi_core.diffusion import NoiseSchedule
    from genhoi_core.models.contactdm import ContactDM
    from genhoi_core.training.contactdm import ContactDMLoss

    config = tiny_cdm(dropout=0.0)
    batch = _batch(_contactdm_dataset(data_dir, config))
    torch.manual_seed(0)
    loss_module = ContactDMLoss(ContactDM(config), NoiseSchedule.cosine(1000))
    optimizer = torch.optim.AdamW(loss_module.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        loss, logs = loss_module(batch, generator=torch.Generator().manual_seed(1))  # same t and noise each step
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 1.0)
        optimizer.step()
        losses.append(logs["l1"])
    assert losses[-1] < 0.7 * losses[0], losses


@pytest.mark.filterwarnings("ignore:Converting a tensor with requires_grad=True")
def test_anchornet_overfits_a_fixed_batch(data_dir):
    from genhoi_core.data.dataset import AnchorFrameDataset
    from genhoi_core.data.store import HOIStore
    from genhoi_core.models.anchornet import AnchorNet
    from genhoi_core.training.loop import load_text_embeddings

    store = HOIStore(data_dir)
    table = load_text_embeddings(data_dir, store.all_texts(), encoder="minilm", dim=384, write=False)
    batch = _batch(AnchorFrameDataset(store, text_embeddings=table), 2)
    torch.manual_seed(0)
    model = AnchorNet(tiny_anchor())
    optimizer = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(30):
        loss, _ = model.loss(batch, generator=torch.Generator().manual_seed(1))
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        losses.append(float(loss))
    assert losses[-1] < 0.6 * losses[0], losses


# --------------------------------------------------------------------------- checkpoints

def test_contactdm_checkpoint_round_trip(data_dir, tmp_path):
    from genhoi_core.training import load_model, train_contactdm

    out = tmp_path / "cdm"
    result = train_contactdm(data_dir, out, config=tiny_cdm(), steps=3, batch_size=2, seed=0,
                             command_line="genhoi train contactdm --test", **FAST)
    assert result.step == 3 and result.stopped == "done"
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "log.jsonl", "model.safetensors",
                                                     "optimizer.safetensors", "trainer.json"]
    meta = json.loads((out / "config.json").read_text())
    assert meta["kind"] == "contactdm" and meta["steps"] == 3 and meta["text_encoder"] == "minilm"
    assert meta["config"] == json.loads(tiny_cdm().to_json())
    assert meta["data"]["num_sequences"] == 6 and meta["command_line"] == "genhoi train contactdm --test"
    assert set(meta["final_losses"]) == {"loss", "l1"} and meta["wall_time_s"] >= 0

    model, config, extras = load_model(out, kind="contactdm")
    assert config == tiny_cdm() and extras["ema"] and extras["step"] == 3
    dataset = _contactdm_dataset(data_dir, tiny_cdm())
    assert torch.equal(extras["normalizer"].mean, dataset.normalizer.mean)
    batch = _batch(dataset)
    # The weights come back bit for bit; the outputs to float32 rounding only, since the CPU's
    # matmul kernels may take another path for tensors loaded from a file (8e-7 seen).
    _assert_same_weights(model, result.ema.ema_model)
    torch.testing.assert_close(_denoise(model, batch), _denoise(result.ema.ema_model, batch), rtol=1e-5, atol=1e-5)
    raw, _, raw_extras = load_model(out / "model.safetensors", kind="contactdm", use_ema=False)
    assert not raw_extras["ema"]
    _assert_same_weights(raw, result.model)
    torch.testing.assert_close(_denoise(raw, batch), _denoise(result.model, batch), rtol=1e-5, atol=1e-5)


def test_anchornet_train_and_load(data_dir, tmp_path):
    from genhoi_core.training import load_model, train_anchornet

    out = tmp_path / "anchor"
    result = train_anchornet(data_dir, out, config=tiny_anchor(), steps=2, batch_size=2, **FAST)
    model, config, extras = load_model(out, kind="anchornet")
    assert config == tiny_anchor() and extras["normalizer"] is None
    gen = torch.Generator().manual_seed(0)
    human, keypoints = torch.randn(1, 400, 3, generator=gen), torch.randn(1, 64, 3, generator=gen) * 0.1
    text = torch.randn(1, 384, generator=gen)
    hands = torch.randn(1, 2, 3, generator=gen) * 0.3
    result.model.eval()
    with torch.no_grad():
        a, b = model(human, keypoints, text, hands), result.model(human, keypoints, text, hands)
    assert torch.equal(a["rotation"], b["rotation"]) and torch.equal(a["translation"], b["translation"])


def test_pickle_checkpoints_are_refused(tmp_path):
    from genhoi_core.training import load_model

    for name in ("model.pt", "weights.pth", "last.ckpt", "state.pkl"):
        path = tmp_path / name
        torch.save({"w": torch.zeros(1)}, path)
        with pytest.raises(WeightsError, match="pickle checkpoints are refused; convert to safetensors"):
            load_model(path, kind="anchornet")
    with pytest.raises(WeightsError, match="pickle checkpoints are refused"):
        load_model(tmp_path, kind="anchornet")  # a directory with only pickle files
    with pytest.raises(WeightsError, match="does not exist"):
        load_model(tmp_path / "missing", kind="anchornet")


def test_config_mismatch_raises_weights_error(data_dir, tmp_path):
    from genhoi_core.training import load_model, train_prior

    out = tmp_path / "prior"
    train_prior(data_dir, out, config=tiny_prior(), steps=1, batch_size=2, **FAST)
    with pytest.raises(WeightsError, match="'prior' checkpoint, expected 'contactdm'"):
        load_model(out, kind="contactdm")
    model, _, extras = load_model(out, kind="prior")
    assert extras["kind"] == "prior" and not model.config.contact_aware

    meta = json.loads((out / "config.json").read_text())
    meta["config"]["d_model"] = 64  # the weights are 32-wide
    (out / "config.json").write_text(json.dumps(meta))
    with pytest.raises(WeightsError, match="do not match the architecture"):
        load_model(out, kind="prior")
    meta["config"]["d_model"] = 32
    meta["config"]["num_layers"] = 2  # missing keys
    (out / "config.json").write_text(json.dumps(meta))
    with pytest.raises(WeightsError, match="do not match the architecture"):
        load_model(out, kind="prior")
    meta["config"]["not_a_field"] = 1
    (out / "config.json").write_text(json.dumps(meta))
    with pytest.raises(WeightsError, match="not describe a valid ContactDMConfig"):
        load_model(out, kind="prior")
    (out / "config.json").unlink()
    with pytest.raises(WeightsError, match="no config.json"):
        load_model(out, kind="prior")


# --------------------------------------------------------------------------- resume

def _params(model):
    return {k: v.clone() for k, v in model.state_dict().items()}


def _optimizer_tensors(optimizer):
    from genhoi_core.training.checkpoint import optimizer_state_to_tensors

    return optimizer_state_to_tensors(optimizer)


def test_resume_continues_exactly(data_dir, tmp_path):
    from genhoi_core.training import TrainingError, load_training_state, train_contactdm
    from genhoi_core.models.contactdm import ContactDM

    kwargs = dict(config=tiny_cdm(), batch_size=2, seed=3, ema_start_step=1, ema_update_every=1, **FAST)
    straight = train_contactdm(data_dir, tmp_path / "straight", steps=5, **kwargs)
    part = train_contactdm(data_dir, tmp_path / "resumed", steps=2, **kwargs)

    # The saved optimizer state is the in-memory one, tensor for tensor.
    fresh = ContactDM(tiny_cdm())
    optimizer = torch.optim.AdamW(fresh.parameters(), lr=1e-4)
    trainer = load_training_state(tmp_path / "resumed", model=fresh, optimizer=optimizer)
    assert trainer["step"] == 2 and trainer["epoch"] == 0 and trainer["batch_in_epoch"] == 2
    saved, meta = _optimizer_tensors(optimizer)
    live, live_meta = _optimizer_tensors(part.optimizer)
    assert saved.keys() == live.keys() and all(torch.equal(saved[k], live[k]) for k in saved)
    assert json.loads(meta["param_groups"]) == json.loads(live_meta["param_groups"])
    assert "state.0.exp_avg" in saved and float(saved["state.0.step"]) == 2.0

    with pytest.raises(TrainingError, match="pass --resume"):
        train_contactdm(data_dir, tmp_path / "resumed", steps=5, **kwargs)
    with pytest.raises(WeightsError, match="config differs"):
        train_contactdm(data_dir, tmp_path / "resumed", steps=5, resume=True,
                        **{**kwargs, "config": tiny_cdm(d_model=16)})
    resumed = train_contactdm(data_dir, tmp_path / "resumed", steps=5, resume=True, **kwargs)
    assert resumed.start_step == 2 and resumed.step == 5
    a, b = _params(straight.model), _params(resumed.model)
    assert all(torch.equal(a[k], b[k]) for k in a), "resumed weights differ from an uninterrupted run"
    ea, eb = _params(straight.ema.ema_model), _params(resumed.ema.ema_model)
    assert all(torch.equal(ea[k], eb[k]) for k in ea) and resumed.ema.step == straight.ema.step == 5
    sa, _ = _optimizer_tensors(straight.optimizer)
    sb, _ = _optimizer_tensors(resumed.optimizer)
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    logged = [json.loads(line)["step"] for line in (tmp_path / "resumed" / "log.jsonl").read_text().splitlines()]
    assert logged == [2, 4, 5]


def test_max_minutes_stops_gracefully_and_resumes(data_dir, tmp_path):
    from genhoi_core.training import train_anchornet

    out = tmp_path / "budget"
    result = train_anchornet(data_dir, out, config=tiny_anchor(), steps=50, batch_size=2, max_minutes=0, **FAST)
    assert result.stopped == "max_minutes" and result.step == 0
    assert json.loads((out / "trainer.json").read_text())["step"] == 0
    again = train_anchornet(data_dir, out, config=tiny_anchor(), steps=1, batch_size=2, resume=True, **FAST)
    assert again.start_step == 0 and again.step == 1


# --------------------------------------------------------------------------- pieces

def test_optimizer_state_flattening_round_trip():
    from genhoi_core.training.checkpoint import optimizer_state_from_tensors, optimizer_state_to_tensors

    model = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Linear(4, 2))
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3, betas=(0.8, 0.95))
    for _ in range(2):
        optimizer.zero_grad()
        model(torch.randn(5, 3)).sum().backward()
        optimizer.step()
    tensors, meta = optimizer_state_to_tensors(optimizer)
    assert {"state.0.exp_avg", "state.3.exp_avg_sq", "state.1.step"} <= set(tensors)
    other = torch.optim.AdamW(model.parameters(), lr=5.0)
    other.load_state_dict(optimizer_state_from_tensors(tensors, meta))
    assert other.param_groups[0]["lr"] == 1e-3 and other.param_groups[0]["betas"] == (0.8, 0.95)
    for p in model.parameters():
        for key in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(other.state[p][key], optimizer.state[p][key])


def test_variants_map_to_config_overrides():
    from genhoi_core.cli.train import resolve_config

    assert resolve_config("contactdm", "small", "full")[0] == ContactDMConfig.small()
    wo_ca, name = resolve_config("contactdm", "small", "wo_ca")
    assert not wo_ca.contact_aware and not wo_ca.keyframe_poses and name == "small_wo_ca"
    assert resolve_config("contactdm", "small", "uniform")[0].point_sampling == "uniform"
    assert resolve_config("contactdm", "paper", "additive")[0].fusion == "additive"
    assert [resolve_config("contactdm", "small", f"k{k}")[0].num_keyframes for k in (1, 3, 8)] == [1, 3, 8]
    prior, name = resolve_config("prior", "paper")
    assert not prior.contact_aware and not prior.keyframe_poses and prior.d_model == 1024 and name == "paper"
    assert resolve_config("anchornet", "paper")[0] == AnchorNetConfig.paper()
    with pytest.raises(GenHOIError, match="small, paper"):
        resolve_config("anchornet", "huge")


def test_cli_trains_the_prior_from_a_config_file(data_dir, tmp_path, capsys):
    from genhoi_core.cli import main

    cfg = tmp_path / "tiny_prior.json"
    cfg.write_text(tiny_prior().to_json())
    out = tmp_path / "cli_prior"
    args = ["train", "prior", "--data", str(data_dir), "--config", str(cfg), "--out", str(out), "--steps", "2",
            "--batch-size", "2", "--no-progress", "--log-every", "1", "--threads", "1"]
    assert main(args) == 0
    meta = json.loads((out / "config.json").read_text())
    assert meta["kind"] == "prior" and meta["steps"] == 2 and "train prior" in meta["command_line"]
    assert main(args) == 2  # an existing checkpoint is not overwritten without --resume
    assert "pass --resume" in capsys.readouterr().err
    assert main([*args[:8], "--steps", "3", *args[10:], "--resume"]) == 0
    assert json.loads((out / "trainer.json").read_text())["step"] == 3
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "contactdm", "--help"])
    assert exit_info.value.code == 0
    assert "--variant" in capsys.readouterr().out


def test_object_channels_are_weighted_in_the_contactdm_loss():
    from genhoi_core import representation as rep
    from genhoi_core.training.contactdm import channel_weights

    weights = channel_weights(10.0)
    assert weights.shape == (1, 1, rep.FEATURE_DIM)
    assert torch.all(weights[..., rep.OBJECT] == 10.0)
    assert torch.all(weights[..., rep.HUMAN] == 1.0) and torch.all(weights[..., rep.CONTACTS] == 1.0)


def test_init_from_a_checkpoint_starts_from_its_weights_and_normaliser(data_dir, tmp_path):
    from genhoi_core.training import load_model, train_anchornet, train_contactdm

    base = tmp_path / "base"
    train_contactdm(data_dir, base, config=tiny_cdm(), steps=2, batch_size=2, seed=0, **FAST)
    tuned = tmp_path / "tuned"
    train_contactdm(data_dir, tuned, config=tiny_cdm(), steps=0, batch_size=2, seed=5, init_from=base, **FAST)
    a, _, a_extras = load_model(base, kind="contactdm")
    b, _, b_extras = load_model(tuned, kind="contactdm")
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(x, y), name  # seed 5 would give other random weights
    assert torch.equal(a_extras["normalizer"].mean, b_extras["normalizer"].mean)
    assert json.loads((tuned / "config.json").read_text())["init_from"] == str(base)
    with pytest.raises(GenHOIError, match="config differs"):
        train_contactdm(data_dir, tmp_path / "bad", config=tiny_cdm(d_model=16), steps=0, batch_size=2,
                        init_from=base, **FAST)

    anchor = tmp_path / "anchor"
    train_anchornet(data_dir, anchor, config=tiny_anchor(), steps=1, batch_size=2, **FAST)
    train_anchornet(data_dir, tmp_path / "anchor2", config=tiny_anchor(), steps=0, batch_size=2, seed=3,
                    init_from=anchor, **FAST)
    x, _, _ = load_model(anchor, kind="anchornet")
    y, _, _ = load_model(tmp_path / "anchor2", kind="anchornet")
    assert all(torch.equal(p, q) for p, q in zip(x.state_dict().values(), y.state_dict().values()))
