# MAP optimisation of the four maps from the network's estimate (plugins/refiner/maps.py).
name: maps
iterations: [100, 60, 30]  # Adam steps per pyramid level, coarse to fine (length = levels)
lr: 0.01  # Adam step in the unconstrained space (normal slopes, logits)
time_s: 20.0  # stop after this many seconds, or after the iterations, whichever first
prior:  # weight of each map's squared network-space distance to the estimate (tuned on
  # validation for the session-12 default, benchmarks/RESULTS.md, session 18: weaker n and s
  # priors let the fit tilt a metal's normals to explain its highlight; roughness 10 -> 1
  # for the session-31 default in session 32: better on all 20 validation figures; the
  # plugin's default_prior is the same, a test checks)
  normal: 10.0
  diffuse: 10.0
  roughness: 1.0
  specular: 10.0
target: raw  # raw: fit the photos | denoised: fit the model's denoised images
saturation: 0.95  # input pixels brighter than this (RGB max) are over-exposed: not fitted
max_size: 512  # finest level; larger images get the correction upsampled
positions: free  # fixed: flash/camera at (0, 0, h) | free: fit each shot's offset (hand-held)
position_sigma: [0.2, 0.2, 1.0]  # typical hand-held offsets x, y, z (CONVENTIONS section 5)
position_prior: 0.0  # weight of the offsets' squared size in units of position_sigma
