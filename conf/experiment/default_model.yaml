# @package _global_
# The shipped default model (MODEL_CARD.md): the model=small NAFNet denoiser and two-branch
# predictor, trained on procedural materials plus crops of 3/4 of the Deschaintre folder
# (stage 1 separately, then jointly on hand-held captures), then evaluated, with the mean
# baseline, on the held-out files and on the procedural test set, with ideal and with
# hand-held inputs.
# Re-run exactly: python -m nfp +experiment=default_model hydra.run.dir=DIR
# DIR/shared/joint/bundle is the first default (session 4), which +experiment=extend_default
# runs extended into nfp/models/default (since session 21 without its denoiser); DIR/shared/
# predictor/bundle (stage 1) is nfp/models/predictor_only.
defaults:
  - override /task: experiment
  - override /data: deschaintre_split
data:
  root: ../shared/data/deschaintre2018
  batch_size: 8
train:
  steps: {denoiser: 1500, predictor: 3000, joint: 600}
  val_every: 500
  ckpt_every: 500
study:
  name: default_model
  stages: [denoiser, predictor, joint]
  train_once: true
  variants:
    ours_deschaintre: []
    mean_deschaintre: [baseline=mean]
    ours_procedural: ["data.eval_sources=[{kind: material, name: procedural, seed: 7919, metallic_fraction: 0.3}]", data.test_size=122]
    mean_procedural: [baseline=mean, "data.eval_sources=[{kind: material, name: procedural, seed: 7919, metallic_fraction: 0.3}]", data.test_size=122]
    ours_deschaintre_hh: [eval.inputs=handheld]
    ours_procedural_hh: [eval.inputs=handheld, "data.eval_sources=[{kind: material, name: procedural, seed: 7919, metallic_fraction: 0.3}]", data.test_size=122]
