#!/usr/bin/env bash
# The commands that made the pictures in this folder, run from the repository root.
# The plots are those `vqbet eval` writes, reduced to 64 colours to keep the repository small.
set -euo pipefail
OUT=docs/img
small() { python -c "import sys; from PIL import Image; Image.open(sys.argv[1]).convert('RGB').quantize(64).save(sys.argv[2], optimize=True)" "$1" "$2"; }
for env in pusht blockpush; do
  episodes=$([ "$env" = pusht ] && echo 50 || echo 100)
  vqbet eval --policy "zoo:$env" --env "$env" --episodes "$episodes" --seed 100000
  folder=$(ls -d "eval/zoo-$env/$env-seed100000-n$episodes-"*/ | tail -1)
  small "$folder/data_vs_policy.png" "$OUT/${env}_data_vs_policy.png"
  small "$folder/scores.png" "$OUT/${env}_scores.png"
done
vqbet rollout --policy zoo:pusht --episodes 1 --seed 100001 --video "$OUT/pusht_rollout.gif" --size 128 --force
vqbet rollout --policy zoo:blockpush --episodes 2 --seed 100009 --video "$OUT/blockpush_rollout.gif" --size 128 --force
