# Train one stage (stage=denoiser | predictor | joint) and export an inference bundle.
name: train
