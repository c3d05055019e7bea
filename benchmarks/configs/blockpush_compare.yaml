# BlockPush comparison base: the shipped recipe (src/vqbet_cli/recipes/blockpush.yaml, as
# trained in runs/bp-n003) plus each baseline's section sized for BlockPush. Used as
#   vqbet train --stage all --config benchmarks/configs/blockpush_compare.yaml --run runs/bp-cmp
#   vqbet ablate --run runs/bp-cmp --methods bc,bet,diffusion-t,diffusion-c --seeds 1 --episodes 100
data: runs/data/blockpush-n003.zarr
tokenizer:
  chunk: 1
  layers: 2
  codebook_size: 8
  latent_dim: 256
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
  obs_window: 3
  n_layer: 4
  n_head: 4
  n_embd: 72
  dropout: 0.1
  beta: 0.1
  primary_weight: 1.0
  offset_weight: 10.0
  offset_codes: sampled
  focal_gamma: 2.0
  autoregressive: false
  offset: true
  head_hidden: 256
train:
  steps: 20000
  batch_size: 256
  lr: 0.0006
  weight_decay: 0.0002
  warmup_steps: 500
  grad_clip: 1.0
  checkpoint_every: 1000
  keep_checkpoints: 2
  log_every: 50
  holdout_fraction: 0.0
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
diffusion:
  obs_window: 3
  chunk: 8
  hidden: 128
