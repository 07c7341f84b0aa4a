#!/usr/bin/env python3
"""New meshes: the default convex decomposition against genhoi 0.1's, same verdicts?

For each of 36 meshes -- the generator's procedural library objects (seen and unseen
categories), the pybullet_data objects of the cross-dataset split (named ones and
random_urdfs, rescaled to 0.2-0.6 m by the library) and trimesh primitives scaled to
0.2-0.8 m -- it takes ground-truth sequences of the data generator
(``generate_sequence(seed, obj=...)``; a primitive replaces the object of a library
sequence of the same size) and runs the full MuJoCo check (kinematic + dynamic)
three times, changing only the object's collision geometry:

* ``reference``: CoACD with genhoi 0.1's settings and no time budget (the baseline;
  cached under ``--reference-cache``, since it takes 2-150 s per concave mesh);
* ``auto``: the default: convex hull, else CoACD within DECOMPOSITION_BUDGET_S racing
  the axis split, computed afresh (empty cache) so its time is a new mesh's;
* ``axis_split``: the fallback alone (what every concave mesh gets on a loaded machine).

It prints per mesh the decomposition, its wall time and the verdicts, then the
verdict agreement of ``auto`` and ``axis_split`` with ``reference``, every flip,
and the largest differences of the report's numbers. Timings are wall times on
whatever the machine is doing (print ``/proc/loadavg`` next to them).

    .venv/bin/python benchmarks/bench_decomposition.py [--seeds 2] [--reference-cache DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from genhoi_core.data import objects as library  # noqa: E402
from genhoi_core.data.generator import GenerationError, generate_sequence  # noqa: E402
from genhoi_core.geometry.mesh import ObjectMesh  # noqa: E402
from genhoi_core.simulation import SimSettings, check_plausibility  # noqa: E402
from genhoi_core.simulation import model as sim_model  # noqa: E402

METHODS = ("reference", "auto", "axis_split")
_SPARE_SEEDS = 6  # extra seeds tried when the generator cannot plan one
RANDOM_URDFS = tuple(range(0, 300, 20))  # 15 of pybullet_data's random_urdfs
# Report numbers compared between decompositions (the verdict's inputs that depend on the hulls).
COMPARED = ("max_penetration_cm", "frames_over_threshold", "longest_floating_run", "contact_label_agreement",
            "tracking_position_error_mean_cm", "tracking_rotation_error_mean_deg")


def library_names() -> list[str]:
    procedural = [f"{c}_00" for c in library.SEEN_CATEGORIES + library.UNSEEN_CATEGORIES]
    return procedural + list(library.CROSS_DATASET_NAMED) + [f"pb_random_{i:03d}" for i in RANDOM_URDFS]


def primitives() -> dict[str, tuple]:
    """name -> (trimesh mesh, library object whose sequences it joins)."""
    import trimesh

    ring = trimesh.creation.annulus(r_min=0.12, r_max=0.2, height=0.15)  # 0.4 m wide, open centre
    torus = trimesh.creation.torus(major_radius=0.3, minor_radius=0.08)  # 0.76 m wide
    capsule = trimesh.creation.capsule(height=0.4, radius=0.1)  # 0.6 m long
    cone = trimesh.creation.cone(radius=0.12, height=0.25)
    return {"prim_ring": (ring, "box_01"), "prim_torus": (torus, "table_01"), "prim_capsule": (capsule, "pole_01"),
            "prim_cone": (cone, "box_02")}


def _generated(name: str, count: int) -> list:
    """The first ``count`` sequences the generator makes for object ``name`` (some seeds fail to plan)."""
    out = []
    for seed in range(count + _SPARE_SEEDS):
        try:
            out.append(generate_sequence(seed, obj=name))
        except GenerationError:
            continue
        if len(out) == count:
            break
    return out


def sequences(seeds: int) -> list[tuple[str, object]]:
    out = []
    for name in library_names():
        out += [(name, seq) for seq in _generated(name, seeds)]
    for name, (tm, host) in primitives().items():
        host_extent = float(library.get_object(host).mesh.extent.max())
        tm = tm.copy()
        tm.apply_scale(host_extent / float(tm.extents.max()))
        mesh, _ = ObjectMesh.from_arrays(tm.vertices, tm.faces, name=name).canonicalised()
        for seq in _generated(host, seeds):
            out.append((name, replace(seq, object_mesh=mesh, object_mesh_uri="", object_mesh_sha256="")))
    return out


def decompose(mesh, method: str, cache: str) -> tuple[str, int, float]:
    os.environ["GENHOI_CACHE_DIR"] = cache
    start = time.perf_counter()
    hulls, how = sim_model.convex_decomposition(mesh, method=method)
    return how, len(hulls), time.perf_counter() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2, help="generator sequences per mesh (default 2)")
    parser.add_argument("--reference-cache", default=str(Path.home() / ".cache" / "genhoi"),
                        help="GENHOI_CACHE_DIR for the slow reference decompositions (kept between runs)")
    args = parser.parse_args(argv)
    fresh = tempfile.mkdtemp(prefix="genhoi-bench-decomp-")  # "auto"/"axis_split" start from nothing
    seqs = sequences(args.seeds)
    meshes = {}
    for name, seq in seqs:
        meshes.setdefault(name, seq.object_mesh)
    print(f"{len(meshes)} meshes, {len(seqs)} sequences; load average {os.getloadavg()[0]:.1f} "
          f"({os.cpu_count()} CPUs)\n")
    print(f"{'mesh':14s} {'reference':>22s} {'auto':>22s} {'axis_split':>22s}")
    how = {}
    new_mesh_s = []
    for name, mesh in meshes.items():
        cells = []
        for method in METHODS:
            made, count, seconds = decompose(mesh, method, args.reference_cache if method == "reference" else fresh)
            how[name, method] = made
            cells.append(f"{made[:10]:>10s} {count:2d} {seconds:6.2f} s")
            if method == "auto":
                new_mesh_s.append(seconds)
        print(f"{name:14s} " + " ".join(f"{c:>22s}" for c in cells), flush=True)

    results = {}
    for index, (name, seq) in enumerate(seqs):
        for method in METHODS:
            os.environ["GENHOI_CACHE_DIR"] = args.reference_cache if method == "reference" else fresh
            results[index, method] = check_plausibility(seq, settings=SimSettings(decomposition=method))

    print("\nverdicts per sequence (reference / auto / axis_split):")
    for index, (name, seq) in enumerate(seqs):
        verdicts = [results[index, m].verdict for m in METHODS]
        mark = "" if len(set(verdicts)) == 1 else "   <-- FLIP"
        print(f"  {name:14s} {seq.text[:44]:44s} {' / '.join(verdicts)}{mark}")
    load = os.getloadavg()[0]
    print(f"\nagreement with the reference decomposition's verdicts ({len(seqs)} sequences, {len(meshes)} meshes):")
    for method in METHODS[1:]:
        same = sum(results[i, method].verdict == results[i, "reference"].verdict for i in range(len(seqs)))
        flips = [f"{seqs[i][0]} ({seqs[i][1].text!r}): {results[i, 'reference'].verdict} -> {results[i, method].verdict}"
                 for i in range(len(seqs)) if results[i, method].verdict != results[i, "reference"].verdict]
        decomposed = sum(how[n, "reference"] != "convex" for n in meshes)
        print(f"  {method:10s}: {same}/{len(seqs)} = {same / len(seqs):.1%} same verdict; flips: {flips or 'none'}; "
              f"{decomposed} of the meshes are not convex")
        for key in COMPARED:
            diffs = [abs(float(getattr(results[i, method], key)) - float(getattr(results[i, "reference"], key)))
                     for i in range(len(seqs))]
            worst = int(np.argmax(diffs))
            print(f"      {key:34s} max |diff| {diffs[worst]:8.3f} ({seqs[worst][0]}), median {np.median(diffs):.3f}")
    concave = [s for n, s in zip(meshes, new_mesh_s) if how[n, "reference"] != "convex"]
    print(f"\nnew-mesh decomposition wall time (auto, budget {sim_model.DECOMPOSITION_BUDGET_S:g} s), concave "
          f"meshes: median {np.median(concave):.2f} s, max {max(concave):.2f} s; load average now {load:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
