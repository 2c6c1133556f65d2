# Single-branch predictor (the paper's "w/o TBNet"); sizes from the model preset.
name: single_branch
sizes: ${model}  # U-Net sizes of the model preset
normalised_relation: false  # true with relation=reference (maps already in [0, 1])
