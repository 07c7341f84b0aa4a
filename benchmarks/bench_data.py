"""Dataset build throughput: sequences per second, 1 worker against all cores, same process.

    .venv/bin/python benchmarks/bench_data.py [--num 400]

The issue's target is 5,000 sequences in under 5 minutes on 2 cores (16.7 seq/s);
the script prints the projected time for 5,000 at the measured rate.
"""

from __future__ import annotations

import argparse
import os
import tempfile

from genhoi_core.data.build import build_dataset


def _rate(num: int, workers: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        manifest = build_dataset(tmp, num=num, seed=0, workers=workers, progress=False)
    return num / manifest["build_seconds"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num", type=int, default=400)
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    baseline = _rate(args.num // 4, 1)
    parallel = _rate(args.num, cores)
    print(f"1 worker : {baseline:.1f} seq/s")
    print(f"{cores} workers: {parallel:.1f} seq/s ({parallel / baseline:.2f}x the 1-worker baseline)")
    print(f"5000 sequences projected: {5000 / parallel / 60:.1f} min (target < 5 min)")


if __name__ == "__main__":
    main()
