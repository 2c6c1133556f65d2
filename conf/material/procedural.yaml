# Procedural SVBRDFs, the embedded default material source (plugins/material/procedural.py).
name: procedural
seed: 0  # base seed; material i is drawn from generator seed * 1_000_003 + i
kinds: null  # list of kinds to draw from (tiles, bricks, wood, ...); null = all kinds
metallic_fraction: 0.3  # probability that a material is metallic (metal kinds always are)
