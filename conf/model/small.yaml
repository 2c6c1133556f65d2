# Same structure as the paper's networks with fewer, narrower blocks: trains on a CPU.
width: 16
enc_blocks: [1, 1, 1, 1]
middle_blocks: 1
dec_blocks: [1, 1, 1, 1]
