# @package _global_
# The default model's GPU recipe (issue 12): one joint-stage extension of the shipped
# default (its predictor) inside a single 9-minute call on one H100/H200: 256-px crops
# (whole samples), a large batch, bf16 autocast, a bank of procedural materials built on
# the GPU machine's 16 cores, EMA weights, a hard time budget. The bundle lands in
# DIR/bundle ($OUT/run/bundle with the device tool); ship it only if it validates better:
#   python -m nfp task=train +experiment=gpu_default hydra.run.dir=$OUT/run
# Toy scale on a CPU (the test suite does this): add device=cpu trainer.accelerator=cpu
#   trainer.precision=32-true data.batch_size=2 data.resolution=32 data.sample_size=32
#   data.bank=4 data.num_workers=0 train.steps.joint=2
defaults:
  - extend_default
  - _self_
device: cuda
data:
  batch_size: 32
  resolution: 256
  sample_size: 256
  bank: 6000  # about 90 s on 16 cores
  bank_workers: 14
  num_workers: 6
  curriculum: []
train:
  steps: {joint: 6000}  # an upper bound: the lr cosine ends with max_minutes, however fast
  lr: 3.0e-4
  max_minutes: 6.5  # + bank, start-up, final validation and export inside 9 minutes
  threads: null
  val_every: 1000
  ckpt_every: 1000
trainer:
  accelerator: gpu
  precision: bf16-mixed
