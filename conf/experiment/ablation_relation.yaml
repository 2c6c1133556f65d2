# @package _global_
# The relation map variants: the paper's Eq. 5, the released code's, and ours (exact).
defaults:
  - override /task: experiment
study:
  name: ablation_relation
  stages: [predictor]
  variants:
    paper: [relation=paper]
    reference: [relation=reference, predictor.normalised_relation=true]
    exact: [relation=exact]
