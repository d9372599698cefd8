#!/usr/bin/env bash
# Retrain the shipped grasp evaluator, equigrasp.load_evaluator("evaluator-shadow").
#
#   bash bench/train_evaluator.sh [RUN_DIR]      (default runs/evaluator-shadow)
#
# 1. the shipped model's own samples, judged (256 per shadow-v1 object, default and dexgraspbench
#    presets): datasets/shadow-v1-samples, committed; resumable, about 35 min on one core;
# 2. the evaluator on the train splits of shadow-v1 (synthesised grasps) and of those samples,
#    the weights of lowest validation loss kept; about 8 min on one free core;
# 3. copied into the package; commit it from there.
set -euo pipefail
RUN=${1:-runs/evaluator-shadow}
OMP_NUM_THREADS=1 python bench/judged_samples.py --model geodexgrasp-shadow --data datasets/shadow-v1 \
  --splits train,val,test --n 256 --out datasets/shadow-v1-samples
OMP_NUM_THREADS=1 equigrasp train evaluator --data datasets/shadow-v1,datasets/shadow-v1-samples --out "$RUN" \
  --steps-evaluator 3000 --batch-size 64 --lr 1e-3 --lr-gamma 0.5 --lr-step 1000 --weight-decay 1e-4 --threads 1 \
  --checkpoint-every 250 --log-every 100
mkdir -p src/equigrasp/pretrained_models/evaluator-shadow
cp "$RUN/model/config.json" "$RUN/model/model.safetensors" src/equigrasp/pretrained_models/evaluator-shadow/
echo "copied $RUN/model into src/equigrasp/pretrained_models/evaluator-shadow/"
