#!/usr/bin/env bash
# Continue zoo:pusht-image's training where it stopped, on this machine or another one.
#   zoo/pusht-image/resume.sh pack     # runs/pusht-image -> checkpoints/pusht-image/ (untracked: copy it along)
#   zoo/pusht-image/resume.sh restore  # checkpoints/pusht-image/ -> runs/pusht-image, data imported
#   RESUME=1 zoo/pusht-image/make.sh   # trains on from the packed checkpoint (bit for bit)
# The pack holds what --resume reads: the run's config and manifest, the tokenizer artefact,
# the newest policy checkpoint, the training and evaluation logs and the best policy so far.
set -euo pipefail
RUN=${RUN:-runs/pusht-image}
PACK=checkpoints/pusht-image
DEMOS=../shared/data/pusht/pusht_cchi_v7_replay.zarr
DATA=runs/data/pusht.zarr

case ${1:-} in
  pack)
    newest=$(ls -d "$RUN"/policy/checkpoints/step_* | tail -1)
    rm -rf "$PACK.tmp"
    mkdir -p "$PACK.tmp/tokenizer" "$PACK.tmp/policy/checkpoints"
    cp "$RUN"/config.yaml "$RUN"/manifest.json "$PACK.tmp/"
    find "$RUN/tokenizer" -maxdepth 1 -type f -exec cp {} "$PACK.tmp/tokenizer/" \;
    cp -r "$newest" "$PACK.tmp/policy/checkpoints/"
    cp "$RUN"/policy/log.jsonl "$RUN"/policy/evals.jsonl "$PACK.tmp/policy/"
    if [[ -d $RUN/policy/best ]]; then cp -r "$RUN/policy/best" "$PACK.tmp/policy/"; fi
    rm -rf "$PACK" && mv "$PACK.tmp" "$PACK"
    echo "packed $newest into $PACK"
    ;;
  restore)
    if [[ -e $RUN ]]; then echo "$RUN exists: nothing restored" >&2; exit 1; fi
    mkdir -p "$(dirname "$RUN")"
    cp -r "$PACK" "$RUN"
    if [[ ! -e $DATA ]]; then
      vqbet data import "$DEMOS" --format diffusion-policy --out "$DATA"
    fi
    echo "restored $RUN from $PACK"
    ;;
  *)
    echo "usage: $0 pack|restore" >&2
    exit 2
    ;;
esac
