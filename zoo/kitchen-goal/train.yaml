# The recipe of the coming zoo:kitchen-goal (see make.sh): zoo:kitchen's (the Kitchen recipe,
# src/vqbet_cli/recipes/kitchen.yaml) conditioned on a goal of 10 observations (the paper's
# window), taken from each training window's own episode. The paper's goal is the last 10
# observations; here it is the kitchen just after each of the demo's four tasks, in order
# (source `sequence`, docs/goals.md), because the expert's demos do their tasks in every
# order and a final state does not say which order was commanded. Evaluations during
# training command goals built the same way from the held-out episodes and keep the best by
# the tasks done in the commanded order (goal_tasks_mean).
tokenizer:
  chunk: 1
  layers: 2
  codebook_size: 32
  latent_dim: 512
  hidden_dim: 128
  steps: 3000
  batch_size: 1024
  holdout_fraction: 0.05
policy:
  obs_window: 10
  n_layer: 6
  n_head: 6
  n_embd: 120
  beta: 0.1
  dropout: 0.0
  autoregressive: true
  offset_codes: "true"
goal:
  window: 10
  source: sequence
train:
  steps: 10000
  batch_size: 256
  lr: 0.0003
  checkpoint_every: 1000
  keep_checkpoints: 10
  # Held-out demos give the evaluations' commanded goals (and none of the training's).
  holdout_fraction: 0.05
  eval_every: 2000
  eval_episodes: 20
  seed: 0
