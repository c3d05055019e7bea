# The recipe of zoo:pusht (see make.sh): paper defaults for PushT, sized for ~45 minutes of
# training on a 2-core CPU.
tokenizer:
  chunk: 5
  layers: 2
  codebook_size: 16
  steps: 6000
  holdout_fraction: 0.1
  seed: 0
policy:
  obs_window: 5
  n_layer: 6
  n_head: 6
  n_embd: 120
  beta: 0.1
  # Heads of 128 hidden units, not 256: act() then costs under 1.5x the GPT's forward
  # pass at batch 1 on a CPU (docs/results.md), with no loss of closed-loop quality.
  head_hidden: 128
train:
  steps: 20000
  batch_size: 256
  lr: 0.0003
  checkpoint_every: 2000
  keep_checkpoints: 10
  seed: 0
