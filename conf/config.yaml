# nfp primary config. Groups pick plugins by name; see `python -m nfp --help`.
defaults:
  - nfp_schema
  - task: demo
  - capture: synthetic
  - material: procedural
  - relation: exact
  - noise: handheld
  - _self_

seed: 0
device: cpu
albedo_gamma: 1.0
plugin_dirs: []

hydra:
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
