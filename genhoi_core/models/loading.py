"""Inference-time checkpoint loading: config.json + model.safetensors -> a network in eval mode.

This module is what the pipeline, the ROS nodes and the evaluation use; it does
not import ``genhoi_core.training`` (``training/checkpoint.py`` adds saving and
resuming on top of it and re-exports these names).

Before any weight is read, it checks, in order:

1. no pickle file (``*.pt``/``*.pth``/``*.ckpt``/``*.pkl``/``*.pickle``) is loaded;
2. integrity: where a ``MANIFEST.sha256`` lies in the checkpoint folder or up to
   two folders above it (the shipped ``genhoi_core/weights/`` has one), every file
   read must be listed there with its sha256; the shipped weights must have it;
3. config.json names a known kind and text encoder and has correctly typed
   fields (:meth:`JsonConfig.from_json`);
4. the network built from it on the ``meta`` device (no memory) has exactly the
   tensor names and shapes of model.safetensors' header, so a huge ``d_model`` is
   refused before anything is allocated.

Write a manifest for your own weights folder with
``python -m genhoi_core.models.loading manifest DIR``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file
from torch import nn

from genhoi_core.errors import DeviceError, GenHOIError, IntegrityError, WeightsError

CHECKPOINT_FORMAT_VERSION = 1
MODEL_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
MANIFEST_FILE = "MANIFEST.sha256"  # `sha256sum` format: "<hex>  <path relative to the manifest's folder>"
EMA_PREFIX = "ema."
NORMALIZER_PREFIX = "normalizer."
PICKLE_SUFFIXES = (".pt", ".pth", ".ckpt", ".pkl", ".pickle")
KINDS = ("anchornet", "contactdm", "prior", "text_motion")
DIFFUSION_KINDS = ("contactdm", "prior")
SHIPPED_WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
_MANIFEST_SEARCH_DEPTH = 2  # folders above a checkpoint searched for a manifest (weights/ablations/<name>)
_MAX_CONFIG_BYTES = 2**20  # bytes; a config.json is a few kB
_HASH_CHUNK = 2**20  # bytes read per sha256 update
_OFFLINE_ENCODERS = ("minilm",)  # text encoders the pipeline can build with no arguments, offline

__all__ = [
    "CHECKPOINT_FORMAT_VERSION", "CONFIG_FILE", "DIFFUSION_KINDS", "EMA_PREFIX", "KINDS", "MANIFEST_FILE",
    "MODEL_FILE", "NORMALIZER_PREFIX", "PICKLE_SUFFIXES", "build_model", "load_model", "read_checkpoint_config",
    "resolve_device", "verify_file", "write_manifest",
]


# --------------------------------------------------------------------------- devices

def resolve_device(name: str | torch.device) -> torch.device:
    """A torch device that exists here, or DeviceError ("cpu", "cuda", "cuda:1", "mps")."""
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError, ValueError):
        raise DeviceError(f"unknown device {name!r}; use cpu, cuda, cuda:N or mps") from None
    if device.type == "cpu":
        return device
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise DeviceError(f"device {name!r}: no CUDA GPU is available here; use --device cpu")
        if device.index is not None and device.index >= count:
            raise DeviceError(f"device {name!r}: this machine has {count} CUDA GPU(s) (cuda:0..cuda:{count - 1})")
        return device
    if device.type == "mps" and torch.backends.mps.is_available():
        return device
    raise DeviceError(f"device {name!r} is not available here; use cpu, cuda, cuda:N or mps")


# --------------------------------------------------------------------------- integrity

def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for chunk in iter(lambda: stream.read(_HASH_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _find_manifest(path: Path) -> Path | None:
    folder = path.resolve().parent
    for candidate in [folder, *folder.parents][:_MANIFEST_SEARCH_DEPTH + 1]:
        if (candidate / MANIFEST_FILE).is_file():
            return candidate / MANIFEST_FILE
    return None


def _read_manifest(manifest: Path) -> dict[str, str]:
    entries = {}
    for number, line in enumerate(manifest.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        digest, sep, name = line.partition("  ")
        if not sep or len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
            raise IntegrityError(f"{manifest}:{number}: not a '<sha256>  <path>' line")
        entries[name.strip()] = digest
    return entries


def verify_file(path: str | os.PathLike) -> None:
    """Check ``path`` against the nearest MANIFEST.sha256 (IntegrityError on a mismatch).

    No manifest: no check, except inside the shipped weights, which must have one.
    """
    path = Path(path).resolve()
    manifest = _find_manifest(path)
    if manifest is None:
        if SHIPPED_WEIGHTS_DIR in path.parents:
            raise IntegrityError(f"{SHIPPED_WEIGHTS_DIR / MANIFEST_FILE} is missing; the shipped weights "
                                 "cannot be verified (reinstall genhoi)")
        return
    name = path.relative_to(manifest.parent).as_posix()
    expected = _read_manifest(manifest).get(name)
    if expected is None:
        raise IntegrityError(f"{path} is not listed in {manifest}; refusing an unverified file "
                             f"(regenerate it: python -m genhoi_core.models.loading manifest {manifest.parent})")
    actual = _sha256(path)
    if actual != expected:
        raise IntegrityError(f"{path} does not match its sha256 in {manifest} (corrupt or modified file: "
                             f"{actual[:12]}... != {expected[:12]}...); refusing to load it")


def write_manifest(folder: str | os.PathLike) -> Path:
    """Write ``folder/MANIFEST.sha256`` listing every weight, config and library file below it."""
    from genhoi_core.fileio import atomic_write_text

    folder = Path(folder)
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix in (".safetensors", ".json", ".npz"))
    lines = [f"{_sha256(p)}  {p.relative_to(folder).as_posix()}" for p in files]
    return atomic_write_text(folder / MANIFEST_FILE, "".join(f"{line}\n" for line in lines))


# --------------------------------------------------------------------------- files

def _refuse_pickle(path: Path) -> None:
    if path.suffix.lower() in PICKLE_SUFFIXES:
        raise WeightsError(f"{path}: pickle checkpoints are refused; convert to safetensors "
                           f"(a directory with {MODEL_FILE} + {CONFIG_FILE})")


def _resolve_dir(dir_or_file: str | os.PathLike) -> Path:
    """The checkpoint directory of a directory or of its model.safetensors file."""
    path = Path(dir_or_file)
    _refuse_pickle(path)
    if path.is_dir():
        if not (path / MODEL_FILE).is_file():
            pickles = sorted(p.name for p in path.iterdir() if p.suffix.lower() in PICKLE_SUFFIXES)
            if pickles:
                raise WeightsError(f"{path} holds {', '.join(pickles)} but no {MODEL_FILE}: "
                                   "pickle checkpoints are refused; convert to safetensors")
            raise WeightsError(f"{path} is not a genhoi checkpoint: {MODEL_FILE} is missing")
        return path
    if path.is_file():
        if path.suffix != ".safetensors":
            raise WeightsError(f"{path} is not a safetensors file; pass a checkpoint directory "
                               f"({MODEL_FILE} + {CONFIG_FILE})")
        return path.parent
    raise WeightsError(f"checkpoint {path} does not exist")


def read_checkpoint_config(dir_or_file: str | os.PathLike) -> dict:
    """The parsed config.json of a checkpoint."""
    directory = _resolve_dir(dir_or_file)
    path = directory / CONFIG_FILE
    if not path.is_file():
        raise WeightsError(f"{directory} has {MODEL_FILE} but no {CONFIG_FILE}; the architecture is unknown")
    if path.stat().st_size > _MAX_CONFIG_BYTES:
        raise WeightsError(f"{path} is {path.stat().st_size} bytes, over the limit of {_MAX_CONFIG_BYTES}")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as err:
        raise WeightsError(f"{path} is not valid JSON: {err}") from None
    if not isinstance(meta, dict) or "kind" not in meta or not isinstance(meta.get("config"), dict):
        raise WeightsError(f"{path} is not a genhoi checkpoint config (needs 'kind' and a 'config' object)")
    return meta


def _load_tensors(path: Path, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"checkpoint file {path} is missing")
    try:
        return load_file(str(path), device=str(device))
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise WeightsError(f"{path} is not a readable safetensors file: {err}") from None


def _tensor_shapes(path: Path) -> dict[str, tuple[int, ...]]:
    """Names and shapes from the safetensors header (no tensor data is read)."""
    try:
        with safe_open(str(path), framework="pt") as handle:
            return {key: tuple(handle.get_slice(key).get_shape()) for key in handle.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise WeightsError(f"{path} is not a readable safetensors file: {err}") from None


def _split(tensors: dict):
    model, ema, norm = {}, {}, {}
    for key, value in tensors.items():
        if key.startswith(EMA_PREFIX):
            ema[key[len(EMA_PREFIX):]] = value
        elif key.startswith(NORMALIZER_PREFIX):
            norm[key] = value
        else:
            model[key] = value
    return model, ema, norm


def _load_strict(module: nn.Module, state: dict[str, torch.Tensor], source: str) -> None:
    try:
        module.load_state_dict(state, strict=True)
    except RuntimeError as err:
        detail = str(err).strip().splitlines()
        summary = "; ".join(line.strip() for line in detail[:6])
        raise WeightsError(f"{source}: the weights do not match the architecture in {CONFIG_FILE} "
                           f"(was the config edited, or the file mixed up?): {summary}") from None


# --------------------------------------------------------------------------- building

def _model_classes(kind: str):
    """(model class, config class) of a checkpoint kind (imported lazily)."""
    if kind == "anchornet":
        from genhoi_core.models.anchornet import AnchorNet, AnchorNetConfig

        return AnchorNet, AnchorNetConfig
    if kind in DIFFUSION_KINDS:
        from genhoi_core.models.contactdm import ContactDM, ContactDMConfig

        return ContactDM, ContactDMConfig
    if kind == "text_motion":  # the FID / R-precision feature extractor
        from genhoi_core.models.text_motion import TextMotionConfig, TextMotionEncoder

        return TextMotionEncoder, TextMotionConfig
    raise WeightsError(f"unknown checkpoint kind {kind!r}; valid kinds are {', '.join(KINDS)}")


def _parse_config(meta: dict, source: str):
    kind = meta["kind"]
    if not isinstance(kind, str):
        raise WeightsError(f"{source}: {CONFIG_FILE} 'kind' must be a string, got {kind!r}")
    model_cls, config_cls = _model_classes(kind)
    try:
        config = config_cls.from_json(json.dumps(meta["config"]))
    except (TypeError, ValueError) as err:  # ConfigError is a ValueError
        raise WeightsError(f"{source}: {CONFIG_FILE} does not describe a valid {config_cls.__name__}: {err}") from None
    encoder = getattr(config, "text_encoder", None)
    if encoder is not None and encoder not in _OFFLINE_ENCODERS:
        raise WeightsError(f"{source}: text encoder {encoder!r} cannot be loaded here (genhoi runs "
                           f"{', '.join(_OFFLINE_ENCODERS)} offline; CLIP needs weights that are not shipped)")
    return model_cls, config


def _construct(model_cls, config, source: str, device: str | torch.device):
    try:
        with torch.device(device):
            return model_cls(config)
    except (GenHOIError, ValueError, KeyError, TypeError, RuntimeError) as err:
        raise WeightsError(f"{source}: cannot build {model_cls.__name__} from {CONFIG_FILE}: {err}") from None


def build_model(meta: dict, *, source: str = "checkpoint"):
    """(model, config) from a parsed config.json."""
    model_cls, config = _parse_config(meta, source)
    return _construct(model_cls, config, source, "cpu"), config


def _check_shapes(model_cls, config, weights: Path, *, use_ema: bool, diffusion: bool) -> None:
    """Refuse a config whose network differs from the file, before any real allocation."""
    expected = {k: tuple(v.shape) for k, v in _construct(model_cls, config, str(weights), "meta")
                .state_dict().items()}
    model_part, ema_part, _ = _split(_tensor_shapes(weights))
    found = ema_part if (diffusion and use_ema and ema_part) else model_part
    missing = sorted(set(expected) - set(found))
    unexpected = sorted(set(found) - set(expected))
    wrong = sorted(k for k in set(expected) & set(found) if expected[k] != found[k])
    if missing or unexpected or wrong:
        details = [f"{len(missing)} missing (e.g. {missing[0]})" if missing else "",
                   f"{len(unexpected)} unexpected (e.g. {unexpected[0]})" if unexpected else "",
                   f"{wrong[0]} is {found[wrong[0]]} in the file but {expected[wrong[0]]} in {CONFIG_FILE}"
                   if wrong else ""]
        raise WeightsError(f"{weights}: the weights do not match the architecture in {CONFIG_FILE} "
                           f"(was the config edited, or the file mixed up?): {'; '.join(d for d in details if d)}")


def load_model(dir_or_file: str | os.PathLike, *, kind: str | None, device: str | torch.device = "cpu",
               use_ema: bool = True):
    """Build a trained network from a checkpoint directory (or its model.safetensors).

    Args:
        kind: the expected kind ("anchornet", "contactdm", "prior", "text_motion"); None accepts any.
        use_ema: for diffusion models, load the EMA weights (the inference model)
            instead of the raw training weights.

    Returns:
        ``(model, config, extras)``: the model in eval mode on ``device``; extras holds
        ``kind``, ``normalizer`` (FeatureNormalizer or None), ``ema`` (True when EMA
        weights were loaded), ``step``, ``text_encoder``, ``text_dim``, ``meta`` (config.json)
        and ``directory``.

    Raises:
        WeightsError: pickle files, missing files, a manifest mismatch (IntegrityError),
            unknown kinds or encoders, or weights that do not match config.json.
    """
    directory = _resolve_dir(dir_or_file)
    weights = directory / MODEL_FILE
    for path in (directory / CONFIG_FILE, weights):
        if path.is_file():
            verify_file(path)
    meta = read_checkpoint_config(directory)
    if kind is not None and meta["kind"] != kind:
        raise WeightsError(f"{directory} is a {meta['kind']!r} checkpoint, expected {kind!r}")
    model_cls, config = _parse_config(meta, str(directory))
    diffusion = meta["kind"] in DIFFUSION_KINDS
    _check_shapes(model_cls, config, weights, use_ema=use_ema, diffusion=diffusion)
    model = _construct(model_cls, config, str(directory), "cpu")
    model_state, ema_state, norm_state = _split(_load_tensors(weights))
    loaded_ema = bool(diffusion and use_ema and ema_state)
    _load_strict(model, ema_state if loaded_ema else model_state, str(weights))
    normalizer = None
    if diffusion:
        if not norm_state:
            raise WeightsError(f"{weights} has no normalizer tensors; a diffusion checkpoint needs "
                               "the feature normaliser of its training data")
        from genhoi_core.representation import FeatureNormalizer

        normalizer = FeatureNormalizer.from_state_dict(norm_state)
    model.to(device).eval()
    extras = {"kind": meta["kind"], "normalizer": normalizer, "ema": loaded_ema, "step": meta.get("steps"),
              "text_encoder": meta.get("text_encoder"), "text_dim": meta.get("text_dim"), "meta": meta,
              "directory": directory}
    return model, config, extras


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m genhoi_core.models.loading",
                                     description="write or check the MANIFEST.sha256 of a weights folder")
    parser.add_argument("action", choices=("manifest", "verify"))
    parser.add_argument("folder", type=Path)
    args = parser.parse_args(argv)
    try:
        if args.action == "manifest":
            print(f"wrote {write_manifest(args.folder)}")
            return 0
        manifest = args.folder / MANIFEST_FILE
        if not manifest.is_file():
            raise IntegrityError(f"{manifest} is missing")
        for name in _read_manifest(manifest):
            verify_file(args.folder / name)
        print(f"{manifest}: every listed file matches")
        return 0
    except GenHOIError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
