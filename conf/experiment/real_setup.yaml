# @package _global_
# The paper's real-capture distances (h_N = 4, h_F = 12) with a 20 x 20 K_L window.
defaults:
  - override /capture: real

relation:
  window: 20
