# Conditional BlockPush: the shipped BlockPush recipe (src/vqbet_cli/recipes/blockpush.yaml)
# with the paper's goal window of 3, each training window's goal the last 3 observations of
# its own demonstration (blocks in their targets). The data are zoo:blockpush's last round:
# oracle demos, two thirds of them begun by the unconditioned zoo:blockpush and finished by
# the oracle (docs/blockpush.md, "takeover"). Evaluations command an assignment of blocks to
# targets drawn from the held-out demos and keep the best by the commanded success. The
# baselines' sections make it the base of the conditional comparison:
#   vqbet data collect --env blockpush --episodes 3000 --workers 2 --noise 0.003 \
#     --takeover zoo:blockpush --takeover-share 0.67 --out runs/data/blockpush-goal.zarr
#   vqbet train --stage all --data runs/data/blockpush-goal.zarr --run runs/bp-goal \
#     --config benchmarks/configs/blockpush_goal.yaml --device cpu
#   vqbet ablate --run runs/bp-goal --methods bc,bet,c-beso,cfg-beso --seeds 1 --episodes 100
tokenizer:
  chunk: 1
  layers: 2
  codebook_size: 8
  latent_dim: 256
  hidden_dim: 128
  steps: 3000
  batch_size: 1024
  holdout_fraction: 0.05
policy:
  obs_window: 3
  n_layer: 4
  n_head: 4
  n_embd: 72
  beta: 0.1
goal:
  window: 3
  source: final
train:
  steps: 20000
  batch_size: 256
  lr: 0.0006
  checkpoint_every: 1000
  keep_checkpoints: 5
  # Held-out demos give the evaluations' commanded goals (and none of the training's).
  holdout_fraction: 0.05
  eval_every: 5000
  eval_episodes: 50
  seed: 0
bc:
  obs_window: 3
  chunk: 1
  hidden: 256
  layers: 3
  dropout: 0.0
bet:
  obs_window: 3
  chunk: 1
  bins: 24
  n_layer: 4
  n_head: 4
  n_embd: 72
  head_hidden: 256
beso:
  obs_window: 3
  chunk: 4
  hidden: 128
  n_layer: 4
  n_head: 4
