#!/usr/bin/env bash
# The coupled diffusion baseline of issue 6 (rotation, translation and joints in one Euclidean
# model, random-rotation augmentation, like DexGraspAnything): the default model's data, encoder
# and step budget (600 + 3000 + 300 steps there; 3600 + 300 here, it has no rotation stage), as
# 2 DDP processes of batch 16 like the default model.
#
#   bash bench/train_coupled_baseline.sh [RUN_DIR] [ENCODER_DIR]
set -euo pipefail
RUN=${1:-runs/coupled-shadow}
ENCODER=${2:-runs/geodexgrasp-shadow/encoder}
torchrun --standalone --nproc_per_node 2 -m equigrasp.cli train coupled --data datasets/shadow-v1 \
  --encoder "$ENCODER" --config bench/configs/geodexgrasp-shadow-coupled.json --out "$RUN" --augment rotation \
  --steps-pose 3600 --steps-joint 300 --batch-size 16 \
  --lr-gamma 0.5 --lr-step 1000 --weight-decay 1e-5 --threads 1 --checkpoint-every 100 --log-every 50
