#!/usr/bin/env bash
# The scaling curve of issue 17 item 6: success on the same unseen objects (shadow-v1's 16 test
# objects, which shadow-v2 keeps in test) against the number of training objects.
#
#   bash bench/scaling_curve.sh [SUBSETS] [RUN_DIR]   (default "train_38 train_150"; runs/scaling)
#
# For each nested subset of datasets/shadow-v2 (subsets.json: train_38 is shadow-v1's 38
# training objects at scales 0.80, 1 and 1.25; train_150, train_500, train_946 add objects), the
# shipped model's recipe (bench/train_default_model.sh: its frozen encoder, the fitted config,
# 600 rotation and 3000 pose steps) trains on the subset's instances, and
# bench/geodexgrasp_benchmark.py judges 32 samples per test object. The point at 38 base objects
# without scales is the shipped model itself (BENCHMARKS.md "Fitting"). Resumable: finished runs
# and tables are skipped. A subset whose instances are not all built yet is refused
# (`equigrasp card datasets/shadow-v2` shows how far the build is).
set -euo pipefail
SUBSETS=${1:-"train_38 train_150"}
RUN=${2:-runs/scaling}
ENC="$RUN/encoder"
if [ ! -f "$ENC/encoder.safetensors" ]; then
    python - "$ENC" <<'PY'
import sys
import equigrasp
from equigrasp.methods.geodexgrasp.train import save_encoder
save_encoder(equigrasp.load("geodexgrasp-shadow").encoder, sys.argv[1])
PY
fi
for subset in $SUBSETS; do
    python - "$subset" <<'PY'
import sys
from equigrasp.data.dataset import split_objects
from equigrasp.data.shards import load_index
ids = split_objects("datasets/shadow-v2", sys.argv[1])
missing = [i for i in ids if i not in load_index("datasets/shadow-v2")["objects"]]
if missing:
    sys.exit(f"{sys.argv[1]}: {len(missing)} of its {len(ids)} instances are not built yet (e.g. {missing[0]})")
PY
    OMP_NUM_THREADS=1 equigrasp train geodexgrasp --data datasets/shadow-v2 --train-split "$subset" \
      --encoder "$ENC" --config bench/configs/geodexgrasp-shadow-fit.json --out "$RUN/$subset" \
      --steps-rotation 600 --steps-pose 3000 --batch-size 32 --lr-gamma 0.5 --lr-step 1000 \
      --weight-decay 1e-5 --threads 1 --checkpoint-every 100 --log-every 100
    [ -f "$RUN/$subset-table/table.md" ] || OMP_NUM_THREADS=1 python bench/geodexgrasp_benchmark.py \
      --data datasets/shadow-v1 --split test --n 32 --model "$subset=$RUN/$subset/model:dpmsolver++:10" \
      --threads 1 --out "$RUN/$subset-table"
    cat "$RUN/$subset-table/table.md"
done
