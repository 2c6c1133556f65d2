# Our two-branch predictor (Sec. 3.2.2); sizes from the model preset (model=small | paper).
name: two_branch
sizes: ${model}  # U-Net sizes of the model preset
normalised_relation: false  # true with relation=reference (maps already in [0, 1])
