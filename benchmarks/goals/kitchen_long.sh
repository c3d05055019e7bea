#!/usr/bin/env bash
# Goal-conditioned Kitchen on the 30000-step schedule (benchmarks/configs/kitchen_goal_30k.yaml),
# from the repository root on a 2-core CPU: zoo:kitchen-goal's data and recipe, three times
# the steps. Run it again after a stop: a stopped policy stage resumes from its last
# checkpoint. Then the kept checkpoints are evaluated on the selection seeds (200000..), as
# zoo/kitchen-goal/make.sh does, and STEP=N reports the chosen one on seeds 100000...
#   benchmarks/goals/kitchen_long.sh            # train or resume, then the selection sweep
#   STEP=N benchmarks/goals/kitchen_long.sh     # ... and the report
set -euo pipefail
DATA=runs/data/kitchen-1132.zarr
RUN=${RUN:-runs/kitchen-goal-30k}
CONFIG=benchmarks/configs/kitchen_goal_30k.yaml

if [[ ! -e $DATA ]]; then
  vqbet data collect --env kitchen --episodes 1132 --workers 2 --noise 0.02 --out "$DATA"
fi
if [[ -e $RUN/policy/manifest.json ]]; then
  :
elif compgen -G "$RUN/policy/checkpoints/step_*" >/dev/null; then
  vqbet train --stage gpt --run "$RUN" --device cpu --resume
elif [[ -e $RUN/tokenizer/manifest.json ]]; then
  vqbet train --stage gpt --run "$RUN" --config "$CONFIG" --device cpu
else
  vqbet train --stage all --data "$DATA" --run "$RUN" --config "$CONFIG" --device cpu
fi
if [[ -z ${STEP:-} ]]; then
  vqbet eval --run "$RUN" --checkpoint all --since 15000 --env kitchen --episodes 100 \
    --seed 200000 --goals random --batch 50 --no-plots
  exit 0
fi
vqbet eval --run "$RUN" --checkpoint "$STEP" --env kitchen --episodes 100 --seed 100000 \
  --goals random --batch 50
