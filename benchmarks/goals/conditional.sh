#!/usr/bin/env bash
# The conditional (goal-commanded) BlockPush and PushT results of docs/results.md, from the
# repository root on a 2-core CPU: VQ-BeT with goal tokens, its checkpoint kept by the
# commanded-goal score on selection seeds 200000.. during training (train.eval_every), then
# reported on seeds 100000.. against goals drawn from the held-out demos.
#   benchmarks/goals/conditional.sh blockpush|pusht
set -euo pipefail
case "${1:?blockpush or pusht}" in
  blockpush)
    DATA=runs/data/blockpush-goal.zarr
    RUN=${RUN:-runs/bp-goal}
    if [[ ! -e $DATA ]]; then
      vqbet data collect --env blockpush --episodes 3000 --workers 2 --noise 0.003 \
        --takeover zoo:blockpush --takeover-share 0.67 --out "$DATA"
    fi
    vqbet train --stage all --data "$DATA" --run "$RUN" \
      --config benchmarks/configs/blockpush_goal.yaml --device cpu
    vqbet eval --run "$RUN" --checkpoint best --env blockpush --episodes 100 --seed 100000 \
      --goals random --no-plots
    ;;
  pusht)
    DATA=runs/data/pusht.zarr
    RUN=${RUN:-runs/pusht-goal}
    if [[ ! -e $DATA ]]; then
      vqbet data import ../shared/data/pusht/pusht_cchi_v7_replay.zarr \
        --format diffusion-policy --out "$DATA"
    fi
    vqbet train --stage all --data "$DATA" --run "$RUN" \
      --config benchmarks/configs/pusht_goal.yaml --device cpu
    vqbet eval --run "$RUN" --checkpoint best --env pusht --episodes 100 --seed 100000 \
      --goals random --no-plots
    ;;
  *)
    echo "conditional.sh: blockpush or pusht, not $1" >&2
    exit 2
    ;;
esac
