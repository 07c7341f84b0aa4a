"""Copy a diffusion checkpoint's inference weights (EMA + normaliser) into a shipped directory.

    python scripts/ship_inference_weights.py runs/ablations/k3 genhoi_core/weights/ablations/k3

The training weights, optimizer and trainer state stay behind (they only matter for
--resume), which halves the size; config.json keeps the training record.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from genhoi_core.training.checkpoint import CONFIG_FILE, load_model, save_checkpoint, TRAINER_FILE


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", help="checkpoint directory written by `genhoi train`")
    parser.add_argument("dest", help="directory to write (model.safetensors + config.json)")
    args = parser.parse_args(argv)
    model, config, extras = load_model(args.source, kind=None, use_ema=True)
    meta = json.loads((Path(args.source) / CONFIG_FILE).read_text())
    record = {k: v for k, v in meta.items()
              if k not in {"checkpoint_format", "kind", "config", "text_encoder", "text_dim", "steps", "has_ema",
                           "has_normalizer"}}
    record["shipped_from_ema"] = extras["ema"]
    out = save_checkpoint(args.dest, model=model, config=config, kind=extras["kind"],
                          normalizer=extras["normalizer"], step=extras["step"], extra=record)
    (out / TRAINER_FILE).unlink()  # not resumable: the raw weights and optimizer were left behind
    print(f"{args.dest}: {sum(f.stat().st_size for f in out.iterdir()) / 2**20:.1f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
