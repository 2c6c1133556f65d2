# Distributed data parallel: trainer.devices=N per node, trainer.num_nodes=M.
defaults:
  - default
  - _self_
strategy: ddp
devices: 2
num_nodes: 1
