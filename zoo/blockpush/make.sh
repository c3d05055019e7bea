#!/usr/bin/env bash
# The exact commands that made zoo:blockpush, run from the repository root on a 2-core CPU
# (about 50 minutes of training in all). Three rounds: a policy on plain oracle demos, then
# twice a policy on demos the oracle finished after an earlier policy began them
# (`--takeover`, docs/blockpush.md), the second round pooling both earlier policies.
set -euo pipefail
source zoo/lib.sh
ROUND0=runs/bp-n003
ROUND1=runs/bp-takeover
RUN=${RUN:-runs/bp-takeover2}
RECIPE=src/vqbet_cli/recipes/blockpush.yaml
# Checkpoints are evaluated on seeds 200000-200099 while training, never on the reported ones.
TRAIN_EVALS=(--eval-every 4000 --eval-episodes 100 --eval-seed 200000)

vqbet data collect --env blockpush --episodes 1000 --workers 2 --noise 0.003 \
  --out runs/data/blockpush-n003.zarr
vqbet train --stage all --data runs/data/blockpush-n003.zarr --run "$ROUND0" --config "$RECIPE" --device cpu

vqbet data collect --env blockpush --episodes 2000 --workers 2 --noise 0.003 \
  --takeover "$ROUND0" --takeover-share 0.5 --out runs/data/blockpush-takeover.zarr
vqbet train --stage all --data runs/data/blockpush-takeover.zarr --run "$ROUND1" --config "$RECIPE" \
  --device cpu "${TRAIN_EVALS[@]}"

vqbet data collect --env blockpush --episodes 3000 --workers 2 --noise 0.003 \
  --takeover "$ROUND0" --takeover "$ROUND1" --takeover-share 0.67 \
  --out runs/data/blockpush-takeover2.zarr
vqbet train --stage all --data runs/data/blockpush-takeover2.zarr --run "$RUN" --config "$RECIPE" \
  --device cpu "${TRAIN_EVALS[@]}"

# The last step (20000) was also the best on seeds 200000-200099 (p2 0.81). Sampling stays
# at temperature 1. The card quotes an evaluation of the shipped folder itself
# (zoo:blockpush, its policy hash): the run is exported first, evaluated on the reported
# seeds, and the card written after.
vqbet zoo add "$RUN" --name blockpush --out zoo/blockpush --force
vqbet eval --policy zoo:blockpush --env blockpush --episodes 100 --seed 100000
N100=$(latest_eval eval/zoo-blockpush blockpush 100000 100)

COMMANDS=(
  "vqbet data collect --env blockpush --episodes 1000 --workers 2 --noise 0.003 --out runs/data/blockpush-n003.zarr"
  "vqbet train --stage all --data runs/data/blockpush-n003.zarr --run $ROUND0 --config $RECIPE --device cpu"
  "vqbet data collect --env blockpush --episodes 2000 --workers 2 --noise 0.003 --takeover $ROUND0 --takeover-share 0.5 --out runs/data/blockpush-takeover.zarr"
  "vqbet train --stage all --data runs/data/blockpush-takeover.zarr --run $ROUND1 --config $RECIPE --device cpu ${TRAIN_EVALS[*]}"
  "vqbet data collect --env blockpush --episodes 3000 --workers 2 --noise 0.003 --takeover $ROUND0 --takeover $ROUND1 --takeover-share 0.67 --out runs/data/blockpush-takeover2.zarr"
  "vqbet train --stage all --data runs/data/blockpush-takeover2.zarr --run $RUN --config $RECIPE --device cpu ${TRAIN_EVALS[*]}"
  "vqbet zoo add $RUN --name blockpush --out zoo/blockpush --force"
  "vqbet eval --policy zoo:blockpush --env blockpush --episodes 100 --seed 100000"
)
EVALS=("$N100")
zoo_card "$RUN" zoo/blockpush --name blockpush \
  --description "VQ-BeT on BlockPush oracle demos (4 modes) with two rounds of takeover demos, trained on a 2-core CPU"
