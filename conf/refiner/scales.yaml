# One global shift per channel of d (3), s (3) and, optionally, r (1), fitted to the photos
# (plugins/refiner/scales.py): corrects a map that is off as a whole, keeps the detail.
# Shots at the nominal positions (tripod, synthetic captures): positions=fixed and
# maps=[diffuse,roughness,specular] gain more (benchmarks/RESULTS.md, "refiner=scales").
name: scales
iterations: 100  # Adam steps on the shifts (and the shots' offsets with positions: free)
lr: 0.05
size: 128  # the fit's resolution: the photos area-downsampled to it
maps: [diffuse, specular]  # the maps that get shifts (a hand-held shot's height and r trade)
shift_prior: 0.03  # weight of the squared shifts (tuned on validation: benchmarks/RESULTS.md)
time_s: 30.0  # stop after this many seconds, or after the iterations, whichever first
target: raw  # raw: fit the photos | denoised: fit the model's denoised images
saturation: 0.95  # input pixels brighter than this (RGB max) are over-exposed: not fitted
positions: free  # fixed: flash/camera at (0, 0, h) | free: fit each shot's offset (hand-held)
position_sigma: [0.2, 0.2, 1.0]  # typical hand-held offsets x, y, z (CONVENTIONS section 5)
position_prior: 0.0  # weight of the offsets' squared size in units of position_sigma
