#!/usr/bin/env bash
# Retrain the shipped default model, equigrasp.load("geodexgrasp-shadow"), from datasets/shadow-v1.
#
#   bash bench/train_default_model.sh [RUN_DIR]      (default runs/geodexgrasp-shadow)
#
# Resumable: rerun the same command after an interruption; finished stages are skipped.
# The model since issue 17: bench/configs/geodexgrasp-shadow-fit.json (the v1 sizes with the
# cosine schedule, x0-prediction and trailing timesteps, which let stage 3 fit: BENCHMARKS.md
# "Fitting"); stages 2-3 in one process of batch 32, one torch thread (0.24 s a pose step on a
# free core); no joint-tuning stage. The encoder is pre-trained as for the v1 model (the
# shipped model's encoder is this command's output, and the fitted model reused it). The last
# step copies the model into the package; commit it from there.
set -euo pipefail
RUN=${1:-runs/geodexgrasp-shadow}
equigrasp pretrain --objects primitives,household:24,shapes:14 --exclude-test-of datasets/shadow-v1 \
  --points 1024 --out "$RUN/encoder" --steps 600 --batch-size 8 --lr-gamma 0.5 --lr-step 300 \
  --config bench/configs/encoder-medium.json --threads 1 --checkpoint-every 50
equigrasp train geodexgrasp --data datasets/shadow-v1 --encoder "$RUN/encoder" \
  --config bench/configs/geodexgrasp-shadow-fit.json --out "$RUN/train" \
  --steps-rotation 600 --steps-pose 3000 --batch-size 32 \
  --lr-gamma 0.5 --lr-step 1000 --weight-decay 1e-5 --threads 1 --checkpoint-every 100 --log-every 100
mkdir -p src/equigrasp/pretrained_models/geodexgrasp-shadow
cp "$RUN/train/model/config.json" "$RUN/train/model/model.safetensors" src/equigrasp/pretrained_models/geodexgrasp-shadow/
echo "copied $RUN/train/model into src/equigrasp/pretrained_models/geodexgrasp-shadow/"
