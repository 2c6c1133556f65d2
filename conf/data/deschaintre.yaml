# Procedural materials mixed with augmented crops of a Deschaintre-format folder
# (data.root=DIR); test on the folder's centre crops, validation on procedural's unseen set.
defaults:
  - procedural
  - _self_
sources:
  - {kind: material, name: procedural, seed: 0, kinds: null, metallic_fraction: 0.3, weight: 1.0}
  - {kind: folder, root: "${data.root}", weight: 1.0}
eval_sources:
  - {kind: folder, root: "${data.root}", weight: 1.0}
root: ???
test_size: null  # every file of the folder
