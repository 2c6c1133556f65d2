# @package _global_
# Sec. 5.2.2 / Fig. 8: the effect of relation extraction (RE) and the two-branch network.
defaults:
  - override /task: experiment
study:
  name: ablation_te
  stages: [predictor]
  variants:
    wo_re: [relation=none, predictor=single_branch]
    wo_tbnet: [predictor=single_branch]
    full: []
