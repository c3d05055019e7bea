# BlockPush at the paper's size (VQ-BeT's hyper-parameter table): observation window 3,
# action chunk 1, 8 codes per layer, latent 256, GPT 4 layers / 4 heads / 72 wide, beta 0.1.
# Used by `vqbet quickstart --full` and for zoo:blockpush.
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
train:
  steps: 20000
  batch_size: 256
  lr: 0.0006
  checkpoint_every: 1000
