#!/usr/bin/env bash
# The commands that make zoo:ant, run from the repository root on a 2-core CPU: 1000 expert
# demos with action noise 0.1 on every motor command, then the Ant recipe at the paper's size
# (src/vqbet_cli/recipes/ant.yaml: window 100; about 5.6 hours of training here). The
# checkpoint is chosen on seeds 200000..: 100 episodes for each of the second half's
# checkpoints, the best goals_mean; the card's evaluation is on seeds 100000..
set -euo pipefail
source zoo/lib.sh
RUN=${RUN:-runs/ant}
DATA=runs/data/ant-1000.zarr
RECIPE=src/vqbet_cli/recipes/ant.yaml

if [[ ! -e $DATA ]]; then
  vqbet data collect --env ant --episodes 1000 --workers 2 --noise 0.1 --out "$DATA"
fi
# An interrupted training goes on, exactly, with `vqbet train --stage gpt --run runs/ant
# --resume --device cpu`; then run this script's lines after the training.
vqbet train --stage all --data "$DATA" --run "$RUN" --config "$RECIPE" --device cpu
vqbet eval --run "$RUN" --checkpoint all --since 6000 --env ant --episodes 100 --seed 200000 \
  --batch 50 --no-plots
STEP=${STEP:?set STEP to the checkpoint chosen on seeds 200000.. above}

vqbet zoo add "$RUN" --checkpoint "$STEP" --name ant --out zoo/ant --force
vqbet eval --policy zoo:ant --env ant --episodes 100 --seed 100000
N100=$(latest_eval eval/zoo-ant ant 100000 100)

COMMANDS=(
  "vqbet data collect --env ant --episodes 1000 --workers 2 --noise 0.1 --out $DATA"
  "vqbet train --stage all --data $DATA --run $RUN --config $RECIPE --device cpu"
  "vqbet eval --run $RUN --checkpoint all --since 6000 --env ant --episodes 100 --seed 200000 --batch 50 --no-plots"
  "vqbet zoo add $RUN --checkpoint $STEP --name ant --out zoo/ant --force"
  "vqbet eval --policy zoo:ant --env ant --episodes 100 --seed 100000"
)
EVALS=("$N100")
zoo_card "$RUN" zoo/ant --checkpoint "$STEP" --name ant \
  --description "VQ-BeT on 1000 Multimodal Ant expert demos (24 orders), trained on a 2-core CPU"
