# Conditional PushT: zoo:pusht's recipe (zoo/pusht/train.yaml) with the paper's goal window
# of 5, each training window's goal the last 5 observations of its own demonstration.
# Evaluations command the final block pose of a held-out demo (the environment scores
# coverage against that pose) and keep the best by that coverage. 12000 steps: zoo:pusht's
# chosen checkpoint.
#   vqbet train --stage all --data runs/data/pusht.zarr --run runs/pusht-goal \
#     --config benchmarks/configs/pusht_goal.yaml --device cpu
tokenizer:
  chunk: 5
  layers: 2
  codebook_size: 16
  steps: 6000
  holdout_fraction: 0.1
  seed: 0
policy:
  obs_window: 5
  n_layer: 6
  n_head: 6
  n_embd: 120
  beta: 0.1
  head_hidden: 128
goal:
  window: 5
  source: final
train:
  steps: 12000
  batch_size: 256
  lr: 0.0003
  checkpoint_every: 2000
  keep_checkpoints: 6
  holdout_fraction: 0.1
  eval_every: 4000
  eval_episodes: 50
  seed: 0
bc:
  obs_window: 5
  chunk: 5
  hidden: 256
  layers: 3
bet:
  obs_window: 5
  chunk: 5
  n_layer: 6
  n_head: 6
  n_embd: 120
beso:
  obs_window: 2
  chunk: 8
