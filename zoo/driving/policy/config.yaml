policy:
  obs_window: 1
  n_layer: 6
  n_head: 6
  n_embd: 120
  dropout: 0.0
  beta: 0.1
  primary_weight: 1.0
  offset_weight: 10.0
  offset_codes: sampled
  focal_gamma: 2.0
  autoregressive: true
  offset: true
  head_hidden: 256
obs_dim: 506
observation:
  cameras: []
  state: []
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
    - 32
    - 64
    - 64
    - 128
  tokens:
    layout: driving
    width: 64
    layers: 2
    heads: 4
    dropout: 0.0
env: driving
fps: null
train:
  steps: 6000
  batch_size: 256
  lr: 0.0003
  weight_decay: 0.0002
  warmup_steps: 500
  grad_clip: 1.0
  checkpoint_every: 1000
  keep_checkpoints: 6
  log_every: 50
  holdout_fraction: 0.0
  seed: 0
  eval_every: 2000
  eval_episodes: 50
  eval_seed: 200000
  precision: fp32
