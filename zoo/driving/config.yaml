data: runs/data/driving-1000.zarr
tokenizer:
  chunk: 1
  layers: 2
  codebook_size: 10
  latent_dim: 512
  hidden_dim: 128
  ema_decay: 0.8
  commitment_weight: 1.0
  kmeans_init: true
  dead_code_threshold: 0.001
  steps: 3000
  batch_size: 1024
  lr: 0.003
  weight_decay: 0.0001
  holdout_fraction: 0.05
  seed: 0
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
method: vqbet
bc:
  obs_window: 1
  chunk: 1
  hidden: 512
  layers: 3
  dropout: 0.1
bet:
  obs_window: 5
  chunk: 5
  bins: 24
  kmeans_iters: 100
  kmeans_seed: 0
  n_layer: 6
  n_head: 6
  n_embd: 120
  dropout: 0.1
  head_hidden: 256
  focal_gamma: 2.0
  offset_weight: 10.0
diffusion:
  obs_window: 1
  chunk: 1
  backbone: conv
  train_steps: 100
  inference_steps: 10
  scheduler: ddim
  hidden: 256
  beta_schedule: squaredcos
  beta_start: 0.0001
  beta_end: 0.02
  clip_sample: 5.0
  levels: 2
  kernel: 5
  groups: 8
  n_layer: 4
  n_head: 4
  dropout: 0.0
  ema_power: 0.75
  ema_max_decay: 0.9999
beso:
  obs_window: 2
  chunk: 8
  hidden: 256
  n_layer: 4
  n_head: 4
  dropout: 0.0
  sigma_data: 0.5
  sigma_min: 0.001
  sigma_max: 80.0
  rho: 7.0
  sigma_mean: -1.2
  sigma_std: 1.2
  sampling_steps: 3
  guided: false
  goal_dropout: 0.1
  guidance: 1.5
  ema_power: 0.75
  ema_max_decay: 0.9999
data_fraction: 1.0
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
goal:
  window: 0
  source: final
