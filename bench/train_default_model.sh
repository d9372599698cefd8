#!/usr/bin/env bash
# Retrain the shipped default model, equigrasp.load("geodexgrasp-shadow"), from datasets/shadow-v1.
#
#   bash bench/train_default_model.sh [RUN_DIR]      (default runs/geodexgrasp-shadow)
#
# Resumable: rerun the same command after an interruption; finished stages are skipped.
# Time on the development machine (2 cores, 1 torch thread, a dataset build beside it) is in
# src/equigrasp/pretrained_models/geodexgrasp-shadow/README.md. The last step copies the model
# into the package; commit it from there.
set -euo pipefail
RUN=${1:-runs/geodexgrasp-shadow}
equigrasp pretrain --objects primitives,household:24,shapes:14 --exclude-test-of datasets/shadow-v1 \
  --points 1024 --out "$RUN/encoder" --steps 600 --batch-size 8 --lr-gamma 0.5 --lr-step 300 \
  --config bench/configs/encoder-medium.json --threads 1 --checkpoint-every 50
equigrasp train geodexgrasp --data datasets/shadow-v1 --encoder "$RUN/encoder" \
  --config bench/configs/geodexgrasp-shadow.json --out "$RUN/train" \
  --steps-rotation 1500 --steps-pose 2500 --steps-joint 300 --batch-size 32 \
  --lr-gamma 0.5 --lr-step 1000 --weight-decay 1e-5 --threads 1 --checkpoint-every 100 --log-every 50
mkdir -p src/equigrasp/pretrained_models/geodexgrasp-shadow
cp "$RUN/train/model/config.json" "$RUN/train/model/model.safetensors" src/equigrasp/pretrained_models/geodexgrasp-shadow/
echo "copied $RUN/train/model into src/equigrasp/pretrained_models/geodexgrasp-shadow/"
