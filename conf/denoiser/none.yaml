# No denoiser: captures pass through.
name: none
