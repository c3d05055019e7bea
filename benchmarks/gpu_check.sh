#!/usr/bin/env bash
# The CUDA path in a few minutes, on a machine with an NVIDIA GPU and a CUDA build of torch
# already installed: run from the repository root. Writes every result under OUT_DIR
# (default runs/gpu-check) and prints a summary line per check.
#   1. a few training steps of every method on CUDA, in fp32 and with bf16 autocast;
#   2. the traced sampling graph on CUDA against the CPU (benchmarks/gpu/sampling_codes.py);
#   3. `vqbet eval --device cuda` of zoo:pusht;
#   4. `vqbet benchmark --device cuda --json`.
set -euo pipefail
OUT_DIR=${OUT_DIR:-runs/gpu-check}
mkdir -p "$OUT_DIR"
python -c "import torch; assert torch.cuda.is_available(), 'no CUDA device'; print(torch.__version__, torch.cuda.get_device_name(0))" | tee "$OUT_DIR/device.txt"
python -m pip install -q --no-deps -e .
export PYTHONUNBUFFERED=1

DATA=$OUT_DIR/blockpush-20.zarr
[[ -e $DATA ]] || vqbet data collect --env blockpush --episodes 20 --out "$DATA"
cat > "$OUT_DIR/steps.yaml" <<'YAML'
tokenizer: {steps: 200, batch_size: 256}
train: {steps: 100, batch_size: 64, checkpoint_every: 100, log_every: 50}
YAML
for method in vqbet bc bet diffusion-c diffusion-t c-beso; do
  for precision in fp32 bf16; do
    run=$OUT_DIR/train-$method-$precision
    vqbet train --stage all --method "$method" --data "$DATA" --run "$run" --force \
      --config "$OUT_DIR/steps.yaml" --device cuda --precision "$precision" \
      > "$OUT_DIR/train-$method-$precision.log" 2>&1 \
      && echo "train $method $precision: $(grep '^policy:' "$OUT_DIR/train-$method-$precision.log")" \
      || echo "train $method $precision: FAILED (see $OUT_DIR/train-$method-$precision.log)"
  done
done
vqbet train --stage all --method cfg-beso --goal-window 2 --data "$DATA" \
  --run "$OUT_DIR/train-cfg-beso" --force --config "$OUT_DIR/steps.yaml" --device cuda \
  > "$OUT_DIR/train-cfg-beso.log" 2>&1 && echo "train cfg-beso: ok" || echo "train cfg-beso: FAILED"

python benchmarks/gpu/sampling_codes.py --policy zoo:pusht --json | tee "$OUT_DIR/sampling_codes.json"
vqbet eval --policy zoo:pusht --env pusht --episodes 20 --seed 100000 --device cuda \
  --dtype float32 --no-plots --json > "$OUT_DIR/eval.json" && echo "eval: $OUT_DIR/eval.json"
vqbet benchmark --policy zoo:pusht --device cuda --dtype float32 --json \
  > "$OUT_DIR/benchmark.json" && echo "benchmark: $OUT_DIR/benchmark.json"
