# No relation map (the paper's "w/o RE" ablation); K_L and the mask are still computed.
name: none
kl: centre
window: 1
threshold: 0.95
mask_from: denoised  # M_R of the denoised pair, or raw: of the undenoised captures
heights: nominal  # nominal: the geometry of capture.near; kl: of the h_N the measured K_L implies
height_range: [0.5, 2.0]  # plausible kl heights (x capture.near); outside: capture.near
