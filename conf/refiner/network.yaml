# Test-time adaptation of the predictor to the capture (plugins/refiner/network.py).
name: network
iterations: 20  # Adam steps on the predictor's weights
lr: 1.0e-4
layers: all  # all | decoder (everything but the encoders)
time_s: 20.0  # stop after this many seconds, or after the iterations, whichever first
prior:  # weight of each map's squared network-space distance to the estimate (tuned on
  # the validation files, benchmarks/RESULTS.md: weak d and r priors trade them for n, s)
  normal: 1.0
  diffuse: 10.0
  roughness: 10.0
  specular: 1.0
target: raw  # raw: fit the photos | denoised: fit the model's denoised images
saturation: 0.95  # input pixels brighter than this (RGB max) are over-exposed: not fitted
max_size: 288  # whole-image adaptation up to this size; larger: a random window per step
tile: ${infer.tile}  # tiling of the adapted network's final estimate
overlap: ${infer.overlap}
seed: 0  # the windows of large captures
positions: free  # fixed: flash/camera at (0, 0, h) | free: fit each shot's offset (hand-held)
position_sigma: [0.2, 0.2, 1.0]  # typical hand-held offsets x, y, z (CONVENTIONS section 5)
position_prior: 0.0  # weight of the offsets' squared size in units of position_sigma
