# Single-image baseline: the near photo only (Deschaintre et al. 2018-like); sizes from the model preset.
name: single_image
sizes: ${model}
