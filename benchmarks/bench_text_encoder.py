#!/usr/bin/env python3
"""Text encoder, cold (a fresh process each run): sentence-transformers against the plain-torch MiniLM.

Each run is a new Python process that imports torch (the floor, timed first inside
the process), then loads all-MiniLM-L6-v2 and encodes one prompt:

* ``sentence-transformers``: genhoi 0.1's path (``SentenceTransformer(model_dir)``);
* ``plain torch``: ``genhoi_core.text.minilm.MiniLM`` (tokenizers + safetensors);
* ``disk cache``: ``MiniLMTextEncoder`` with the prompt already in its on-disk cache.

Prints the median seconds after the torch import, and the ratios to the
sentence-transformers baseline, with the load average.

    .venv/bin/python benchmarks/bench_text_encoder.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

TEXT = "lift the box and put it down"
_CHILD = r"""
import json, os, sys, time
os.environ.setdefault("HF_HUB_OFFLINE", "1")
import torch
start = time.perf_counter()
which, text = sys.argv[1], sys.argv[2]
if which == "sentence-transformers":
    from sentence_transformers import SentenceTransformer
    from genhoi_core.text.minilm import model_dir
    emb = SentenceTransformer(str(model_dir()), device="cpu").encode([text], normalize_embeddings=True)
elif which == "plain torch":
    from genhoi_core.text.minilm import MiniLM, model_dir
    emb = MiniLM(model_dir()).encode([text])
else:
    from genhoi_core.text import MiniLMTextEncoder
    emb = MiniLMTextEncoder().encode([text])
print(json.dumps({"seconds": time.perf_counter() - start}))
"""
KINDS = ("sentence-transformers", "plain torch", "disk cache")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    env = dict(os.environ, GENHOI_CACHE_DIR=tempfile.mkdtemp(prefix="genhoi-bench-text-"))

    def run(kind: str) -> float:
        out = subprocess.run([sys.executable, "-c", _CHILD, kind, TEXT], env=env, capture_output=True, text=True,
                             check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])["seconds"]

    run("disk cache")  # fills the cache (and warms the page cache)
    times = {kind: [] for kind in KINDS}
    for _ in range(args.repeats):
        for kind in KINDS:
            times[kind].append(run(kind))
    base = statistics.median(times[KINDS[0]])
    print(f"load + encode one prompt after `import torch`, fresh process, median of {args.repeats} "
          f"({os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}):")
    for kind in KINDS:
        median = statistics.median(times[kind])
        print(f"  {kind:22s} {median:6.3f} s   x{median / base:5.3f} of sentence-transformers")
    return 0


if __name__ == "__main__":
    sys.exit(main())
