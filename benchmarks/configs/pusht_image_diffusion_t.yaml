# Image Diffusion Policy-T beside zoo:pusht-image: the same 206 human demos' 96x96 frames and
# agent position, the same compact CNN (trained end to end), batch, learning rate, seed and
# selection seeds; Diffusion Policy's image-task shapes (window 2, chunk 8, receding horizon
# 4, DDIM 10 steps, the moving average of the weights). Its step budget is smaller than
# VQ-BeT's 40000 (docs/results.md says by how much). Used as
#   vqbet train --stage gpt --method diffusion-t --data runs/data/pusht.zarr \
#     --run runs/pusht-image-dt --config benchmarks/configs/pusht_image_diffusion_t.yaml --device cpu
#   (continued with the same command plus --resume), then
#   vqbet eval --run runs/pusht-image-dt --env pusht-image --episodes 100 --seed 100000
method: diffusion-t
diffusion:
  obs_window: 2
  chunk: 8
observation:
  cameras: [img]
  state: [agent_pos]
  encoder:
    kind: compact
    feature_dim: 64
    crop: 84
    channels: [16, 32, 64, 64]
train:
  steps: 8000
  batch_size: 64
  lr: 0.0003
  checkpoint_every: 1000
  keep_checkpoints: 10
  eval_every: 2000
  eval_episodes: 20
  seed: 0
