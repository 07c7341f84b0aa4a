#!/usr/bin/env bash
# Copy trained small-config checkpoints into the package as the shipped default weights.
#
#   scripts/ship_weights.sh [RUNS_DIR] [DATA_DIR]
#
# Takes RUNS_DIR/anchornet_small/{model.safetensors,config.json} and the EMA
# (inference) weights of RUNS_DIR/{contactdm,prior}_small (the raw weights,
# optimizer and trainer state stay behind: they only matter for --resume), and
# rebuilds the motion library from the first 150 sequences of DATA_DIR.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
RUNS="${1:-runs}"
DATA="${2:-data/train}"
DEST=genhoi_core/weights
for kind in anchornet contactdm prior; do
    src="$RUNS/${kind}_small"
    [[ -f "$src/model.safetensors" && -f "$src/config.json" ]] || { echo "missing $src" >&2; exit 1; }
    rm -rf "$DEST/${kind}_small"
    if [[ $kind == anchornet ]]; then
        mkdir -p "$DEST/${kind}_small"
        cp "$src/model.safetensors" "$src/config.json" "$DEST/${kind}_small/"
    else
        .venv/bin/python scripts/ship_inference_weights.py "$src" "$DEST/${kind}_small"
    fi
done
.venv/bin/python scripts/build_motion_library.py --data "$DATA" --num 150 --out "$DEST/motion_library.npz"
du -sh "$DEST"
