#!/usr/bin/env bash
# The exact commands that made zoo:blockpush, run from the repository root on a 2-core CPU.
set -euo pipefail
RUN=${RUN:-runs/zoo-blockpush}
DATA=runs/data/blockpush.zarr
vqbet data collect --env blockpush --episodes 1000 --noise 0.01 --workers 2 --out "$DATA"
vqbet train --stage all --data "$DATA" --run "$RUN" --config src/vqbet_cli/recipes/blockpush.yaml --device cpu
vqbet zoo add "$RUN" --name blockpush --out zoo/blockpush --force \
  --description "VQ-BeT on 1000 BlockPush oracle demos (4 modes), trained on a 2-core CPU"
vqbet eval --policy zoo:blockpush --env blockpush --episodes 100 --seed 100000
