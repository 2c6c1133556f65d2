# Per-pixel inverse rendering through the differentiable renderer (see plugins/baseline/optim.py).
name: optim
inputs: near_far  # near_far | near_n (n near-field shots at random flash positions)
n: 20
iterations: 300
lr: 0.05
smoothness: 0.01  # weight of the total-variation prior
init: null  # a bundle whose prediction starts the optimisation (null: constant maps)
seed: 0
