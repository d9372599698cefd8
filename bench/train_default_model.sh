#!/usr/bin/env bash
# Retrain the shipped default model, equigrasp.load("geodexgrasp-shadow"), from datasets/shadow-v1.
#
#   bash bench/train_default_model.sh [RUN_DIR]      (default runs/geodexgrasp-shadow)
#
# Resumable: rerun the same command after an interruption; finished stages are skipped.
# Stages 2-4 run as 2 DDP processes of batch 16 (one per core; 32 grasps a step), one torch
# thread each. Times on the development machine are in
# src/equigrasp/pretrained_models/geodexgrasp-shadow/README.md. The last step copies the model
# into the package; commit it from there. The rotation stage stops improving on the validation
# objects within a few hundred steps (a pilot run kept step 300 of 1500), stage 3 was still
# improving at 2500.
set -euo pipefail
RUN=${1:-runs/geodexgrasp-shadow}
equigrasp pretrain --objects primitives,household:24,shapes:14 --exclude-test-of datasets/shadow-v1 \
  --points 1024 --out "$RUN/encoder" --steps 600 --batch-size 8 --lr-gamma 0.5 --lr-step 300 \
  --config bench/configs/encoder-medium.json --threads 1 --checkpoint-every 50
torchrun --standalone --nproc_per_node 2 -m equigrasp.cli train geodexgrasp --data datasets/shadow-v1 \
  --encoder "$RUN/encoder" --config bench/configs/geodexgrasp-shadow.json --out "$RUN/train" \
  --steps-rotation 600 --steps-pose 3000 --steps-joint 300 --batch-size 16 \
  --lr-gamma 0.5 --lr-step 1000 --weight-decay 1e-5 --threads 1 --checkpoint-every 100 --log-every 50
mkdir -p src/equigrasp/pretrained_models/geodexgrasp-shadow
cp "$RUN/train/model/config.json" "$RUN/train/model/model.safetensors" src/equigrasp/pretrained_models/geodexgrasp-shadow/
echo "copied $RUN/train/model into src/equigrasp/pretrained_models/geodexgrasp-shadow/"
