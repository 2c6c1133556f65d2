# @package _global_
# The paper's budget (Sec. 4.1): 400K iterations per stage-1 network, 100K joint, 256 px.
defaults:
  - override /model: paper
train:
  steps: {denoiser: 400000, predictor: 400000, joint: 100000}
  val_every: 5000
  ckpt_every: 5000
data:
  batch_size: 8
  num_workers: 8
  resolution: 256
trainer:
  precision: bf16-mixed
