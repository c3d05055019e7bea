#!/usr/bin/env bash
# The commands that make zoo:pusht-image, run from the repository root with the shared PushT
# demos beside it, on a 2-core CPU. The policy trains for hours: an interrupted training
# continues, bit for bit, with the same command plus --resume (RESUME=1 ./make.sh; on
# another machine, zoo/pusht-image/resume.sh restore first).
# The reported seeds (100000..) are used only on the shipped folder.
set -euo pipefail
source zoo/lib.sh
DEMOS=../shared/data/pusht/pusht_cchi_v7_replay.zarr
RUN=${RUN:-runs/pusht-image}
DATA=runs/data/pusht.zarr
CONFIG=zoo/pusht-image/train.yaml

if [[ ${RESUME:-0} == 1 ]]; then
  vqbet train --stage all --run "$RUN" --config "$CONFIG" --device cpu --resume
else
  vqbet data import "$DEMOS" --format diffusion-policy --out "$DATA"
  vqbet train --stage all --data "$DATA" --run "$RUN" --config "$CONFIG" --device cpu
fi

# The checkpoint, chosen on 100 selection seeds, never on the reported ones: the three best
# of the training's own 20-episode evaluations from step 30000 on, each on seeds 200000..;
# STEP is the one with the highest final coverage (30000 in the training that made the
# shipped model: 0.745, against 0.735 at 38000 and 0.696 at 32000).
CANDIDATES=(30000 32000 38000)
for step in "${CANDIDATES[@]}"; do
  vqbet eval --run "$RUN" --checkpoint "$step" --env pusht-image --episodes 100 --seed 200000 \
    --no-plots
done
STEP=${STEP:-30000}

vqbet zoo add "$RUN" --checkpoint "$STEP" --name pusht-image --out zoo/pusht-image --force
vqbet eval --policy zoo:pusht-image --env pusht-image --episodes 50 --seed 100000
vqbet eval --policy zoo:pusht-image --env pusht-image --episodes 500 --seed 100000 --no-plots
N50=$(latest_eval eval/zoo-pusht-image pusht-image 100000 50)
N500=$(latest_eval eval/zoo-pusht-image pusht-image 100000 500)
# The latency of the shipped policy at batch 1, its encoder pass beside its GPT's.
vqbet benchmark --policy zoo:pusht-image --methods vqbet --dtype float32 --threads 2 --json

COMMANDS=(
  "vqbet data import $DEMOS --format diffusion-policy --out $DATA"
  "vqbet train --stage all --data $DATA --run $RUN --config $CONFIG --device cpu"
  "vqbet eval --run $RUN --checkpoint 30000 --env pusht-image --episodes 100 --seed 200000 --no-plots"
  "vqbet eval --run $RUN --checkpoint 32000 --env pusht-image --episodes 100 --seed 200000 --no-plots"
  "vqbet eval --run $RUN --checkpoint 38000 --env pusht-image --episodes 100 --seed 200000 --no-plots"
  "vqbet zoo add $RUN --checkpoint $STEP --name pusht-image --out zoo/pusht-image --force"
  "vqbet eval --policy zoo:pusht-image --env pusht-image --episodes 50 --seed 100000"
  "vqbet eval --policy zoo:pusht-image --env pusht-image --episodes 500 --seed 100000 --no-plots"
)
EVALS=("$N50" "$N500")
zoo_card "$RUN" zoo/pusht-image --checkpoint "$STEP" --name pusht-image \
  --description "VQ-BeT on the PushT human demos' 96x96 frames + agent position (compact CNN), trained on a 2-core CPU"
