#!/usr/bin/env bash
# The exact commands that made zoo:pusht, run from the repository root with the shared PushT
# demos beside it, on a 2-core CPU. (The tokenizer and the policy stage were run as two
# commands; `vqbet train --stage all` with the same config does both in one.)
set -euo pipefail
source zoo/lib.sh
DEMOS=../shared/data/pusht/pusht_cchi_v7_replay.zarr
RUN=${RUN:-runs/pusht-h128}
DATA=runs/data/pusht.zarr
CONFIG=zoo/pusht/train.yaml

vqbet data import "$DEMOS" --format diffusion-policy --out "$DATA"
vqbet train --stage vq --data "$DATA" --run "$RUN" --config "$CONFIG" --device cpu
vqbet train --stage gpt --run "$RUN" --config "$CONFIG" --device cpu

# The checkpoint is chosen on seeds 200000-200199 (every kept checkpoint), the best four there
# (steps 8000, 12000, 14000, 16000) evaluated again on 300000-300199, never on the reported
# seeds 100000-100499: step 12000 was best on both (docs/notebook/results.md, "How the
# checkpoint was chosen").
vqbet eval --run "$RUN" --checkpoint all --env pusht --episodes 200 --seed 200000
for step in 8000 12000 14000 16000; do
  vqbet eval --run "$RUN" --checkpoint "$step" --env pusht --episodes 200 --seed 300000
done

# The card quotes evaluations of the shipped folder itself (zoo:pusht, its policy hash): the
# checkpoint is exported first, evaluated on the reported seeds, and the card written after.
vqbet zoo add "$RUN" --checkpoint 12000 --name pusht --out zoo/pusht --force
vqbet eval --policy zoo:pusht --env pusht --episodes 50 --seed 100000
vqbet eval --policy zoo:pusht --env pusht --episodes 500 --seed 100000 --no-plots
N50=$(latest_eval eval/zoo-pusht pusht 100000 50)
N500=$(latest_eval eval/zoo-pusht pusht 100000 500)

COMMANDS=(
  "vqbet data import $DEMOS --format diffusion-policy --out $DATA"
  "vqbet train --stage vq --data $DATA --run $RUN --config $CONFIG --device cpu"
  "vqbet train --stage gpt --run $RUN --config $CONFIG --device cpu"
  "vqbet eval --run $RUN --checkpoint all --env pusht --episodes 200 --seed 200000"
  "vqbet eval --run $RUN --checkpoint STEP --env pusht --episodes 200 --seed 300000"
  "vqbet zoo add $RUN --checkpoint 12000 --name pusht --out zoo/pusht --force"
  "vqbet eval --policy zoo:pusht --env pusht --episodes 50 --seed 100000"
  "vqbet eval --policy zoo:pusht --env pusht --episodes 500 --seed 100000 --no-plots"
)
EVALS=("$N50" "$N500")  # the card's headline: the 50 episodes
zoo_card "$RUN" zoo/pusht --checkpoint 12000 --name pusht \
  --description "VQ-BeT on the 206 PushT human demos (9 keypoints + agent), trained on a 2-core CPU"
