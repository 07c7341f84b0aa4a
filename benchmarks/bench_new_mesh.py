#!/usr/bin/env python3
"""A never-seen mesh end to end (generate + MuJoCo check) against the same run with that mesh cached.

One process, the shipped weights loaded once and warmed up. For each concave mesh
(library objects and trimesh primitives that need a convex decomposition), it
times ``GenHOIPipeline.generate(...)`` with physics verification (the best-of-N
candidates are each checked in MuJoCo) twice, alternating:

* ``new``: the mesh rescaled by a factor 1 + 1e-6 k (run k), so its sha256 --
  and with it every cache, in memory and on disk -- has never been seen;
* ``cached``: the same mesh again, decomposition cached.

Prints per mesh the median wall times and their ratio, then the median ratio.
Target: new <= 1.5 x cached. The decomposition cache is a fresh temporary folder.

    .venv/bin/python benchmarks/bench_new_mesh.py [--repeats 3] [--candidates 4]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ["GENHOI_CACHE_DIR"] = tempfile.mkdtemp(prefix="genhoi-bench-new-mesh-")

from genhoi_core.data import objects as library  # noqa: E402
from genhoi_core.geometry.mesh import ObjectMesh  # noqa: E402
from genhoi_core.pipeline import GenHOIPipeline  # noqa: E402
from genhoi_core.simulation import model as sim_model, prepare_object  # noqa: E402
from genhoi_core.stages import finishing  # noqa: E402

MESHES = ("chair_00", "stool_00", "lamp_00", "pb_random_040", "pb_duck", "pb_table")
TEXT = "lift the {noun} and put it down"
TARGET_RATIO = 1.5


def _rescaled(mesh, factor: float) -> ObjectMesh:
    return ObjectMesh.from_arrays(np.asarray(mesh.vertices) * factor, np.asarray(mesh.faces), name=mesh.name)


def _run(pipeline, text: str, mesh, candidates: int) -> float:
    start = time.perf_counter()
    pipeline.generate(text, mesh, seed=0, candidates=candidates)
    return time.perf_counter() - start


def _preparation(mesh) -> tuple[float, float]:
    """Seconds of stage 3's per-mesh work for a never-seen mesh, each part alone (the pipeline runs
    them in a thread beside stages 1-2): finishing geometry, then the MuJoCo object model."""
    mesh = mesh.canonicalised()[0]
    start = time.perf_counter()
    finishing.mesh_geometry(mesh)
    middle = time.perf_counter()
    prepare_object(mesh)
    return middle - start, time.perf_counter() - middle


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--candidates", type=int, default=4, help="best-of-N candidates per generation")
    args = parser.parse_args(argv)
    pipeline = GenHOIPipeline.from_pretrained()
    box = library.get_object("box_00")
    _run(pipeline, TEXT.format(noun="box"), box.mesh, args.candidates)  # warm-up: first-call costs
    ratios = []
    run = 0
    print(f"new mesh vs cached mesh, generate + check, {args.candidates} candidates, median of {args.repeats}; "
          f"decomposition budget {sim_model.DECOMPOSITION_BUDGET_S:g} s")
    for name in MESHES:
        obj = library.get_object(name)
        text = TEXT.format(noun=obj.nouns[0])
        _run(pipeline, text, obj.mesh, args.candidates)  # its decomposition is now cached
        new, cached = [], []
        for _ in range(args.repeats):
            run += 1
            new.append(_run(pipeline, text, _rescaled(obj.mesh, 1.0 + 1e-6 * run), args.candidates))
            cached.append(_run(pipeline, text, obj.mesh, args.candidates))
        ratio = statistics.median(new) / statistics.median(cached)
        ratios.append(ratio)
        run += 1
        geometry_s, physics_s = _preparation(_rescaled(obj.mesh, 1.0 + 1e-6 * run))
        print(f"  {name:14s} new {statistics.median(new):6.2f} s  cached {statistics.median(cached):6.2f} s  "
              f"ratio {ratio:4.2f}  [alone, not overlapped: finishing geometry {geometry_s:.2f} s, "
              f"MuJoCo object {physics_s:.2f} s]", flush=True)
    median = statistics.median(ratios)
    print(f"median ratio {median:.2f} (target <= {TARGET_RATIO:g}: {'OK' if median <= TARGET_RATIO else 'NOT MET'}); "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
