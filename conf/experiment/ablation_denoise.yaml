# @package _global_
# Sec. 5.2.4 / Fig. 13: denoising and SVBRDF RMSE as the position-offset and low-SNR noise
# levels go from 0 to 100% of the training range (trained once, on the full range).
defaults:
  - override /task: experiment
eval:
  inputs: handheld
study:
  name: ablation_denoise
  stages: [denoiser, predictor, joint]
  train_once: true
  variants:
    offset_0: [noise.position_scale=0.0, noise.snr_scale=0.0]
    offset_25: [noise.position_scale=0.25, noise.snr_scale=0.0]
    offset_50: [noise.position_scale=0.5, noise.snr_scale=0.0]
    offset_75: [noise.position_scale=0.75, noise.snr_scale=0.0]
    offset_100: [noise.position_scale=1.0, noise.snr_scale=0.0]
    snr_25: [noise.position_scale=0.0, noise.snr_scale=0.25]
    snr_50: [noise.position_scale=0.0, noise.snr_scale=0.5]
    snr_75: [noise.position_scale=0.0, noise.snr_scale=0.75]
    snr_100: [noise.position_scale=0.0, noise.snr_scale=1.0]
