#!/usr/bin/env bash
# Copies a training run's small files into results/training/<run name> for the repository: the CSV
# logs, the training curve, the settings, the latest and best policies, and checkpoint.json (the step
# of the newest checkpoint). Checkpoints and replays stay out of the repository: to continue a
# committed run, make its checkpoint again by re-running its command (docs/training.md, "Continuing a
# committed run").
#
#   tools/snapshot-training.sh runs/train-lb-s0 [results/training]
set -euo pipefail
run=${1:?usage: tools/snapshot-training.sh RUN_FOLDER [DEST_PARENT]}
dest_parent=${2:-results/training}
[[ -f "$run/checkpoint.json" ]] || { echo "snapshot-training: $run has no checkpoint.json" >&2; exit 1; }
name=$(basename "$run")
dest="$dest_parent/$name"
ckpt=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["dir"])' "$run/checkpoint.json")
tmp="$dest.tmp"
rm -rf "$tmp"
mkdir -p "$tmp"
for f in config.json sim.toml episodes.csv losses.csv eval.csv training_curve.svg policy.safetensors best.safetensors checkpoint.json; do
    [[ -f "$run/$f" ]] && cp "$run/$f" "$tmp/"
done
rm -rf "$dest"
mv "$tmp" "$dest"
echo "snapshot-training: $run -> $dest ($(du -sh "$dest" | cut -f1); its checkpoint $ckpt stays in $run)"
