"""The batch SPEC: which objects, prompts and seeds to generate, and with which options.

A SPEC is a YAML file holding one *group*, or a JSONL file holding one group per
line. A group is a mapping::

    objects: [meshes/*.obj, {path: chair.glb, noun: chair}]   # paths or globs
    prompts: ["lift the {noun} and put it down", "push the {noun} forward"]
    seeds: [0, 1]          # or  count: 2  (seeds 0 .. count-1)
    options: {frames: 120, sampler: ddim, steps: 50, candidates: 1}

Relative paths and globs are resolved against the SPEC file's folder. ``{noun}``
in a prompt becomes the object's noun: ``noun`` of its entry, else the file
stem with ``_``/``-`` as spaces. Every group expands to objects x prompts x
seeds items; the items of all groups are the job, in file order, with exact
repeats dropped. The options must be the same in every group of a file (one
job, one set of models and sampler settings).

Each item has a stable ``key`` (a hash of the mesh file's bytes, the prompt, the
seed and the options), so a second run of the same SPEC finds its finished
items in the index and skips them.
"""

from __future__ import annotations

import glob
import hashlib
import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from genhoi_core.errors import ConfigError

_MAX_ITEMS = 1_000_000  # a SPEC expanding past this is a typo, not a job
_MAX_SEED = 2**63 - 1  # non-negative int64, as `genhoi generate --seed`
_KEY_CHARS = 16  # hex characters of the item key (64 bits)
_SPEC_SUFFIXES = {".yaml": "yaml", ".yml": "yaml", ".jsonl": "jsonl"}
_GROUP_KEYS = frozenset({"objects", "prompts", "seeds", "count", "options"})
_SAMPLERS = ("ddim", "ddpm")
_MOTION_SOURCES = ("prior", "retrieval")


class BatchSpecError(ConfigError):
    """A batch SPEC file is missing, malformed, or names no usable object or prompt."""


@dataclass(frozen=True)
class BatchOptions:
    """Generation options shared by every item of a job (the ``options`` of a SPEC)."""

    frames: int = 120  # frames at 30 fps
    sampler: str = "ddim"
    steps: int = 50  # DDIM steps (ignored by ddpm)
    guidance: bool = True  # reconstruction guidance in the last steps
    candidates: int = 1  # samples per item; the MuJoCo check picks the best (pipeline API)
    motion_source: str = "default"  # "default" (the pipeline's: typed retrieval), "retrieval" or "prior"

    def __post_init__(self):
        for name in ("frames", "steps", "candidates"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise BatchSpecError(f"options.{name} must be a positive integer, got {value!r}")
        if self.sampler not in _SAMPLERS:
            raise BatchSpecError(f"options.sampler must be one of {', '.join(_SAMPLERS)}, got {self.sampler!r}")
        if self.motion_source not in ("default", *_MOTION_SOURCES):
            raise BatchSpecError(f"options.motion_source must be one of default, {', '.join(_MOTION_SOURCES)}, "
                                 f"got {self.motion_source!r}")
        if not isinstance(self.guidance, bool):
            raise BatchSpecError(f"options.guidance must be true or false, got {self.guidance!r}")

    @classmethod
    def from_dict(cls, data) -> "BatchOptions":
        if data is None:
            return cls()
        if not isinstance(data, dict):
            raise BatchSpecError(f"options must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise BatchSpecError(f"unknown option(s) {unknown}; valid options are {', '.join(sorted(known))}")
        return cls(**data)


@dataclass(frozen=True)
class BatchItem:
    """One sequence to generate."""

    key: str
    object_path: str  # absolute
    object_name: str
    prompt: str
    seed: int


@dataclass(frozen=True)
class BatchSpec:
    path: Path
    options: BatchOptions
    items: tuple[BatchItem, ...] = field(default_factory=tuple)


def _object_entries(raw, base: Path) -> list[tuple[Path, str]]:
    if isinstance(raw, (str, dict)):
        raw = [raw]
    if not isinstance(raw, list) or not raw:
        raise BatchSpecError("objects must be a non-empty list of mesh paths, globs or {path, noun} mappings")
    out = []
    for entry in raw:
        noun = None
        if isinstance(entry, dict):
            if set(entry) - {"path", "noun"} or not isinstance(entry.get("path"), str):
                raise BatchSpecError(f"an object mapping needs a 'path' (and optionally a 'noun'), got {entry!r}")
            entry, noun = entry["path"], entry.get("noun")
        if not isinstance(entry, str) or not entry.strip():
            raise BatchSpecError(f"an object must be a path or glob, got {entry!r}")
        pattern = str(base / Path(entry).expanduser())
        matches = sorted(glob.glob(pattern)) if glob.has_magic(pattern) else [pattern]
        matches = [Path(m) for m in matches if Path(m).is_file()]
        if not matches:
            raise BatchSpecError(f"object {entry!r} matches no file (relative paths are taken from {base})")
        for path in matches:
            out.append((path.resolve(), str(noun) if noun else path.stem.replace("_", " ").replace("-", " ")))
    return out


def _prompts(raw) -> list[str]:
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or not raw or not all(isinstance(p, str) and p.strip() for p in raw):
        raise BatchSpecError("prompts must be a non-empty list of non-empty strings")
    return raw


def _seeds(group: dict) -> list[int]:
    if "seeds" in group and "count" in group:
        raise BatchSpecError("give either seeds or count, not both")
    if "count" in group:
        count = group["count"]
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise BatchSpecError(f"count must be a positive integer, got {count!r}")
        return list(range(count))
    seeds = group.get("seeds", [0])
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        seeds = [seeds]
    if not isinstance(seeds, list) or not seeds or not all(
            isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= _MAX_SEED for s in seeds):
        raise BatchSpecError(f"seeds must be a non-empty list of integers in [0, 2^63 - 1], got {seeds!r}")
    return seeds


def _file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def item_key(mesh_sha256: str, prompt: str, seed: int, options: BatchOptions) -> str:
    payload = json.dumps({"mesh": mesh_sha256, "prompt": prompt, "seed": int(seed), "options": asdict(options)},
                         sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:_KEY_CHARS]


def _read_groups(path: Path) -> list[dict]:
    kind = _SPEC_SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise BatchSpecError(f"{path}: a SPEC must be .yaml, .yml or .jsonl")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise BatchSpecError(f"cannot read SPEC {path}: {getattr(err, 'strerror', None) or err}") from None
    if kind == "yaml":
        import yaml

        try:
            groups = [yaml.safe_load(text)]
        except yaml.YAMLError as err:
            raise BatchSpecError(f"{path} is not valid YAML: {str(err).splitlines()[0]}") from None
    else:
        groups = []
        for number, line in enumerate(text.splitlines(), 1):
            if line.strip():
                try:
                    groups.append(json.loads(line))
                except json.JSONDecodeError as err:
                    raise BatchSpecError(f"{path}:{number} is not valid JSON: {err.msg}") from None
    if not groups:
        raise BatchSpecError(f"{path} holds no group")
    for number, group in enumerate(groups, 1):
        if not isinstance(group, dict):
            raise BatchSpecError(f"{path}: group {number} must be a mapping, got {type(group).__name__}")
        unknown = sorted(set(group) - _GROUP_KEYS)
        if unknown:
            raise BatchSpecError(f"{path}: group {number} has unknown key(s) {unknown}; valid keys are "
                                 f"{', '.join(sorted(_GROUP_KEYS))}")
        if "objects" not in group or "prompts" not in group:
            raise BatchSpecError(f"{path}: group {number} needs objects and prompts")
    return groups


def load_spec(path) -> BatchSpec:
    """Read and expand a SPEC file into its items (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise BatchSpecError(f"SPEC {path} does not exist or is not a file")
    groups = _read_groups(path)
    options = {json.dumps(g.get("options") or {}, sort_keys=True) for g in groups}
    if len(options) > 1:
        raise BatchSpecError(f"{path}: every group must have the same options (one job, one set of settings)")
    opts = BatchOptions.from_dict(groups[0].get("options"))
    base = path.resolve().parent
    items: dict[str, BatchItem] = {}
    digests: dict[Path, str] = {}
    for group in groups:
        objects, prompts, seeds = _object_entries(group["objects"], base), _prompts(group["prompts"]), _seeds(group)
        if len(objects) * len(prompts) * len(seeds) + len(items) > _MAX_ITEMS:
            raise BatchSpecError(f"{path} expands to more than {_MAX_ITEMS} items")
        for mesh_path, noun in objects:
            if mesh_path not in digests:
                digests[mesh_path] = _file_sha256(mesh_path)
            for template in prompts:
                prompt = template.replace("{noun}", noun)
                for seed in seeds:
                    key = item_key(digests[mesh_path], prompt, seed, opts)
                    items.setdefault(key, BatchItem(key, str(mesh_path), mesh_path.stem, prompt, int(seed)))
    return BatchSpec(path=path.resolve(), options=opts, items=tuple(items.values()))
