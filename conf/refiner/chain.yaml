# Refiners one after the other, each from the previous one's maps (plugins/refiner/chain.py).
name: chain
steps:  # refiner configs: {name: ..., parameters over conf/refiner/NAME.yaml}
  # The network step's priors are stronger than refiner=network's own (tuned on validation,
  # benchmarks/RESULTS.md, session 19: its weak n and s priors made the files' S 10 % worse).
  - {name: network, time_s: 10.0, prior: {normal: 10.0, diffuse: 10.0, roughness: 10.0, specular: 30.0}}
  - {name: maps, time_s: 10.0}
