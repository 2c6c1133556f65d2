# Training on seeded procedural materials; validation and test on two other fixed procedural sets.
sources:  # weighted mix; kind: material (a material plugin) | folder (Deschaintre PNGs)
  - {kind: material, name: procedural, seed: 0, kinds: null, metallic_fraction: 0.3, weight: 1.0}
# Validation materials are never test materials: checkpoints are chosen on them.
val_sources:
  - {kind: material, name: procedural, seed: 4243, kinds: null, metallic_fraction: 0.3, weight: 1.0}
eval_sources:  # the test set
  - {kind: material, name: procedural, seed: 7919, kinds: null, metallic_fraction: 0.3, weight: 1.0}
root: null  # a Deschaintre-format folder, for data=deschaintre
seed: 0  # training sample i is drawn from (seed, i)
val_seed: 1000
test_seed: 2000
val_size: 16
# data.batch_size and data.resolution (the training crop size) are the budget: scale= sets them.
test_size: 122  # the paper's 122 test scenes
# Crops smaller than this are windows of a sample this wide: rendered with the geometry of
# their place in it, procedural materials generated at this size (test sets are whole).
sample_size: ${capture.resolution}
num_workers: 0
# > 0: training's procedural sources come from a bank of this many materials of
# data.sample_size px, generated once and cached on disk (nfp/learn/bank.py; $NFP_CACHE/banks).
bank: 0
bank_workers: 2  # processes that build a missing bank
clean_fraction: 0.0  # fraction of training samples whose "hand-held" captures are ideal
curriculum: []  # crop px by training progress, e.g. [[0.6, 128], [0.9, 256]] (data.resolution before)
inputs: near_far  # near_far | near_near | far_far (Sec. 5.2.1)
second_offset: 0.5  # x of the second shot in the single-distance input modes
quantize_bits: 8  # LDR captures are 8-bit (0 keeps floats)
