# nfp primary config. Groups pick plugins by name; see `python -m nfp --help`.
# `_self_` comes first: the groups below (and +experiment=...) override these values.
defaults:
  - nfp_schema
  - _self_
  - task: demo
  - capture: synthetic
  - material: procedural
  - relation: exact
  - noise: handheld
  - registration: sift  # real photos: far -> near frame
  - denoiser: nafnet
  - predictor: two_branch
  - model: small
  - data: procedural
  - trainer: default
  - metrics: default
  - exporters: default  # exporter configs; infer.exporters picks which run
  - baseline: null  # task=eval: baseline=mean | optim instead of a checkpoint
  - refiner: none  # test-time refinement of the estimate: none | maps | network
  - scale: cpu

seed: 0
device: cpu
albedo_gamma: 1.0
plugin_dirs: []
verbose: false  # true: print the resolved config (always saved as config_resolved.yaml)
stage: predictor  # training stage: denoiser | predictor | joint

checkpoint: null  # task=eval: a bundle folder to evaluate (or use baseline=NAME)
infer:
  resolution: 256  # working resolution; above `tile` the model runs on overlapping tiles
  tile: 288  # tile size of tiled inference: with the overlap, tiles advance by 256 px, so
  # power-of-two images tile with no partial tiles (time grows with the pixel count)
  overlap: 32  # overlap of neighbouring tiles, blended with a raised cosine
  strict: false  # refuse photos declared at other capture distances than the model's
  exporters: [gltf, viewer]  # exporter plugins run after the maps are written
  denoiser_weights: null  # with a released checkpoint: its denoiser file (net_denoise_real.pth)
camera:  # task=plan: camera.fov (diagonal, degrees) or camera.focal_mm + camera.sensor_mm
  fov: null
  aspect: 1.3333  # photo aspect ratio (4:3 phones)
  focal_mm: null
  sensor_mm: null  # the sensor's short side
  sample_cm: 10.0  # side of the sample square
quality:  # capture check thresholds (nfp.capture.quality.QualityConfig), e.g. quality.min_inliers=60
  gamma: ${capture.gamma}  # display encoding the level checks use
eval:
  resolution: 256  # test crops (the protocol's 256)
  inputs: ideal  # ideal | handheld: the captures the methods receive
  grid_rows: 6  # materials shown in grid.png

train:
  steps: {denoiser: 300, predictor: 300, joint: 100}  # per stage; set by scale=
  max_steps: ${train.steps.${stage}}
  lr: null  # null: 5e-4 in stage 1, 1e-4 in the joint stage (cosine to lr_min)
  lr_min: 1.0e-5
  val_every: 100  # validation every N steps
  ckpt_every: 100  # checkpoint every N steps (checkpoints/last.ckpt is always kept)
  resume: false  # continue from checkpoints/last.ckpt of this hydra.run.dir
  render_weight: 1.0  # joint stage: weight of the rendering loss
  render_views: 3  # joint stage: random light/view configurations per sample
  denoise_weight: 0.0  # joint stage: weight of the denoiser's L1 to the clean captures
  normal_weight: 0.0  # predictor/joint stages: weight of the normals' angular loss (1 - cos)
  stage1_render_weight: 0.0  # predictor stage: weight of the rendering loss
  ema: 0.0  # decay of the weights' moving average used for validation and the bundle (0: off)
  max_minutes: null  # stop after this many minutes (then bundle, like a finished run)
  threads: null  # torch threads of the training process (null: torch's default)
  init:  # joint stage: stage-1 results (bundle folders or .ckpt files)
    denoiser: null
    predictor: null

hydra:
  output_subdir: null  # nfp writes .hydra/ itself, after the task accepts the run folder
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  help:
    app_name: nfp
    header: |
      nfp: near/far flash-pair SVBRDF capture (NFPLight and beyond).

      Usage: python -m nfp [GROUP=OPTION ...] [KEY=VALUE ...] [+experiment=NAME]
             python -m nfp -m KEY=V1,V2,...      (multirun sweep)
    footer: |
      Examples:
        python -m nfp                                  # the demo
        python -m nfp task=render input.maps=FILE.png hydra.run.dir=OUT
        python -m nfp task=plugins                     # every registered plugin
        python -m nfp -m capture.far=6,8,10            # a sweep under outputs/multirun/
      Override any key with KEY=VALUE; add --cfg job to print the composed config.
    template: |
      ${hydra.help.header}
      == Config groups ==
      Choose one option per group (GROUP=OPTION):

      $APP_CONFIG_GROUPS

      == Config ==
      The composed config (override any key):

      $CONFIG

      ${hydra.help.footer}
