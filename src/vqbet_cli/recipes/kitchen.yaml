# Franka Kitchen at the paper's size (VQ-BeT's hyper-parameter table): observation window 10,
# action chunk 1, latent 512, GPT 6 layers / 6 heads / 120 wide, beta 0.1, no dropout (it only
# slowed the GPT at this budget). Three changes from the paper, all for Kitchen's one shared
# start posture, where the first action alone names the first task (docs/results.md, "The
# first action"): 32 codes per layer (with 16, tasks share code pairs at the start),
# autoregressive code heads (independent ones pair one task's primary code with another's
# secondary), and the offset learnt on the target's own codes (learnt on sampled codes, it
# moves every first action to one burner-bound compromise). 10000 steps: about an hour on a
# 2-core CPU for the expert's 1132 episodes (the paper: 1000 epochs on a GPU). Not yet at
# the 3 of 4 tasks zoo:kitchen needs.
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
train:
  steps: 10000
  batch_size: 256
  lr: 0.0003
  checkpoint_every: 1000
