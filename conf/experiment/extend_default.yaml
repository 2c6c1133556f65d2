# @package _global_
# Continual training of the shipped default model (MODEL_CARD.md, "Training history"): one
# more joint stage that starts from nfp/models/default, on a material bank, with the CPU
# recipe of issue 12: EMA weights, the normals' angular loss, clean captures mixed into the
# hand-held ones, a 64 -> 128 px crop curriculum, a time budget. Since session 21 the
# default runs no denoiser (its predictor alone validated better on ideal and hand-held
# captures; MODEL_CARD.md, "Session 21"), so only the predictor is trained. Ship the bundle
# only if it validates better:
#   python -m nfp task=train +experiment=extend_default hydra.run.dir=DIR
#   python -m nfp task=eval checkpoint=DIR/bundle data=deschaintre_split \
#       data.root=../shared/data/deschaintre2018 [eval.inputs=handheld]
defaults:
  - override /data: deschaintre_split
  - override /denoiser: none
stage: joint
data:
  root: ../shared/data/deschaintre2018
  sources:  # new procedural materials (seed 11), with the fine-relief and plain kinds, + 3/4 of the files
    - {kind: material, name: procedural, seed: 11, metallic_fraction: 0.3, weight: 1.0,
       kinds: [tiles, bricks, wood, metal_scratched, metal_dented, leather, stone, marble,
               flagstone, fabric, pitted, plain]}
    - {kind: folder, root: "${data.root}", part: train, test_every: 4, weight: 1.0}
  batch_size: 8
  sample_size: 256
  bank: 2000  # 256-px procedural materials, generated once (about 4 minutes on 2 cores)
  clean_fraction: 0.5
  curriculum: [[0.75, 128]]
train:
  init: {predictor: default}
  steps: {joint: 6000}  # an upper bound: the lr cosine ends with max_minutes if that comes first
  lr: 1.0e-4
  ema: 0.998
  normal_weight: 0.5
  max_minutes: 85
  threads: 2
  val_every: 500
  ckpt_every: 250
