policy:
  obs_window: 10
  n_layer: 6
  n_head: 6
  n_embd: 120
  dropout: 0.0
  beta: 0.1
  primary_weight: 1.0
  offset_weight: 10.0
  offset_codes: 'true'
  focal_gamma: 2.0
  autoregressive: true
  offset: true
  head_hidden: 256
obs_dim: 30
goal:
  window: 10
  source: sequence
env: kitchen
fps: null
train:
  steps: 10000
  batch_size: 256
  lr: 0.0003
  weight_decay: 0.0002
  warmup_steps: 500
  grad_clip: 1.0
  checkpoint_every: 1000
  keep_checkpoints: 10
  log_every: 50
  holdout_fraction: 0.05
  seed: 0
  eval_every: 2000
  eval_episodes: 20
  eval_seed: 200000
  precision: fp32
