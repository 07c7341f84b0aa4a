#!/usr/bin/env python3
"""Best-of-N: N = 4 candidates generated as one batch against one candidate, same process, warm.

Times ``GenHOIPipeline.generate(..., candidates=N)`` (shipped weights, box mesh,
120 frames, DDIM-50 + guidance), alternating N = 1 and N = 4, median of
``--repeats``; once with the MuJoCo verification of each candidate off (the batch
alone) and once with it on (what ``genhoi generate`` does). Prints the ratios
4 / 1. Target: the batch of 4 costs <= 1.6x one candidate.

    .venv/bin/python benchmarks/bench_best_of_n.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from genhoi_core.geometry.mesh import ObjectMesh  # noqa: E402
from genhoi_core.pipeline import GenHOIPipeline  # noqa: E402

_MESH = Path(__file__).resolve().parents[1] / "genhoi_core" / "assets" / "objects" / "box.obj"
TARGET_RATIO = 1.6


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    pipeline = GenHOIPipeline.from_pretrained()
    mesh = ObjectMesh.load(_MESH)
    for verify in (False, True):
        times = {1: [], 4: []}
        pipeline.generate("lift the box and put it down", mesh, seed=0, candidates=4, verify_physics=verify)  # warm-up
        for repeat in range(args.repeats):
            for n in (1, 4):
                start = time.perf_counter()
                pipeline.generate("lift the box and put it down", mesh, seed=repeat, candidates=n,
                                  verify_physics=verify)
                times[n].append(time.perf_counter() - start)
        one, four = statistics.median(times[1]), statistics.median(times[4])
        print(f"verify_physics={verify!s:5s}: 1 candidate {one:6.2f} s, 4 candidates {four:6.2f} s, ratio "
              f"{four / one:4.2f} (target <= {TARGET_RATIO:g}: {'OK' if four / one <= TARGET_RATIO else 'NOT MET'})",
              flush=True)
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
