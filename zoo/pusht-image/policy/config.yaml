policy:
  obs_window: 5
  n_layer: 6
  n_head: 6
  n_embd: 120
  dropout: 0.1
  beta: 0.1
  primary_weight: 1.0
  offset_weight: 10.0
  offset_codes: sampled
  focal_gamma: 2.0
  autoregressive: false
  offset: true
  head_hidden: 128
obs_dim: 66
observation:
  cameras:
  - img
  state:
  - agent_pos
  encoder:
    kind: compact
    feature_dim: 64
    crop: 84
    shared: false
    frozen_weights: null
    image_size:
    - 96
    - 96
    channels:
    - 16
    - 32
    - 64
    - 64
parts:
  img:
  - 96
  - 96
  - 3
  agent_pos:
  - 2
state_dim: 2
env: pusht-image
fps: null
train:
  steps: 40000
  batch_size: 64
  lr: 0.0003
  weight_decay: 0.0002
  warmup_steps: 500
  grad_clip: 1.0
  checkpoint_every: 1000
  keep_checkpoints: 40
  log_every: 50
  holdout_fraction: 0.0
  seed: 0
  eval_every: 2000
  eval_episodes: 20
  eval_seed: 200000
  precision: fp32
