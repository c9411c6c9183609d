#!/usr/bin/env bash
# Makes the real datasets of docs/footage.md from the fetched videos
# (`make footage`, `make teacher`, `make build` first): records each video
# through the pipeline (`hde run --record-tracks … --record-actors all`),
# labels the crops with the pose teacher (and the walkers' motion where the
# camera is fixed), and splits Market Street and Sports2D by track into the
# real training and validation sets, holding out the tracks of
# train/footage/*-val.csv and clearing the labels found wrong by eye
# (train/footage/*-rejected.csv): lists by content, which name a crop by its
# frame and box, so they hold for any recording of the video.
#
#   tools/real-data.sh [RUNS]          (default RUNS=runs)
#
# Writes RUNS/footage/{market-street,sports2d} (the recordings),
# RUNS/real/{ms-train-checked,ms-val,s2d-train,s2d-val} (index files naming
# the recordings' crops) and RUNS/vtest-tracks (vtest.avi's frames 0-349
# only: frames 350-794 are reserved for evaluation). A recording or a
# labelling that is already there is kept (delete its folder to make it
# again); the splits are always written again. About 10 minutes on a
# 2-core machine, most of it the teacher.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-runs}
HDE=target/release/hde
TRAIN=target/release/hde-train
for b in "$HDE" "$TRAIN"; do
    [ -x "$b" ] || { echo "$b is missing: run make build first" >&2; exit 1; }
done
[ -f .deps/media/market-street-1906.mp4 ] || { echo ".deps/media has no footage: run make footage first" >&2; exit 1; }

# record NAME CONFIG [hde run flags]: the recording, unless it is there.
record() {
    local name=$1 config=$2 dir
    shift 2
    dir=$RUNS/$name
    if [ -f "$dir/sessions.jsonl" ]; then
        echo "$dir: recorded already (kept)"
        return
    fi
    rm -rf "$dir"
    "$HDE" run --config "$config" --record-tracks "$dir" --record-actors all "$@"
}

# label DIR [hde-train label flags]: the labels, unless they are there.
label() {
    local dir=$1
    shift
    if [ -f "$dir/labels.csv" ]; then
        echo "$dir: labelled already (kept)"
        return
    fi
    "$TRAIN" label "$dir" --teacher pose "$@"
}

record footage/market-street train/footage/market-street.toml
record footage/sports2d train/footage/sports2d.toml
record vtest-tracks deploy/vtest.toml --frames 350
label "$RUNS/footage/market-street"                # a moving camera: no motion labels
label "$RUNS/footage/sports2d" --from-motion
label "$RUNS/vtest-tracks" --from-motion

# The validation tracks are those of the recording the labels were checked
# on (train/footage/*-val.csv, by content; made with --every 4 --offset 0
# and --every 5 --offset 4 and --save-val), so every machine holds out the
# same people.
"$TRAIN" split "$RUNS/footage/market-street" --val-list train/footage/market-street-val.csv \
    --reject train/footage/market-street-rejected.csv \
    --train "$RUNS/real/ms-train-checked" --val "$RUNS/real/ms-val"
"$TRAIN" split "$RUNS/footage/sports2d" --val-list train/footage/sports2d-val.csv \
    --train "$RUNS/real/s2d-train" --val "$RUNS/real/s2d-val"
