#!/usr/bin/env bash
# The exact commands that made zoo:pusht, run from the repository root with the shared PushT
# demos beside it, on a 2-core CPU. (The tokenizer and the policy stage were run as two
# commands; `vqbet train --stage all` with the same config does both in one.)
set -euo pipefail
DEMOS=../shared/data/pusht/pusht_cchi_v7_replay.zarr
RUN=${RUN:-runs/pusht-h128}
vqbet data import "$DEMOS" --format diffusion-policy --out runs/data/pusht.zarr
vqbet train --stage vq --data runs/data/pusht.zarr --run "$RUN" --config zoo/pusht/train.yaml --device cpu
vqbet train --stage gpt --run "$RUN" --config zoo/pusht/train.yaml --device cpu
# The checkpoint is chosen on seeds 200000-200199 (every kept checkpoint) and confirmed on
# 300000-300199, never on the reported seeds 100000-100499: step 12000 was best on both.
python benchmarks/checkpoint_sweep.py "$RUN" --env pusht --episodes 200 --seed 200000
for step in 12000 14000 16000 20000; do
  vqbet eval --run "$RUN" --checkpoint "$step" --env pusht --episodes 200 --seed 300000
done
vqbet zoo add "$RUN" --checkpoint 12000 --name pusht --out zoo/pusht --force \
  --description "VQ-BeT on the 206 PushT human demos (9 keypoints + agent), trained on a 2-core CPU"
vqbet eval --policy zoo:pusht --env pusht --episodes 50 --seed 100000
vqbet eval --policy zoo:pusht --env pusht --episodes 500 --seed 100000
