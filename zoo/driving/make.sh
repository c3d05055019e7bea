#!/usr/bin/env bash
# The commands that make zoo:driving, run from the repository root on a 2-core CPU: 1000
# successful expert drives through highway-env's intersection (plans with acceleration noise
# 0.1 executed, the noise-free plans stored), then the driving recipe (the paper's nuScenes
# setting: src/vqbet_cli/recipes/driving.yaml; about 20 minutes of training here). The
# checkpoint is chosen on seeds 200000..: 100 episodes for each checkpoint from step 3000,
# the best success rate; the card's evaluation is on seeds 100000..
set -euo pipefail
source zoo/lib.sh
RUN=${RUN:-runs/driving}
DATA=runs/data/driving-1000.zarr
RECIPE=src/vqbet_cli/recipes/driving.yaml

if [[ ! -e $DATA ]]; then
  vqbet data collect --env driving --episodes 1000 --workers 2 --noise 0.1 --record-clean \
    --successful-only --out "$DATA"
fi
vqbet train --stage all --data "$DATA" --run "$RUN" --config "$RECIPE" --device cpu
vqbet eval --run "$RUN" --checkpoint all --since 3000 --env driving --episodes 100 \
  --seed 200000 --batch 50 --no-plots
STEP=${STEP:?set STEP to the checkpoint chosen on seeds 200000.. above}

vqbet zoo add "$RUN" --checkpoint "$STEP" --name driving --out zoo/driving --force
vqbet eval --policy zoo:driving --env driving --episodes 100 --seed 100000
N100=$(latest_eval eval/zoo-driving driving 100000 100)

COMMANDS=(
  "vqbet data collect --env driving --episodes 1000 --workers 2 --noise 0.1 --record-clean --successful-only --out $DATA"
  "vqbet train --stage all --data $DATA --run $RUN --config $RECIPE --device cpu"
  "vqbet eval --run $RUN --checkpoint all --since 3000 --env driving --episodes 100 --seed 200000 --batch 50 --no-plots"
  "vqbet zoo add $RUN --checkpoint $STEP --name driving --out zoo/driving --force"
  "vqbet eval --policy zoo:driving --env driving --episodes 100 --seed 100000"
)
EVALS=("$N100")
zoo_card "$RUN" zoo/driving --checkpoint "$STEP" --name driving \
  --description "VQ-BeT on 1000 expert drives through highway-env's intersection (3 missions), trained on a 2-core CPU"
