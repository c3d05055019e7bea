#!/usr/bin/env bash
# The exact commands that made zoo:kitchen, run from the repository root on a 2-core CPU
# (about 15 minutes of data collection and an hour of training). The scripted expert's demos
# (1132 episodes, 4 of the 7 tasks each, in a random order), then the Kitchen recipe: the
# paper's sizes with 32 codes per layer, autoregressive code heads and the offset learnt on
# the target's own codes (docs/kitchen.md says why).
set -euo pipefail
source zoo/lib.sh
RUN=${RUN:-runs/kitchen-true}
DATA=runs/data/kitchen-1132.zarr
RECIPE=src/vqbet_cli/recipes/kitchen.yaml

vqbet data collect --env kitchen --episodes 1132 --workers 2 --noise 0.02 --out "$DATA"
vqbet train --stage all --data "$DATA" --run "$RUN" --config "$RECIPE" --device cpu \
  --eval-every 5000 --eval-episodes 20 --eval-seed 200000

# The sampling temperature is chosen on seeds 200000-200099, never on the reported ones: the
# most tasks among the temperatures whose task orders keep within 25% of the data's entropy.
for t in 0.7 1.0; do
  vqbet eval --run "$RUN" --env kitchen --episodes 100 --seed 200000 --data "$DATA" \
    --batch 50 --temperature "$t" --no-plots
done
printf 'temperature: 0.7\n' > "$RUN/sampling.yaml"
vqbet eval --run "$RUN" --env kitchen --episodes 100 --seed 100000 --data "$DATA" --batch 50
N100=$(latest_eval "$RUN/eval" kitchen 100000 100)

COMMANDS=(
  "vqbet data collect --env kitchen --episodes 1132 --workers 2 --noise 0.02 --out $DATA"
  "vqbet train --stage all --data $DATA --run $RUN --config $RECIPE --device cpu --eval-every 5000 --eval-episodes 20 --eval-seed 200000"
  "vqbet eval --run $RUN --env kitchen --episodes 100 --seed 200000 --data $DATA --batch 50 --temperature 0.7 --no-plots"
  "vqbet eval --run $RUN --env kitchen --episodes 100 --seed 100000 --data $DATA --batch 50"
)
EVALS=("$N100")
zoo_card "$RUN" zoo/kitchen --name kitchen \
  --description "VQ-BeT on 1132 scripted-expert Franka Kitchen episodes (4 of 7 tasks in any order), trained on a 2-core CPU"
