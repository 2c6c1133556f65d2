# Procedural materials plus crops of 3/4 of a Deschaintre-format folder (data.root=DIR);
# test on the held-out quarter (every 4th file, sorted by name), so the test materials are
# never trained on, nor chosen on: validation is procedural's unseen set (val_sources).
# The default model is trained this way.
defaults:
  - procedural
  - _self_
sources:
  - {kind: material, name: procedural, seed: 0, kinds: null, metallic_fraction: 0.3, weight: 1.0}
  - {kind: folder, root: "${data.root}", part: train, test_every: 4, weight: 1.0}
eval_sources:
  - {kind: folder, root: "${data.root}", part: test, test_every: 4, weight: 1.0}
root: ???
val_size: 10
test_size: null  # every held-out file
