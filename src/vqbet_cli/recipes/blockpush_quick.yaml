# `vqbet quickstart`: BlockPush at the paper's model size, trained briefly so the whole
# pipeline (collect, tokenize, train, evaluate) ends within minutes on a laptop CPU.
tokenizer:
  chunk: 1
  layers: 2
  codebook_size: 8
  latent_dim: 256
  hidden_dim: 128
  steps: 1000
  batch_size: 1024
  holdout_fraction: 0.05
policy:
  obs_window: 3
  n_layer: 4
  n_head: 4
  n_embd: 72
  beta: 0.1
train:
  steps: 7000
  batch_size: 256
  lr: 0.0006
  checkpoint_every: 1000
