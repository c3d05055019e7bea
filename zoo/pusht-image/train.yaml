# The recipe of zoo:pusht-image (see make.sh): zoo:pusht's tokenizer and GPT, observing the
# recorded 96x96 frames (`img`) and the agent position (`agent_pos`) through the compact CNN,
# sized for a 2-core CPU: batch 64, about 0.3 s a step, resumable (--resume, resume.sh).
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
observation:
  cameras: [img]
  state: [agent_pos]
  encoder:
    kind: compact
    feature_dim: 64
    crop: 84
    # About 2x faster to train than the default widths at 320 images a step
    # (benchmarks/performance/encoder_speed.py --train --channels 16 32 64 64).
    channels: [16, 32, 64, 64]
train:
  steps: 40000
  batch_size: 64
  lr: 0.0003
  checkpoint_every: 1000
  keep_checkpoints: 40
  # The learning curve: 20 episodes on the selection seeds 200000.. every 2000 steps.
  eval_every: 2000
  eval_episodes: 20
  seed: 0
