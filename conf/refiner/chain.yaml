# Refiners one after the other, each from the previous one's maps (plugins/refiner/chain.py).
name: chain
steps:  # refiner configs: {name: ..., parameters over conf/refiner/NAME.yaml}
  - {name: network, time_s: 10.0}
  - {name: maps, time_s: 10.0}
