# @package _global_
# Table 1: ours against the baselines, on the same test set, seeds and metrics.
defaults:
  - override /task: experiment
study:
  name: baselines
  stages: [predictor]
  variants:
    ours: []
    single_image: [predictor=single_image]
    mean: [baseline=mean]
    optim_2: [baseline=optim, baseline.inputs=near_far]
    optim_20: [baseline=optim, baseline.inputs=near_n, baseline.n=20]
