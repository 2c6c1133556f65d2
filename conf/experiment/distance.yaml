# @package _global_
# Sec. 5.2.3 / Fig. 9: one model per capture distance. Sweep it and aggregate:
#   python -m nfp -m +experiment=distance capture.far=6,8,10,12,14
#   python -m nfp -m +experiment=distance capture.near=2.414,3,4,5,6 capture.far=10
#   python -m nfp task=aggregate input.sweep=outputs/multirun/DATE/TIME
defaults:
  - override /task: experiment
study:
  name: distance
  stages: [predictor]
  variants:
    model: []
