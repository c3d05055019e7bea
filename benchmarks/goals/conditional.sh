#!/usr/bin/env bash
# The conditional (goal-commanded) BlockPush and PushT results of docs/results.md, from the
# repository root on a 2-core CPU: VQ-BeT with goal tokens; every kept checkpoint evaluated
# on 100 selection seeds (200000..) against goals drawn from the held-out demos, ranked by
# the goal score; the chosen one (STEP) reported on seeds 100000...
#   benchmarks/goals/conditional.sh blockpush|pusht            # train, then the sweep
#   STEP=N benchmarks/goals/conditional.sh blockpush|pusht     # ... and the report
# GOAL_SOURCE=scene (with RUN=runs/bp-goal-scene) trains on the goals evaluation builds from
# each demo's scene instead of the config's source (final).
set -euo pipefail

# Train the run, or continue it: a stopped policy stage resumes from its last checkpoint.
train() {
  local data=$1 run=$2 config=$3
  if [[ -e $run/policy/manifest.json ]]; then
    return
  elif compgen -G "$run/policy/checkpoints/step_*" >/dev/null; then
    vqbet train --stage gpt --run "$run" --device cpu --resume
    return
  fi
  local source=()
  if [[ -n ${GOAL_SOURCE:-} ]]; then
    source=(--goal-source "$GOAL_SOURCE")
  fi
  if [[ -e $run/tokenizer/manifest.json ]]; then
    vqbet train --stage gpt --run "$run" --config "$config" --device cpu "${source[@]}"
  else
    vqbet train --stage all --data "$data" --run "$run" --config "$config" --device cpu \
      "${source[@]}"
  fi
}

case "${1:?blockpush or pusht}" in
  blockpush)
    DATA=runs/data/blockpush-goal.zarr
    RUN=${RUN:-runs/bp-goal}
    if [[ ! -e $DATA ]]; then
      vqbet data collect --env blockpush --episodes 3000 --workers 2 --noise 0.003 \
        --takeover zoo:blockpush --takeover-share 0.67 --out "$DATA"
    fi
    train "$DATA" "$RUN" benchmarks/configs/blockpush_goal.yaml
    ENV=blockpush
    ;;
  pusht)
    DATA=runs/data/pusht.zarr
    RUN=${RUN:-runs/pusht-goal}
    if [[ ! -e $DATA ]]; then
      vqbet data import ../shared/data/pusht/pusht_cchi_v7_replay.zarr \
        --format diffusion-policy --out "$DATA"
    fi
    train "$DATA" "$RUN" benchmarks/configs/pusht_goal.yaml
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
