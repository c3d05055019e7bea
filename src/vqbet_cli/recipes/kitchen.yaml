# Franka Kitchen at the paper's size (VQ-BeT's hyper-parameter table): observation window 10,
# action chunk 1, 16 codes per layer, latent 512, GPT 6 layers / 6 heads / 120 wide, beta 0.1.
# The training budget is cut to what a 2-core CPU trains in about an hour, about 17 epochs
# of the expert's 566 episodes (the paper: 1000 epochs at lr 5.5e-5 on a GPU). At so few
# epochs the GPT underfits, and dropout only slowed it: without it the same budget did 2.21
# tasks of 4 on the 100 reported seeds against 1.19 with 0.1 (docs/results.md). Meant for
# zoo:kitchen, which is not shipped until a policy reaches 3 of 4 tasks.
tokenizer:
  chunk: 1
  layers: 2
  codebook_size: 16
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
train:
  steps: 15000
  batch_size: 256
  lr: 0.0003
  checkpoint_every: 1000
