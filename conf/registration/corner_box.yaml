# The 4 inner corners of a square frame around the sample (the paper's fallback).
name: corner_box
frame: dark  # the frame's colour against sample and ground: dark | light
max_side: 1024  # long side (px) the coarse frame detection sees
band: 0.25  # widest frame band (share of the side) searched at the near photo's edges
