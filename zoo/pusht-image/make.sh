#!/usr/bin/env bash
# The commands that make zoo:pusht-image, run from the repository root with the shared PushT
# demos beside it, on a 2-core CPU. The policy trains for hours: an interrupted training
# continues, bit for bit, with the same command plus --resume (RESUME=1 ./make.sh; on
# another machine, zoo/pusht-image/resume.sh restore first).
# STEP is the checkpoint shipped, chosen on the selection seeds (200000..) by the second
# command group; the reported seeds (100000..) are used only on the shipped folder.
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

# The checkpoint: every kept one on 100 selection seeds, never on the reported ones.
vqbet eval --run "$RUN" --checkpoint all --env pusht-image --episodes 100 --seed 200000
STEP=${STEP:?set STEP to the checkpoint chosen on seeds 200000.. above}

vqbet zoo add "$RUN" --checkpoint "$STEP" --name pusht-image --out zoo/pusht-image --force
vqbet eval --policy zoo:pusht-image --env pusht-image --episodes 50 --seed 100000
vqbet eval --policy zoo:pusht-image --env pusht-image --episodes 500 --seed 100000 --no-plots
N50=$(latest_eval eval/zoo-pusht-image pusht-image 100000 50)
N500=$(latest_eval eval/zoo-pusht-image pusht-image 100000 500)

COMMANDS=(
  "vqbet data import $DEMOS --format diffusion-policy --out $DATA"
  "vqbet train --stage all --data $DATA --run $RUN --config $CONFIG --device cpu"
  "vqbet eval --run $RUN --checkpoint all --env pusht-image --episodes 100 --seed 200000"
  "vqbet zoo add $RUN --checkpoint $STEP --name pusht-image --out zoo/pusht-image --force"
  "vqbet eval --policy zoo:pusht-image --env pusht-image --episodes 50 --seed 100000"
  "vqbet eval --policy zoo:pusht-image --env pusht-image --episodes 500 --seed 100000 --no-plots"
)
EVALS=("$N50" "$N500")
zoo_card "$RUN" zoo/pusht-image --checkpoint "$STEP" --name pusht-image \
  --description "VQ-BeT on the PushT human demos' 96x96 frames + agent position (compact CNN), trained on a 2-core CPU"

# The latency of the shipped policy at batch 1, its encoder pass beside its GPT's.
vqbet benchmark --policy zoo:pusht-image --methods vqbet --dtype float32 --threads 2 --json
