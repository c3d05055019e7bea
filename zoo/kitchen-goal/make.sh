#!/usr/bin/env bash
# The commands that make zoo:kitchen-goal, run from the repository root on a 2-core CPU: the
# expert's demos as zoo:kitchen's (1132 episodes, 4 of the 7 tasks each in a random order,
# their order recorded in meta/env_mode), then the goal-conditioned Kitchen recipe. The
# reported evaluation commands 100 task sequences drawn from the held-out demos (seeds
# 100000..); the checkpoint is chosen on seeds 200000.. only.
set -euo pipefail
source zoo/lib.sh
RUN=${RUN:-runs/kitchen-goal}
DATA=runs/data/kitchen-1132.zarr
CONFIG=zoo/kitchen-goal/train.yaml

if [[ ! -e $DATA ]]; then
  vqbet data collect --env kitchen --episodes 1132 --workers 2 --noise 0.02 --out "$DATA"
fi
vqbet train --stage all --data "$DATA" --run "$RUN" --config "$CONFIG" --device cpu

# The second half of the kept checkpoints: the evaluations during training rose at every one
# (goal_tasks_mean 0.80, 1.20, 1.45, 1.65, 1.65 at steps 2000 .. 10000, 20 episodes).
vqbet eval --run "$RUN" --checkpoint all --since 6000 --env kitchen --episodes 100 --seed 200000 \
  --goals random --batch 50 --no-plots
STEP=${STEP:?set STEP to the checkpoint chosen on seeds 200000.. above}

vqbet zoo add "$RUN" --checkpoint "$STEP" --name kitchen-goal --out zoo/kitchen-goal --force
vqbet eval --policy zoo:kitchen-goal --env kitchen --episodes 100 --seed 100000 \
  --goals random --goal-data "$DATA" --batch 50
N100=$(latest_eval eval/zoo-kitchen-goal kitchen 100000 100)

COMMANDS=(
  "vqbet data collect --env kitchen --episodes 1132 --workers 2 --noise 0.02 --out $DATA"
  "vqbet train --stage all --data $DATA --run $RUN --config $CONFIG --device cpu"
  "vqbet eval --run $RUN --checkpoint all --since 6000 --env kitchen --episodes 100 --seed 200000 --goals random --batch 50 --no-plots"
  "vqbet zoo add $RUN --checkpoint $STEP --name kitchen-goal --out zoo/kitchen-goal --force"
  "vqbet eval --policy zoo:kitchen-goal --env kitchen --episodes 100 --seed 100000 --goals random --goal-data $DATA --batch 50"
)
EVALS=("$N100")
zoo_card "$RUN" zoo/kitchen-goal --checkpoint "$STEP" --name kitchen-goal \
  --description "Goal-conditioned VQ-BeT on 1132 scripted-expert Franka Kitchen episodes: commanded four-task sequences, trained on a 2-core CPU"
