#!/usr/bin/env bash
# The conditional (goal-commanded) BlockPush and PushT results of docs/results.md, from the
# repository root on a 2-core CPU: VQ-BeT with goal tokens; every kept checkpoint evaluated
# on 100 selection seeds (200000..) against goals drawn from the held-out demos, ranked by
# the goal score; the chosen one (STEP) reported on seeds 100000...
#   benchmarks/goals/conditional.sh blockpush|pusht            # train, then the sweep
#   STEP=N benchmarks/goals/conditional.sh blockpush|pusht     # ... and the report
set -euo pipefail
case "${1:?blockpush or pusht}" in
  blockpush)
    DATA=runs/data/blockpush-goal.zarr
    RUN=${RUN:-runs/bp-goal}
    if [[ ! -e $DATA ]]; then
      vqbet data collect --env blockpush --episodes 3000 --workers 2 --noise 0.003 \
        --takeover zoo:blockpush --takeover-share 0.67 --out "$DATA"
    fi
    if [[ ! -e $RUN/policy/manifest.json ]]; then
      vqbet train --stage all --data "$DATA" --run "$RUN" \
        --config benchmarks/configs/blockpush_goal.yaml --device cpu
    fi
    ENV=blockpush
    ;;
  pusht)
    DATA=runs/data/pusht.zarr
    RUN=${RUN:-runs/pusht-goal}
    if [[ ! -e $DATA ]]; then
      vqbet data import ../shared/data/pusht/pusht_cchi_v7_replay.zarr \
        --format diffusion-policy --out "$DATA"
    fi
    if [[ ! -e $RUN/policy/manifest.json ]]; then
      vqbet train --stage all --data "$DATA" --run "$RUN" \
        --config benchmarks/configs/pusht_goal.yaml --device cpu
    fi
    ENV=pusht
    ;;
  *)
    echo "conditional.sh: blockpush or pusht, not $1" >&2
    exit 2
    ;;
esac
if [[ -z ${STEP:-} ]]; then
  vqbet eval --run "$RUN" --checkpoint all --env "$ENV" --episodes 100 --seed 200000 \
    --goals random --no-plots
else
  vqbet eval --run "$RUN" --checkpoint "$STEP" --env "$ENV" --episodes 100 --seed 100000 \
    --goals random --no-plots
fi
