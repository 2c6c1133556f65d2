# Relation map, 'exact' variant (ours): gain K_L K_theta^3, albedo-invariant on flat samples.
name: exact
kl: auto  # nominal | centre | auto (centre when the window is unsaturated, else nominal)
window: 16  # side of the central K_L window: its mean averages the raw pixels' noise out
threshold: 0.95
eps: 1.0e-4
clip_level: 0.99
min_unsaturated: 0.5
mask_from: denoised  # M_R of the denoised pair, or raw: of the undenoised captures
heights: nominal  # nominal: the geometry of capture.near; kl: of the h_N the measured K_L implies
height_range: [0.5, 2.0]  # plausible kl heights (x capture.near); outside: capture.near
