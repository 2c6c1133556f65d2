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
  - refiner: none  # test-time refinement of the estimate: none | maps | network | chain | scales
  - scale: cpu

# Values live in one place (nfp/app/config.py says which): the sections below that are
# config groups hold them in their YAML; the others (infer, train, eval, camera, input,
# quality, seed, device, ...) have their defaults, with comments, in nfp/app/config.py.
quality:  # capture check thresholds (nfp.capture.quality.QualityConfig), e.g. quality.min_inliers=60
  gamma: ${capture.gamma}  # display encoding the level checks use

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
