# Relation map, 'reference' variant (CONVENTIONS section 4).
name: reference
kl: centre  # K_L: nominal | centre | auto (centre = the paper's centre-pixel ratio)
window: 1  # side of the central window for K_L (20 for real captures)
threshold: 0.95  # over-exposure mask threshold
eps: 1.0e-4  # unused: the release floors its normalised denominator at 1e-5
clip_level: 0.99  # value at which a pixel counts as saturated for K_L
min_unsaturated: 0.5  # auto: unsaturated fraction of the window needed to trust it
mask_from: denoised  # M_R of the denoised pair, or raw: of the undenoised captures
heights: nominal  # nominal: the geometry of capture.near; kl: of the h_N the measured K_L implies
height_range: [0.5, 2.0]  # plausible kl heights (x capture.near); outside: capture.near
