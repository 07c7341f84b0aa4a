"""``genhoi batch SPEC --out DIR``: many sequences on Ray, each checked in MuJoCo, with a report."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from genhoi_core.errors import OutputError

_JOB_FILE = "batch.json"  # marks a folder as a batch output and ties it to one SPEC


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "batch", help="generate a dataset: every object x prompt x seed of a SPEC, on Ray, checked in MuJoCo",
        description="Generate every item of SPEC (YAML, or JSONL with one group per line: objects, prompts with "
                    "{noun}, seeds or count, options) on Ray: a private local Ray with one worker per core, or "
                    "an existing cluster with --address / RAY_ADDRESS. Writes DIR/index.jsonl (one row per item), "
                    "DIR/items/<object>/<key>.npz, DIR/report.html. Run it again with the same SPEC and --out to "
                    "resume: finished items are skipped.")
    parser.add_argument("spec", metavar="SPEC", help="job file (.yaml/.yml or .jsonl)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (created; reused to resume)")
    parser.add_argument("--keep", choices=("plausible", "all"), default="plausible",
                        help="write the sequences of plausible items only (default) or of all items")
    parser.add_argument("--mcap", action="store_true", help="also write one MCAP per kept item")
    parser.add_argument("--flat", action="store_true",
                        help="also export DIR/flat/: stacked .npy arrays for plain numpy/torch loaders")
    parser.add_argument("--workers", type=int, help="Ray workers (default: every CPU)")
    parser.add_argument("--chunk", type=int, default=2, help="items per worker task (default 2)")
    parser.add_argument("--max-attempts", type=int, default=3,
                        help="tries per task when a worker dies or raises (default 3)")
    parser.add_argument("--address", metavar="ADDR",
                        help="existing Ray cluster, e.g. ray://HOST:10001 (default: $RAY_ADDRESS, else local)")
    parser.add_argument("--weights", metavar="DIR", help="weights directory (default: the shipped weights)")
    parser.add_argument("--device", default="cpu", help="torch device of every worker (cuda: one GPU each)")
    parser.add_argument("--no-report", action="store_true", help="skip report.html")
    parser.set_defaults(func=run)


def _spec_sha256(path: Path) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as err:
        raise OutputError(f"cannot read SPEC {path}: {err.strerror or err}") from None


def _prepare_out(out: Path, spec_path: Path) -> None:
    """Refuse a folder that is a link, a file, foreign, or another SPEC's batch; write batch.json."""
    from genhoi_core.fileio import atomic_write_text

    if out.is_symlink():
        raise OutputError(f"--out {out} is a symbolic link; give the real folder")
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is a file, not a folder")
    digest = _spec_sha256(spec_path)
    job = out / _JOB_FILE
    if out.is_dir() and any(out.iterdir()):
        if not job.is_file():
            raise OutputError(f"--out {out} is a non-empty folder that is not a genhoi batch output")
        try:
            previous = json.loads(job.read_text())["spec_sha256"]
        except (OSError, ValueError, KeyError, TypeError):
            raise OutputError(f"{job} is unreadable; use a new --out") from None
        if previous != digest:
            raise OutputError(f"--out {out} holds a batch of another SPEC; use a new --out to start a new job")
        return
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(job, json.dumps({"spec": str(spec_path.resolve()), "spec_sha256": digest}, indent=1))


def run(args) -> int:
    from genhoi_core.batch import RunnerConfig, export_flat, load_spec, run_batch, write_report

    spec = load_spec(args.spec)
    config = RunnerConfig(workers=args.workers, chunk_size=args.chunk, max_attempts=args.max_attempts,
                          address=args.address, weights_dir=args.weights, device=args.device, keep=args.keep,
                          mcap=args.mcap)
    out = Path(args.out).absolute()
    _prepare_out(out, Path(args.spec))
    summary = run_batch(spec, out, config)
    print(f"{summary.total} items: {summary.skipped} already done, {summary.done} done now "
          f"({summary.kept} kept, {summary.discarded} discarded, {summary.errors} refused), {summary.failed} failed, "
          f"{summary.retries} retried; {summary.workers} workers, {summary.wall_s:.1f} s")
    if not args.no_report:
        print(f"report     {write_report(out)}")
    if args.flat:
        print(f"flat       {export_flat(out)}")
    print(f"index      {out / 'index.jsonl'}")
    return 1 if summary.failed else 0
