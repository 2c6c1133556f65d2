# No relation map (the paper's "w/o RE" ablation); K_L and the mask are still computed.
name: none
kl: centre
window: 1
threshold: 0.95
mask_from: denoised  # M_R of the denoised pair, or raw: of the undenoised captures
