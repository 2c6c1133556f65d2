# Predict the mean maps of the training materials (sanity floor).
name: mean
samples: 64
material: {name: procedural, seed: 0}
