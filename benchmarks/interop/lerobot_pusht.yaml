# A short training on PushT demos written by LeRobot's own writer and imported with
# `vqbet data import --format lerobot` (benchmarks/interop/lerobot_check.sh): zoo:pusht-image's
# shapes, a few hundred steps, enough to show the imported store trains and evaluates.
tokenizer:
  chunk: 5
  layers: 2
  codebook_size: 16
  steps: 1000
  holdout_fraction: 0.1
  seed: 0
policy:
  obs_window: 5
  n_layer: 6
  n_head: 6
  n_embd: 120
  beta: 0.1
  head_hidden: 128
observation:
  cameras: [img]
  state: [agent_pos]
  encoder:
    kind: compact
    feature_dim: 64
    crop: 84
    channels: [16, 32, 64, 64]
train:
  steps: 300
  batch_size: 64
  lr: 0.0003
  checkpoint_every: 100
  eval_every: 0
  seed: 0
