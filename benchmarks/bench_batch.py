"""Batch throughput: `genhoi batch` on a local Ray against a serial `genhoi generate` loop, one run.

    .venv/bin/python benchmarks/bench_batch.py [--items 8] [--workers 2] [--out /tmp/bench_batch]

Both sides generate the same items (the shipped box and bucket, two prompts,
seeds 0..), with the shipped weights, DDIM-50, one candidate, the MuJoCo check.
The serial loop is what a user writes today: one `genhoi generate --no-video`
process per item (so it reloads the models every time; it writes no GIF, the batch
writes a thumbnail), run twice: with torch's default intra-op threads (one per
core) and with OMP_NUM_THREADS=1, as each Ray worker runs. The batch side is one
`genhoi batch --keep all --no-report` process, Ray start-up and model loading
included; it runs first. Prints (and writes as JSON) the wall time and items per
minute of each arm, their ratios, the peak RSS of each Ray worker, the mean
per-item seconds (and per stage) inside a worker, and the load average before and
after each arm (the machine may be shared). Nothing here is asserted.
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


def _serial(out: Path, count: int, threads: int | None) -> float:
    """The shell loop; ``threads`` sets OMP_NUM_THREADS (torch's intra-op threads), None leaves torch's default."""
    env = dict(os.environ)
    if threads is not None:
        env["OMP_NUM_THREADS"] = str(threads)
    started = time.perf_counter()
    for i, (obj, prompt, seed) in enumerate(_items(count)):
        noun = Path(obj).stem
        subprocess.run([*GENHOI, "generate", prompt.replace("{noun}", noun), "--object", str(ROOT / obj),
                        "--out", str(out / f"item{i}"), "--seed", str(seed), "--candidates", "1", "--no-video"],
                       check=True, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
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


def _batch(spec: Path, out: Path, workers: int, rss: dict) -> float:
    """The batch command's wall time; fills ``rss`` with each worker's peak resident bytes."""
    sampler = _WorkerRSS()
    sampler.start()
    started = time.perf_counter()
    subprocess.run([*GENHOI, "batch", str(spec), "--out", str(out), "--keep", "all", "--no-report",
                    "--workers", str(workers), "--chunk", "1"], check=True, cwd=ROOT, stdout=subprocess.DEVNULL,
                   env={k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"})
    wall = time.perf_counter() - started
    sampler.stop.set()
    sampler.join()
    rss.update(sampler.peak)
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--items", type=int, default=6)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench_batch"))
    args = parser.parse_args()
    if args.out.exists() and any(args.out.iterdir()):
        sys.exit(f"{args.out} is not empty; give a fresh --out")
    args.out.mkdir(parents=True, exist_ok=True)
    spec = args.out / "spec.jsonl"
    _spec(spec, args.items)
    arms, loads = {}, {}

    def timed(name, run):
        before = os.getloadavg()
        arms[name] = run()
        loads[name] = [round(v, 2) for v in (*before, *os.getloadavg())]

    rss = {}
    timed("batch", lambda: _batch(spec, args.out / "batch", args.workers, rss))
    timed("serial_1_thread", lambda: _serial(args.out / "serial1", args.items, threads=1))
    timed("serial_default_threads", lambda: _serial(args.out / "serial", args.items, threads=None))
    rows = [json.loads(line) for line in (args.out / "batch" / "index.jsonl").read_text().splitlines()]
    per_item = sum(r["seconds"] for r in rows) / len(rows)
    stage_s = {k: round(sum(r["timings_s"].get(k, 0.0) for r in rows) / len(rows), 2) for k in rows[0]["timings_s"]}
    result = {"items": args.items, "workers": args.workers, "cpus": os.cpu_count(),
              "wall_s": {k: round(v, 1) for k, v in arms.items()},
              "items_per_min": {k: round(60 * args.items / v, 2) for k, v in arms.items()},
              "batch_speedup_over": {k: round(v / arms["batch"], 2) for k, v in arms.items()},
              "worker_item_s_mean": round(per_item, 2), "worker_stage_s_mean": stage_s,
              "worker_peak_rss_mib": sorted(round(v / _MIB) for v in rss.values()),
              "loadavg_1_5_15_before_after": loads}
    (args.out / "result.json").write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
