# zoo:kitchen-goal's recipe (zoo/kitchen-goal/train.yaml) on a schedule three times as long:
# 30000 steps instead of 10000, the learning rate decayed over all of them. The 10000-step
# model's selection score still rose by 0.3 tasks over its last 4000 steps
# (docs/notebook/results.md, "Conditional Kitchen"). About 5.5 hours on a 2-core CPU;
# benchmarks/goals/kitchen_long.sh trains it and resumes it where it stopped.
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
  steps: 30000
  batch_size: 256
  lr: 0.0003
  checkpoint_every: 1000
  keep_checkpoints: 12
  # Held-out demos give the evaluations' commanded goals (and none of the training's).
  holdout_fraction: 0.05
  eval_every: 5000
  eval_episodes: 20
  seed: 0
