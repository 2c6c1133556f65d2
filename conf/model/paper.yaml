# Network sizes of the paper / the release: width 32, encoder [2,2,4,8], middle 12, decoder [2,2,2,2].
width: 32
enc_blocks: [2, 2, 4, 8]
middle_blocks: 12
dec_blocks: [2, 2, 2, 2]
