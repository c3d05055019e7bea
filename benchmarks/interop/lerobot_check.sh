#!/usr/bin/env bash
# LeRobot interoperability, checked against LeRobot's own writer and reader (not a vqbet
# dependency: it lives in its own environment). Run from the repository root with the shared
# PushT demos beside it:
#
#   LEROBOT_PY=/path/to/lerobot-venv/bin/python benchmarks/interop/lerobot_check.sh
#
# The environment: python -m venv V; V/bin/pip install lerobot==0.4.4 zarr, where pip can
# resolve lerobot's torch pin; else, as on a machine whose only torch 2.x wheels are newer,
# V/bin/pip install torch==2.14.1 torchvision==0.29.1 torchcodec==1.0.0 accelerate zarr
# "datasets>=4,<5" "huggingface-hub<0.36" "av>=15,<16" jsonlines einops draccus==0.10.0
# deepdiff termcolor pandas and V/bin/pip install --no-deps lerobot==0.4.4 (torchcodec
# needs FFmpeg's shared libraries: apt-get install libavcodec-dev libavformat-dev ...).
#
# 1. 50 PushT episodes written by LeRobotDataset.create/add_frame/save_episode (state, action,
#    one camera as AV1 mp4), imported, every value compared with LeRobotDataset's own reading,
#    trained on for 300 steps and evaluated.
# 2. The shared PushT store exported with `vqbet data export --format lerobot` and read back
#    by LeRobotDataset: lengths, values and fps against the store (every fifth frame's pixels).
set -euo pipefail
PY=${LEROBOT_PY:?set LEROBOT_PY to the python of an environment with LeRobot}
DEMOS=${DEMOS:-../shared/data/pusht/pusht_cchi_v7_replay.zarr}
WORK=${WORK:-runs/interop}
mkdir -p "$WORK"
rm -rf "$WORK/lerobot-written" "$WORK/imported.zarr" "$WORK/exported" "$WORK/run"

"$PY" benchmarks/interop/lerobot_write.py --zarr "$DEMOS" --episodes 50 --out "$WORK/lerobot-written"
vqbet data import "$WORK/lerobot-written" --format lerobot --out "$WORK/imported.zarr" \
  --env pusht-image --rename observation.image=img,observation.state=agent_pos
"$PY" benchmarks/interop/lerobot_compare.py --lerobot "$WORK/lerobot-written" \
  --store "$WORK/imported.zarr" --pairs action=action,observation.state=agent_pos \
  --cameras observation.image=img | tee "$WORK/import-compare.json"
vqbet train --stage all --data "$WORK/imported.zarr" --run "$WORK/run" \
  --config benchmarks/interop/lerobot_pusht.yaml --device cpu
vqbet eval --run "$WORK/run" --env pusht-image --episodes 20 --seed 100000 --no-plots

vqbet data export "$DEMOS" --format lerobot --out "$WORK/exported" --fps 10
"$PY" benchmarks/interop/lerobot_compare.py --lerobot "$WORK/exported" --store "$DEMOS" \
  --fps 10 --pairs action=action,observation.state=state,observation.keypoint=keypoint \
  --cameras observation.images.img=img --every 5 | tee "$WORK/export-compare.json"
