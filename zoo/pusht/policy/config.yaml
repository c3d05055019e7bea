policy:
  obs_window: 5
  n_layer: 6
  n_head: 6
  n_embd: 120
  dropout: 0.1
  beta: 0.1
  primary_weight: 1.0
  offset_weight: 10.0
  focal_gamma: 2.0
  autoregressive: false
  offset: true
  head_hidden: 256
obs_dim: 20
env: pusht
fps: null
train:
  steps: 20000
  batch_size: 256
  lr: 0.0003
  weight_decay: 0.0002
  warmup_steps: 500
  grad_clip: 1.0
  checkpoint_every: 2000
  log_every: 50
  holdout_fraction: 0.0
  seed: 0
