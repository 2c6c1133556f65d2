# Per-pixel inverse rendering through the differentiable renderer (see plugins/baseline/optim.py).
name: optim
inputs: near_far  # near_far | near_n (n near-field shots at random flash positions)
n: 20
iterations: 300
lr: 0.02
smoothness: 0.1  # weight of the total-variation prior
normal_prior: 0.1  # weight of the flat-normal prior (mean squared slope)
init: null  # a bundle whose prediction starts the optimisation (null: constant maps)
seed: 0
