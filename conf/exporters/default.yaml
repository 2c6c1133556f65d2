# The exporter plugins' configs (conf/exporter/NAME.yaml); infer.exporters picks the ones
# that run, e.g. exporters.viewer.display_size=768. Another exporter (a plugin folder's):
# +exporter@exporters.NAME=NAME infer.exporters=[gltf,NAME].
defaults:
  - /exporter@gltf: gltf
  - /exporter@viewer: viewer
  - _self_
