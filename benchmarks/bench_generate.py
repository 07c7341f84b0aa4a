"""End-to-end generation latency: DDIM-50 + guidance against DDPM-1000, same process.

    .venv/bin/python benchmarks/bench_generate.py [--repeats 3] [--weights DIR]

Prints the median wall time of each, their ratio, and the peak resident memory.
It runs the shipped weights on the shipped box mesh; no timing is asserted anywhere.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time
from pathlib import Path

import torch

from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.models.guidance import GuidanceConfig
from genhoi_core.pipeline import GenHOIPipeline, SamplerOptions

_MESH = Path(__file__).resolve().parents[1] / "genhoi_core" / "assets" / "objects" / "box.obj"


def _median_seconds(pipeline, mesh, sampler, repeats: int) -> float:
    times = []
    for seed in range(repeats):
        start = time.perf_counter()
        pipeline.generate("lift the box and put it down", mesh, seed=seed, sampler=sampler)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--weights", default=None)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    pipeline = GenHOIPipeline.from_pretrained(args.weights)
    mesh = ObjectMesh.load(_MESH)
    pipeline.generate("warm up", mesh, seed=0, sampler=SamplerOptions(steps=2))
    ddim = _median_seconds(pipeline, mesh, SamplerOptions(name="ddim", steps=50, guidance=GuidanceConfig()), args.repeats)
    ddpm = _median_seconds(pipeline, mesh, SamplerOptions(name="ddpm", guidance=GuidanceConfig()), max(1, args.repeats // 3))
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"threads={args.threads} motion=prior frames=120")
    print(f"DDIM-50 + guidance : {ddim:.3f} s (median of {args.repeats})")
    print(f"DDPM-1000 + guidance: {ddpm:.3f} s")
    print(f"ratio DDPM/DDIM    : {ddpm / ddim:.1f}x")
    print(f"peak RSS           : {peak_mib:.0f} MiB")


if __name__ == "__main__":
    main()
