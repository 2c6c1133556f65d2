# Single-branch predictor (the paper's "w/o TBNet"); sizes from the model preset.
name: single_branch
width: ${model.width}
enc_blocks: ${model.enc_blocks}
middle_blocks: ${model.middle_blocks}
dec_blocks: ${model.dec_blocks}
normalised_relation: false  # true with relation=reference (maps already in [0, 1])
