# @package _global_
# Minutes-long runs on a laptop CPU: small networks, small batches, few steps.
defaults:
  - override /model: small
train:
  steps: {denoiser: 500, predictor: 1000, joint: 300}  # about 5-10 minutes each on 2 cores
  val_every: 250
  ckpt_every: 250
data:
  batch_size: 4
  val_size: 16
  resolution: 64  # training crops: windows of 256-px samples (data.sample_size)
