# NAFNet denoiser (Sec. 3.2.4); sizes from the model preset.
name: nafnet
width: ${model.width}
enc_blocks: ${model.enc_blocks}
middle_blocks: ${model.middle_blocks}
dec_blocks: ${model.dec_blocks}
residual: true  # predict a correction of the noisy input
