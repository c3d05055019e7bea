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
action_dim: 12
