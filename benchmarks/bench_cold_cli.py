#!/usr/bin/env python3
"""Cold ``genhoi generate`` (a fresh process each run): wall time, against baselines in the same command.

Runs, alternating, ``--repeats`` times each (after one warm-up that also fills the
text-embedding cache):

* ``cli``: ``genhoi generate TEXT --object box.obj --frames 120 --no-sim --no-video``
  (the prompt's embedding comes from the on-disk cache, as for any repeated prompt);
* ``cli, 1 candidate``: the same with ``--candidates 1`` (no best-of-N batch);
* ``cli, new prompt``: ``cli`` with an empty cache folder (the text encoder loads);
* ``import torch``: ``python -c "import torch"``, the floor every run pays;
* ``torch, no teardown``: the same, leaving with ``os._exit`` as the ``genhoi`` console script
  does (the difference is what the interpreter's teardown of torch costs).

Prints the median wall and CPU (user + sys) seconds of each, the ratios to the
``import torch`` floor, and the load average (the machine may be shared: wall
times inflate with load, CPU times much less). Target: ``cli`` <= 3 s wall.

    .venv/bin/python benchmarks/bench_cold_cli.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GENHOI = Path(sys.executable).with_name("genhoi")
MESH = ROOT / "genhoi_core" / "assets" / "objects" / "box.obj"
TEXT = "lift the box and put it down"
TARGET_S = 3.0


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _timed(cmd: list[str], env: dict) -> tuple[float, float]:
    cpu0, start = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall, cpu = time.perf_counter() - start, _children_cpu() - cpu0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    return wall, cpu


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="genhoi-bench-cli-"))
    cached_env = dict(os.environ, GENHOI_CACHE_DIR=str(work / "cache"))
    generate = [str(GENHOI), "generate", TEXT, "--object", str(MESH), "--frames", "120", "--out", str(work / "out"),
                "--overwrite", "--no-sim", "--no-video"]
    runs = {"cli": (generate, cached_env), "cli, 1 candidate": (generate + ["--candidates", "1"], cached_env),
            "cli, new prompt": (generate, None),
            "import torch": ([sys.executable, "-c", "import torch"], dict(os.environ)),
            # the same without the interpreter's teardown, as the genhoi console script exits
            "torch, no teardown": ([sys.executable, "-c", "import os, torch; os._exit(0)"], dict(os.environ))}
    _timed(generate, cached_env)  # warm-up: page cache, and the prompt's embedding on disk
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in runs}
    for repeat in range(args.repeats):
        for name, (cmd, env) in runs.items():
            if env is None:  # a never-seen prompt: an empty cache folder of its own
                env = dict(os.environ, GENHOI_CACHE_DIR=str(work / f"empty_{repeat}"))
            times[name].append(_timed(cmd, env))
    floor = statistics.median(w for w, _ in times["import torch"])
    load = os.getloadavg()[0]
    print(f"cold CLI, {args.repeats} runs each, medians ({os.cpu_count()} CPUs, load average {load:.1f}):")
    for name, values in times.items():
        wall, cpu = statistics.median(w for w, _ in values), statistics.median(c for _, c in values)
        print(f"  {name:18s} wall {wall:5.2f} s (x{wall / floor:4.2f} of import torch)  CPU {cpu:5.2f} s   "
              f"[min {min(w for w, _ in values):.2f} s, max {max(w for w, _ in values):.2f} s]")
    cli = statistics.median(w for w, _ in times["cli"])
    print(f"target: cli <= {TARGET_S:g} s wall: {'OK' if cli <= TARGET_S else 'NOT MET'} ({cli:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
