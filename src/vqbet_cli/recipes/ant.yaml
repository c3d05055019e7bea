# Multimodal Ant at the paper's size (VQ-BeT's hyper-parameter table): observation window
# 100 (5 s: the observation does not say which corners are done), action chunk 1, 10 codes
# per layer, latent 512, GPT 6 layers / 6 heads / 120 wide, beta 0.6. The paper trains 300
# epochs at lr 5.5e-5 on a GPU; here steps of batch 256 at Kitchen's lr 3e-4, evaluated
# while training on seeds 200000.. to choose the checkpoint.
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
  obs_window: 100
  n_layer: 6
  n_head: 6
  n_embd: 120
  beta: 0.6
  dropout: 0.0
train:
  steps: 10000
  batch_size: 256
  lr: 0.0003
  checkpoint_every: 500
  keep_checkpoints: 10
  eval_every: 2000
  eval_episodes: 50
  eval_seed: 200000
