#!/usr/bin/env bash
# The exact commands that made zoo:blockpush, run from the repository root on a 2-core CPU.
set -euo pipefail
RUN=${RUN:-runs/bp-n003}
DATA=runs/data/blockpush-n003.zarr
vqbet data collect --env blockpush --episodes 1000 --workers 2 --noise 0.003 --out "$DATA"
vqbet train --stage all --data "$DATA" --run "$RUN" --config src/vqbet_cli/recipes/blockpush.yaml --device cpu
# Sampling stays at temperature 1: on seeds 200000-200099 it gave p2 0.67 against 0.59 at
# temperature 0.5 (never chosen on the reported seeds).
vqbet zoo add "$RUN" --name blockpush --out zoo/blockpush --force \
  --description "VQ-BeT on 1000 BlockPush oracle demos (4 modes), trained on a 2-core CPU"
vqbet eval --policy zoo:blockpush --env blockpush --episodes 100 --seed 100000
