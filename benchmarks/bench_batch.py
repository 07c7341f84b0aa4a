"""Batch throughput: `genhoi batch` on a local Ray against a serial `genhoi generate` loop, one run.

    .venv/bin/python benchmarks/bench_batch.py [--items 8] [--workers 2] [--out /tmp/bench_batch]

Both sides generate the same items (the shipped box and bucket, two prompts,
seeds 0..), with the shipped weights, DDIM-50, one candidate, the MuJoCo check.
The serial loop is what a user writes today: one `genhoi generate --no-video`
process per item (so it reloads the models every time; it writes no GIF, the batch
writes a thumbnail). The batch side is one `genhoi batch --keep all --no-report`
process, Ray start-up and model loading included. Prints (and writes as JSON)
items per minute of each, their ratio, the peak RSS of each Ray worker, the mean
per-item seconds inside a worker, and the load average before and after (the
machine may be shared). Nothing here is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
GENHOI = [sys.executable, "-m", "genhoi_core.cli"]
_OBJECTS = ("genhoi_core/assets/objects/box.obj", "genhoi_core/assets/objects/bucket.obj")
_PROMPTS = ("lift the {noun} and put it down", "push the {noun} forward")
_POLL_S = 0.5  # RSS sampling period of the Ray workers, seconds
_MIB = 2**20


def _items(count: int) -> list[tuple[str, str, int]]:
    pairs = [(obj, prompt) for obj in _OBJECTS for prompt in _PROMPTS]
    return [(pairs[i % len(pairs)][0], pairs[i % len(pairs)][1], i // len(pairs)) for i in range(count)]


def _spec(path: Path, count: int) -> None:
    """One JSONL group per item, so the batch runs exactly the serial loop's items."""
    lines = [json.dumps({"objects": [str(ROOT / obj)], "prompts": [prompt], "seeds": [seed],
                         "options": {"candidates": 1}}) for obj, prompt, seed in _items(count)]
    path.write_text("\n".join(lines) + "\n")


def _serial(out: Path, count: int) -> float:
    started = time.perf_counter()
    for i, (obj, prompt, seed) in enumerate(_items(count)):
        noun = Path(obj).stem
        subprocess.run([*GENHOI, "generate", prompt.replace("{noun}", noun), "--object", str(ROOT / obj),
                        "--out", str(out / f"item{i}"), "--seed", str(seed), "--candidates", "1", "--no-video"],
                       check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    return time.perf_counter() - started


class _WorkerRSS(threading.Thread):
    """Samples the resident memory of every BatchWorker actor process while the batch runs."""

    def __init__(self):
        super().__init__(daemon=True)
        self.peak: dict[int, int] = {}
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            for proc in psutil.process_iter(["pid", "cmdline", "memory_info"]):
                cmd = " ".join(proc.info["cmdline"] or [])
                if "BatchWorker" in cmd and proc.info["memory_info"] is not None:
                    self.peak[proc.info["pid"]] = max(self.peak.get(proc.info["pid"], 0), proc.info["memory_info"].rss)
            self.stop.wait(_POLL_S)


def _batch(spec: Path, out: Path, workers: int) -> tuple[float, dict]:
    sampler = _WorkerRSS()
    sampler.start()
    started = time.perf_counter()
    subprocess.run([*GENHOI, "batch", str(spec), "--out", str(out), "--keep", "all", "--no-report",
                    "--workers", str(workers), "--chunk", "1"], check=True, cwd=ROOT, stdout=subprocess.DEVNULL,
                   env={k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"})
    wall = time.perf_counter() - started
    sampler.stop.set()
    sampler.join()
    return wall, sampler.peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--items", type=int, default=8)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench_batch"))
    args = parser.parse_args()
    if args.out.exists() and any(args.out.iterdir()):
        sys.exit(f"{args.out} is not empty; give a fresh --out")
    args.out.mkdir(parents=True, exist_ok=True)
    spec = args.out / "spec.jsonl"
    _spec(spec, args.items)
    load_before = os.getloadavg()
    serial_s = _serial(args.out / "serial", args.items)
    batch_s, rss = _batch(spec, args.out / "batch", args.workers)
    load_after = os.getloadavg()
    rows = [json.loads(line) for line in (args.out / "batch" / "index.jsonl").read_text().splitlines()]
    per_item = sum(r["seconds"] for r in rows) / len(rows)
    result = {"items": args.items, "workers": args.workers, "cpus": os.cpu_count(),
              "serial_s": round(serial_s, 1), "batch_s": round(batch_s, 1),
              "serial_items_per_min": round(60 * args.items / serial_s, 2),
              "batch_items_per_min": round(60 * args.items / batch_s, 2),
              "speedup": round(serial_s / batch_s, 2),
              "worker_item_s_mean": round(per_item, 2),
              "worker_peak_rss_mib": sorted(round(v / _MIB) for v in rss.values()),
              "loadavg_before": [round(v, 2) for v in load_before], "loadavg_after": [round(v, 2) for v in load_after]}
    (args.out / "result.json").write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
