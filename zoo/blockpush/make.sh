#!/usr/bin/env bash
# The exact commands that made zoo:blockpush, run from the repository root on a 2-core CPU.
set -euo pipefail
RUN=${RUN:-runs/zoo-blockpush2}
DATA=runs/data/blockpush-clean.zarr
vqbet data collect --env blockpush --episodes 1000 --workers 2 --out "$DATA"
vqbet train --stage all --data "$DATA" --run "$RUN" --config src/vqbet_cli/recipes/blockpush.yaml --device cpu
# Sampling temperature 0.5 was chosen on seeds 200000-200099 (T = 1 / 0.5 / 0.1 gave
# p2 0.46 / 0.53 / 0.52), never on the reported seeds.
printf 'temperature: 0.5\n' > "$RUN/sampling.yaml"
vqbet zoo add "$RUN" --name blockpush --out zoo/blockpush --force \
  --description "VQ-BeT on 1000 BlockPush oracle demos (4 modes), trained on a 2-core CPU"
vqbet eval --policy zoo:blockpush --env blockpush --episodes 100 --seed 100000
