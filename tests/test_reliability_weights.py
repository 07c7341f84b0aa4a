"""Weights integrity and loading (genhoi_core/models/loading.py), motion-library and config refusals."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from genhoi_core.errors import ConfigError, DeviceError, FileFormatError, IntegrityError, WeightsError
from genhoi_core.models import loading
from genhoi_core.models.contactdm import ContactDMConfig
from genhoi_core.motion_library import MotionLibrary

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "genhoi_core" / "weights"


@pytest.fixture
def anchornet_copy(tmp_path):
    """The shipped AnchorNet checkpoint and the manifest, copied with the same layout."""
    weights = tmp_path / "weights"
    shutil.copytree(SHIPPED / "anchornet_small", weights / "anchornet_small")
    shutil.copy(SHIPPED / loading.MANIFEST_FILE, weights / loading.MANIFEST_FILE)
    return weights


def test_every_shipped_file_is_in_the_manifest_and_matches():
    listed = set(loading._read_manifest(SHIPPED / loading.MANIFEST_FILE))
    on_disk = {p.relative_to(SHIPPED).as_posix() for p in SHIPPED.rglob("*")
               if p.is_file() and p.suffix in (".safetensors", ".json", ".npz")}
    assert listed == on_disk and len(listed) >= 9
    for name in sorted(listed):
        loading.verify_file(SHIPPED / name)


def test_a_flipped_byte_inside_a_tensor_is_refused(anchornet_copy):
    model, _, _ = loading.load_model(anchornet_copy / "anchornet_small", kind="anchornet")
    assert not model.training
    path = anchornet_copy / "anchornet_small" / loading.MODEL_FILE
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01  # deep inside the tensor data, past the JSON header
    path.write_bytes(bytes(data))
    with pytest.raises(IntegrityError, match="does not match its sha256 in .*MANIFEST.sha256"):
        loading.load_model(anchornet_copy / "anchornet_small", kind="anchornet")


def test_own_weights_without_a_manifest_still_load(anchornet_copy):
    (anchornet_copy / loading.MANIFEST_FILE).unlink()
    model, config, extras = loading.load_model(anchornet_copy / "anchornet_small", kind="anchornet")
    assert extras["kind"] == "anchornet" and config.text_encoder == "minilm"


def test_a_manifest_you_wrote_is_checked_and_unlisted_files_refused(anchornet_copy):
    (anchornet_copy / loading.MANIFEST_FILE).unlink()
    written = loading.write_manifest(anchornet_copy)
    assert sorted(loading._read_manifest(written)) == ["anchornet_small/config.json",
                                                         "anchornet_small/model.safetensors"]
    loading.load_model(anchornet_copy / "anchornet_small", kind="anchornet")
    shutil.copytree(anchornet_copy / "anchornet_small", anchornet_copy / "extra")
    with pytest.raises(IntegrityError, match="is not listed in"):
        loading.load_model(anchornet_copy / "extra", kind="anchornet")


def test_shipped_weights_without_their_manifest_are_refused(anchornet_copy, monkeypatch):
    (anchornet_copy / loading.MANIFEST_FILE).unlink()
    monkeypatch.setattr(loading, "SHIPPED_WEIGHTS_DIR", anchornet_copy.resolve())
    with pytest.raises(IntegrityError, match="cannot be verified"):
        loading.load_model(anchornet_copy / "anchornet_small", kind="anchornet")


def _edit_config(folder: Path, **config_changes) -> None:
    path = folder / loading.CONFIG_FILE
    meta = json.loads(path.read_text())
    meta["config"].update(config_changes)
    path.write_text(json.dumps(meta))
    (folder.parent / loading.MANIFEST_FILE).unlink(missing_ok=True)  # an edited config is the user's own


@pytest.mark.parametrize("changes, message", [
    ({"num_layers": "4"}, r"num_layers must be int, got str '4'"),
    ({"d_model": 10**9}, r"d_model = 1000000000 is outside"),
    ({"text_encoder": "clip"}, r"text encoder 'clip' cannot be loaded here"),
    ({"text_encoder": "word2vec"}, r"text encoder 'word2vec' cannot be loaded here"),
    ({"heads": 4}, r"unknown fields \['heads'\]"),
    ({"fusion": "sum"}, r"fusion must be one of"),
    ({"d_model": 2**19}, r"the weights do not match the architecture"),  # 512 Ki: refused from the header shapes
])
def test_bad_contactdm_configs_are_refused_before_allocation(tmp_path, changes, message):
    folder = tmp_path / "weights" / "contactdm_small"
    shutil.copytree(SHIPPED / "contactdm_small", folder)
    _edit_config(folder, **changes)
    with pytest.raises(WeightsError, match=message):
        loading.load_model(folder, kind="contactdm")


def test_unknown_kind_and_non_object_config(tmp_path):
    folder = tmp_path / "w" / "anchornet_small"
    shutil.copytree(SHIPPED / "anchornet_small", folder)
    meta = json.loads((folder / loading.CONFIG_FILE).read_text())
    (folder / loading.CONFIG_FILE).write_text(json.dumps({**meta, "kind": "gpt"}))
    with pytest.raises(WeightsError, match="unknown checkpoint kind 'gpt'"):
        loading.load_model(folder, kind=None)
    (folder / loading.CONFIG_FILE).write_text(json.dumps({**meta, "config": [1, 2]}))
    with pytest.raises(WeightsError, match="needs 'kind' and a 'config' object"):
        loading.load_model(folder, kind=None)


def test_config_field_types_are_checked():
    assert ContactDMConfig.from_json(ContactDMConfig().to_json()) == ContactDMConfig()
    with pytest.raises(ConfigError, match="dropout must be float, got True"):
        ContactDMConfig.from_json(json.dumps({"dropout": True}))
    with pytest.raises(ConfigError, match="d_model \\(130\\) must be a positive multiple of num_heads \\(4\\)"):
        ContactDMConfig(d_model=130)


@pytest.mark.parametrize("name, message", [("gpu", "unknown device 'gpu'"), ("cuda:99", "cuda"),
                                           ("", "unknown device ''"), ("cpu:x", "unknown device")])
def test_bad_devices_are_refused(name, message):
    with pytest.raises(DeviceError, match=message):
        loading.resolve_device(name)
    assert str(loading.resolve_device("cpu")) == "cpu"


def test_the_inference_path_does_not_import_the_training_code():
    code = ("import sys\n"
            "from genhoi_core.pipeline import GenHOIPipeline\n"
            "GenHOIPipeline.from_pretrained()\n"
            "print(sorted(m for m in sys.modules if m.startswith('genhoi_core.training')))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "[]"


def test_training_checkpoint_reexports_the_loader():
    from genhoi_core.training import checkpoint

    assert checkpoint.load_model is loading.load_model
    assert checkpoint.read_checkpoint_config is loading.read_checkpoint_config


# ----------------------------------------------------------------------------- motion library

@pytest.fixture
def library_copy(tmp_path):
    path = tmp_path / "motion_library.npz"
    shutil.copy(SHIPPED / "motion_library.npz", path)
    return path


def test_shipped_motion_library_loads_and_is_verified(library_copy):
    library = MotionLibrary.load(SHIPPED / "motion_library.npz")
    assert len(library) >= 1 and library.embeddings.shape[0] == len(library.texts)
    shutil.copy(SHIPPED / loading.MANIFEST_FILE, library_copy.parent / loading.MANIFEST_FILE)
    data = bytearray(library_copy.read_bytes())
    data[len(data) // 2] ^= 0xFF
    library_copy.write_bytes(bytes(data))
    with pytest.raises(IntegrityError, match="motion_library.npz does not match its sha256"):
        MotionLibrary.load(library_copy)


@pytest.mark.parametrize("keep", [0.1, 0.5, 0.9, 0.999])
def test_truncated_motion_library_is_a_format_error(library_copy, keep):
    data = library_copy.read_bytes()
    library_copy.write_bytes(data[:int(len(data) * keep)])
    with pytest.raises(FileFormatError, match="motion library"):
        MotionLibrary.load(library_copy)


def test_inconsistent_motion_library_is_a_format_error(tmp_path):
    library = MotionLibrary.load(SHIPPED / "motion_library.npz")
    library.text_motion = np.full_like(library.text_motion, len(library) + 5)
    library.save(tmp_path / "lib.npz")
    with pytest.raises(FileFormatError, match="text_motion must index its"):
        MotionLibrary.load(tmp_path / "lib.npz")
    with pytest.raises(FileFormatError, match="does not exist"):
        MotionLibrary.load(tmp_path / "missing.npz")


def test_the_shape_check_on_the_meta_device_does_not_import_torch_dynamo():
    """Building a network on the meta device (the loader's shape check) must not import torch._dynamo:
    that import alone is 1.7 s of every cold CLI run. A fresh interpreter, so nothing imported it before."""
    import subprocess
    import sys

    code = ("import sys; from genhoi_core.pipeline import GenHOIPipeline; GenHOIPipeline.from_pretrained(); "
            "print('torch._dynamo' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False"
