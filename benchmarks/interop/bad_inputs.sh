#!/usr/bin/env bash
# What `vqbet data import` says about broken LeRobot datasets and HDF5 files: each case is a
# damaged copy of a small dataset that `vqbet data export` writes from the shared PushT
# demos (5 episodes); every import must fail with one line on stderr, a non-zero exit code
# and no output. Run from the repository root: benchmarks/interop/bad_inputs.sh
set -uo pipefail
DEMOS=${DEMOS:-../shared/data/pusht/pusht_cchi_v7_replay.zarr}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
python - "$DEMOS" "$WORK/small.zarr" <<'PY'
import sys
from vqbet_cli.data.store import EpisodeStore, iter_episodes
src = EpisodeStore.open(sys.argv[1])
out = EpisodeStore.create(sys.argv[2], env=None, fps=10.0, action_keys=["action"], image_keys=["img"])
for index, episode in enumerate(iter_episodes(src, ["img", "state", "action"])):
    if index == 5:
        break
    out.append_episode({**episode, "img": episode["img"].astype("uint8")})
out.close()
PY
vqbet data export "$WORK/small.zarr" --format lerobot --out "$WORK/good" > /dev/null
VIDEO=videos/observation.images.img/chunk-000/file-000.mp4

case_copy() { rm -rf "$WORK/case"; cp -r "$WORK/good" "$WORK/case"; }
try() {
  local what=$1 source=$2
  shift 2
  local err rc
  err=$(vqbet data import "$source" --out "$WORK/out.zarr" "$@" 2>&1 >/dev/null)
  rc=$?
  local lines
  lines=$(printf '%s\n' "$err" | wc -l)
  local written=no
  [[ -e $WORK/out.zarr ]] && written=YES
  printf '%s | exit %s | %s line(s) | written: %s | %s\n' "$what" "$rc" "$lines" "$written" \
    "${err//$WORK/\$WORK}"
}

case_copy; rm "$WORK/case/data/chunk-000/file-000.parquet"
try "missing parquet" "$WORK/case" --format lerobot
case_copy; rm "$WORK/case/$VIDEO"
try "missing mp4" "$WORK/case" --format lerobot
case_copy
python - "$WORK/case/$VIDEO" <<'PY'
import sys
import numpy as np
from vqbet_cli.data.video import FrameWriter
writer = FrameWriter(sys.argv[1], 10)
writer.write(np.zeros((300, 96, 96, 3), np.uint8))  # fewer frames than the rows
writer.close()
PY
try "mismatched frame counts" "$WORK/case" --format lerobot
case_copy
python - "$WORK/case/meta/info.json" <<'PY'
import json, sys
info = json.load(open(sys.argv[1]))
info["features"]["observation.images.img"]["info"]["video.codec"] = "prores_xyz"
json.dump(info, open(sys.argv[1], "w"))
PY
try "unknown codec" "$WORK/case" --format lerobot
case_copy; sed -i 's/"v3.0"/"v2.1"/' "$WORK/case/meta/info.json"
try "v2.1 layout" "$WORK/case" --format lerobot
python -c "import h5py, sys; h5py.File(sys.argv[1], 'w').create_group('mask')" "$WORK/nodata.hdf5"
try "HDF5 without data/" "$WORK/nodata.hdf5" --format robomimic
