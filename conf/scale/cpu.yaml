# @package _global_
# Minutes-long runs on a laptop CPU: small networks, small batches, few steps.
defaults:
  - override /model: small
train:
  steps: {denoiser: 300, predictor: 300, joint: 100}
  val_every: 100
  ckpt_every: 100
data:
  batch_size: 4
  val_size: 16
  resolution: 64  # training crops (capture.resolution stays 256 for rendering)
