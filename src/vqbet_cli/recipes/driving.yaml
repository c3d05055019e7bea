# Driving at the paper's nuScenes setting (VQ-BeT's hyper-parameter table): observation
# window 1, a plan of 6 waypoints tokenized as one chunk (the action is the whole plan, 12
# numbers), 10 codes per layer, autoregressive codes, latent 512, GPT 6 layers / 6 heads /
# 120 wide, beta 0.1. The observation is the driving token layout (mission, ego state,
# history and up to 15 objects), embedded per type with two attention layers across them.
tokenizer:
  chunk: 1
  layers: 2
  codebook_size: 10
  latent_dim: 512
  hidden_dim: 128
  steps: 3000
  batch_size: 1024
  holdout_fraction: 0.05
policy:
  obs_window: 1
  n_layer: 6
  n_head: 6
  n_embd: 120
  beta: 0.1
  dropout: 0.0
  autoregressive: true
observation:
  tokens:
    layout: driving
    width: 64
    layers: 2
    heads: 4
train:
  steps: 6000
  batch_size: 256
  lr: 0.0003
  checkpoint_every: 1000
  keep_checkpoints: 6
  eval_every: 2000
  eval_episodes: 50
  eval_seed: 200000
# The baselines on the same tokens, data and budget (`--method bc|diffusion-t`): each reads
# one step and predicts the whole plan.
bc:
  obs_window: 1
  chunk: 1
  hidden: 512
  layers: 3
  dropout: 0.1
diffusion:
  obs_window: 1
  chunk: 1
  hidden: 256
  n_layer: 4
  n_head: 4
