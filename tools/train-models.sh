#!/usr/bin/env bash
# Trains the bundled heading models again, as their cards say
# (models/heading-mobilenet-a025.md, models/heading-mobilenet-a025-vtest.md):
#
#   1. the synthetic sets: the blocks look's training set (train2) and two
#      sets of street-look persons (street-wide at train2's views, street at
#      the real footage's sizes);
#   2. the street stage: the synthetic-only model trained on, synthetic
#      crops only, half of them street persons;
#   3. the default: the street stage fine-tuned semi-supervised on the
#      checked real footage of `make real-data` (no frame of vtest.avi);
#   4. the vtest model: the default fine-tuned on vtest.avi's frames 0-349.
#
#   tools/train-models.sh [RUNS] [MODELS]   (defaults: runs, RUNS/models)
#
# Needs `make build` and `make real-data` first (RUNS/real, RUNS/vtest-tracks).
# Writes the sets under RUNS/data, the runs under RUNS/default-*, RUNS/vtest-ft
# and the two exported, mirror-averaged models into MODELS (not models/:
# compare them with the bundled ones, `hde-train eval`, before copying). A set
# or a finished run that is there is kept; a run that was stopped resumes from
# its last checkpoint. About 45 minutes on a 2-core machine.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-runs}
MODELS=${2:-$RUNS/models}
TRAIN=target/release/hde-train
[ -x "$TRAIN" ] || { echo "$TRAIN is missing: run make build first" >&2; exit 1; }
for d in real/ms-train-checked real/ms-val real/s2d-train real/s2d-val vtest-tracks; do
    [ -e "$RUNS/$d" ] || { echo "$RUNS/$d is missing: run make real-data first" >&2; exit 1; }
done
mkdir -p "$MODELS"

# synthetic OUT [gen-synthetic flags]: the set, unless it is there (rendered
# beside it and moved in whole, so a stopped render is not kept).
synthetic() {
    local out=$RUNS/data/$1
    shift
    if [ -f "$out/index.csv" ]; then
        echo "$out: rendered already (kept)"
        return
    fi
    rm -rf "$out" "$out.partial"
    "$TRAIN" gen-synthetic --out "$out.partial" "$@"
    mv "$out.partial" "$out"
}

# train OUT [train flags]: the run, resumed if it was stopped, kept if done.
train() {
    local out=$RUNS/$1
    shift
    if [ -f "$out/model.onnx" ]; then
        echo "$out: trained already (kept)"
        return
    fi
    "$TRAIN" train --val "$RUNS/real/ms-val,$RUNS/real/s2d-val" \
        --freeze-batch-norm --balance-classes "$@" --out "$out"
}

synthetic train2 --seed 20000 --sequences 480 --frames 24
synthetic street-wide --seed 50000 --sequences 480 --frames 24 --actors person --look street
synthetic street --seed 30000 --sequences 240 --frames 24 --actors person \
    --range-m 5,12 --elevation-deg 5,35 --look street

D=$RUNS/data
train default-street-stage --data "$D/train2,$D/street-wide,$D/street" --mix 1,0.5,0.5 \
    --init models/heading-mobilenet-a025-synthetic.onnx \
    --lr 5e-4 --iterations 1500 --validate-every 250 --seed 21
train default-ft --data "$D/train2,$D/street,$RUNS/real/ms-train-checked,$RUNS/real/s2d-train" \
    --mix 1,0.5,1,0.3 --init "$RUNS/default-street-stage" --augment-real \
    --lr 1e-3 --iterations 1500 --seed 1
"$TRAIN" export --checkpoint "$RUNS/default-ft" --mirror-average \
    --out "$MODELS/heading-mobilenet-a025.onnx"

train vtest-ft --data "$D/train2,$RUNS/vtest-tracks" --mix 1,1 \
    --init "$MODELS/heading-mobilenet-a025.onnx" --augment-real \
    --lr 1e-3 --iterations 1500 --validate-every 250 --seed 11
"$TRAIN" export --checkpoint "$RUNS/vtest-ft" --mirror-average \
    --out "$MODELS/heading-mobilenet-a025-vtest.onnx"
echo "models in $MODELS: score them with hde-train eval (the cards' commands)"
