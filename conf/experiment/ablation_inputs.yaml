# @package _global_
# Sec. 5.2.1 / Fig. 7: near+near, far+far and near+far inputs (single branch, no relation).
defaults:
  - override /task: experiment
study:
  name: ablation_inputs
  stages: [predictor]
  variants:
    near_near: [data.inputs=near_near, relation=none, predictor=single_branch]
    far_far: [data.inputs=far_far, relation=none, predictor=single_branch]
    near_far: [data.inputs=near_far, relation=none, predictor=single_branch]
