# One global shift per channel of d, r, s (7 numbers) fitted to the photos
# (plugins/refiner/scales.py): corrects a map that is off as a whole, keeps the detail.
name: scales
iterations: 100  # Adam steps on the 7 shifts (and the shots' offsets with positions: free)
lr: 0.05
size: 128  # the fit's resolution: the photos area-downsampled to it
maps: [diffuse, roughness, specular]  # the maps that get shifts
shift_prior: 0.03  # weight of the squared shifts (tuned on validation: benchmarks/RESULTS.md)
time_s: 30.0  # stop after this many seconds, or after the iterations, whichever first
target: raw  # raw: fit the photos | denoised: fit the model's denoised images
saturation: 0.95  # input pixels brighter than this (RGB max) are over-exposed: not fitted
positions: free  # fixed: flash/camera at (0, 0, h) | free: fit each shot's offset (hand-held)
position_sigma: [0.2, 0.2, 1.0]  # typical hand-held offsets x, y, z (CONVENTIONS section 5)
position_prior: 0.0  # weight of the offsets' squared size in units of position_sigma
