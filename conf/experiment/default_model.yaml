# @package _global_
# The shipped default model (MODEL_CARD.md): the model=small two-branch predictor trained
# on procedural materials plus crops of 3/4 of the Deschaintre folder, then evaluated,
# with the mean baseline, on the held-out files and on the procedural test set.
# Re-run exactly: python -m nfp +experiment=default_model hydra.run.dir=DIR
# (the bundle is DIR/shared/predictor/bundle). The 64-px denoiser and joint stages
# (study.stages=[denoiser,predictor,joint]) made the maps worse at 256 px: MODEL_CARD.md.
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
  stages: [predictor]
  train_once: true
  variants:
    ours_deschaintre: []
    mean_deschaintre: [baseline=mean]
    ours_procedural: ["data.eval_sources=[{kind: material, name: procedural, seed: 7919, metallic_fraction: 0.3}]", data.test_size=122]
    mean_procedural: [baseline=mean, "data.eval_sources=[{kind: material, name: procedural, seed: 7919, metallic_fraction: 0.3}]", data.test_size=122]
