#!/usr/bin/env bash
# Issue 6's ablations (the paper's Table 3 rows a-e) and data efficiency (25 / 50 / 100 % of each
# training object's grasps), every variant with the same step budget, then one benchmark table.
#
#   bash bench/geodexgrasp_ablations.sh RUN_DIR ENCODER_DIR [ROTATION POSE JOINT] [N]
#
# ENCODER_DIR: the pre-trained encoder of the default model (bench/train_default_model.sh).
# Rows without pre-training use a frozen, randomly initialised encoder of the same size (the
# paper trains it with the task instead; on a CPU that costs ~5 s a step, so we test whether the
# pre-trained features matter against random equivariant ones). Coupled rows have no rotation
# stage and get its steps in stage 3. Resumable: rerun the same command.
# DATA (default datasets/shadow-v1) names the dataset; point it at a frozen copy
# (git archive COMMIT datasets/shadow-v1 | tar -x -C DIR) while synthesis is still adding to it,
# so that every row trains on the same grasps.
set -euo pipefail
RUN=$1; ENCODER=$2; R=${3:-600}; P=${4:-1000}; J=${5:-100}; N=${6:-32}
DATA=${DATA:-datasets/shadow-v1}
BASE=bench/configs/geodexgrasp-shadow.json
COMMON=(--data "$DATA" --batch-size 32 --lr-gamma 0.5 --lr-step 1000 --weight-decay 1e-5 --threads 1 --checkpoint-every 100 --log-every 50)
mkdir -p "$RUN/configs"
python - "$BASE" "$RUN/configs" "$ENCODER" "$RUN/random-encoder" <<'PY'
import json, sys, torch
from equigrasp.methods.geodexgrasp.train import load_encoder, save_encoder
from equigrasp.models.sim3 import SIM3Encoder
base, out, encoder, random_dir = sys.argv[1:]
config = json.load(open(base))
variants = {
    "a-coupled": {"coupled": True, "directions": "none", "condition_shape": False},
    "b-decoupled": {"directions": "none", "condition_rotation": False, "condition_shape": False},
    "c-pose-features": {"condition_shape": False},
    "d-shape-features": {},
}
for name, changes in variants.items():
    json.dump({k: v for k, v in (config | changes).items() if not (changes.get("coupled") and k == "ipdf")},
              open(f"{out}/{name}.json", "w"), indent=1)
torch.manual_seed(0)
save_encoder(SIM3Encoder(load_encoder(encoder).config), random_dir)
PY
train() {  # name config encoder extra... (METHOD: geodexgrasp unless set)
  local name=$1 config=$2 encoder=$3; shift 3
  equigrasp train "${METHOD:-geodexgrasp}" "${COMMON[@]}" --config "$config" --encoder "$encoder" --out "$RUN/$name" "$@"
}
METHOD=coupled train a-coupled "$RUN/configs/a-coupled.json" "$RUN/random-encoder" --augment rotation --steps-pose $((R + P)) --steps-joint "$J"
train b-decoupled "$RUN/configs/b-decoupled.json" "$RUN/random-encoder" --steps-rotation "$R" --steps-pose "$P" --steps-joint "$J"
train c-pose-features "$RUN/configs/c-pose-features.json" "$RUN/random-encoder" --steps-rotation "$R" --steps-pose "$P" --steps-joint "$J"
train d-shape-features "$RUN/configs/d-shape-features.json" "$RUN/random-encoder" --steps-rotation "$R" --steps-pose "$P" --steps-joint "$J"
for pair in 100:1 50:0.5 25:0.25; do
  train "e-pretrained-${pair%%:*}" "$BASE" "$ENCODER" --grasp-fraction "${pair#*:}" \
    --steps-rotation "$R" --steps-pose "$P" --steps-joint "$J"
done
python bench/geodexgrasp_benchmark.py --data "$DATA" --split test --n "$N" \
  --model "a coupled (random encoder)=$RUN/a-coupled/model" \
  --model "b decoupled=$RUN/b-decoupled/model" \
  --model "c + Theta_e, Theta_d=$RUN/c-pose-features/model" \
  --model "d + Theta_s, Theta_i=$RUN/d-shape-features/model" \
  --model "e + pre-training (100 % of the grasps)=$RUN/e-pretrained-100/model" \
  --model "e, 50 % of the grasps=$RUN/e-pretrained-50/model" \
  --model "e, 25 % of the grasps=$RUN/e-pretrained-25/model" \
  --presets default,dexgraspbench --out "$RUN/table"
