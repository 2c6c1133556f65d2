# NAFNet denoiser (Sec. 3.2.4); sizes from the model preset.
name: nafnet
sizes: ${model}  # U-Net sizes of the model preset
residual: true  # predict a correction of the noisy input
