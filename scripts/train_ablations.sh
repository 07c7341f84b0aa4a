#!/usr/bin/env bash
# Train the ContactDM variants of Tables 4-5 (`genhoi eval`) with one equal budget and
# ship their EMA weights to genhoi_core/weights/ablations/<variant>.
#
#   scripts/train_ablations.sh [DATA_DIR] [STEPS]
#
# K = 5 ("k5") is trained here too, with the same budget, so that each row differs from
# it only by the ablated part (the shipped contactdm_small trained longer). The
# settings are those of the shipped small model: batch 16, lr 3e-4, EMA 0.95, seed 0.
# On the 2-core development CPU each variant took 8-19 minutes (1.6-3.3 steps/s with
# two runs side by side, 1 thread each).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
DATA="${1:-data/train1k}"
STEPS="${2:-1500}"
RUNS=runs/ablations
mkdir -p "$RUNS"
train() {
    local variant=$1 name=$2
    OMP_NUM_THREADS=1 .venv/bin/genhoi train contactdm --data "$DATA" --config small --variant "$variant" \
        --out "$RUNS/$name" --steps "$STEPS" --lr 3e-4 --ema-decay 0.95 --threads 1 --no-progress \
        --log-every 25 --save-every 250 --resume > "$RUNS/$name.log" 2>&1
}
# Two at a time: one torch thread each keeps both cores busy.
pairs=("full k5" "k1 k1" "k3 k3" "k8 k8" "uniform uniform" "additive additive")
for ((i = 0; i < ${#pairs[@]}; i += 2)); do
    train ${pairs[i]} &
    train ${pairs[i + 1]} &
    wait
done
for name in k1 k3 k5 k8 uniform additive; do
    .venv/bin/python scripts/ship_inference_weights.py "$RUNS/$name" "genhoi_core/weights/ablations/$name"
done
