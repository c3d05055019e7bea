#!/usr/bin/env bash
# The commands that make zoo:ur3blockpush, run from the repository root on a 2-core CPU: 1000
# oracle demos with a little action noise (a tenth of the largest action), then the UR3
# recipe at the paper's size (src/vqbet_cli/recipes/ur3blockpush.yaml). The checkpoint is
# chosen on seeds 200000..: 100 episodes for each of the second half's checkpoints, the best
# blocks_mean among those that keep both orders (mode entropy >= 0.5 bits; on the first
# build, step 6000 scored 1.91 but pushed block 1 first in 93 of 94 completed episodes).
# The card's evaluation is on seeds 100000..
set -euo pipefail
source zoo/lib.sh
RUN=${RUN:-runs/ur3blockpush}
DATA=runs/data/ur3blockpush-1000.zarr
RECIPE=src/vqbet_cli/recipes/ur3blockpush.yaml

if [[ ! -e $DATA ]]; then
  vqbet data collect --env ur3blockpush --episodes 1000 --workers 2 --noise 0.1 --out "$DATA"
fi
vqbet train --stage all --data "$DATA" --run "$RUN" --config "$RECIPE" --device cpu
vqbet eval --run "$RUN" --checkpoint all --since 6000 --env ur3blockpush --episodes 100 \
  --seed 200000 --batch 50 --no-plots
STEP=${STEP:?set STEP to the checkpoint chosen on seeds 200000.. above}

vqbet zoo add "$RUN" --checkpoint "$STEP" --name ur3blockpush --out zoo/ur3blockpush --force
vqbet eval --policy zoo:ur3blockpush --env ur3blockpush --episodes 100 --seed 100000
N100=$(latest_eval eval/zoo-ur3blockpush ur3blockpush 100000 100)

COMMANDS=(
  "vqbet data collect --env ur3blockpush --episodes 1000 --workers 2 --noise 0.1 --out $DATA"
  "vqbet train --stage all --data $DATA --run $RUN --config $RECIPE --device cpu"
  "vqbet eval --run $RUN --checkpoint all --since 6000 --env ur3blockpush --episodes 100 --seed 200000 --batch 50 --no-plots"
  "vqbet zoo add $RUN --checkpoint $STEP --name ur3blockpush --out zoo/ur3blockpush --force"
  "vqbet eval --policy zoo:ur3blockpush --env ur3blockpush --episodes 100 --seed 100000"
)
EVALS=("$N100")
zoo_card "$RUN" zoo/ur3blockpush --checkpoint "$STEP" --name ur3blockpush \
  --description "VQ-BeT on 1000 UR3 BlockPush oracle demos (2 orders), trained on a 2-core CPU"
