# Synthetic defaults of the paper (Sec. 5.1.1): h_N = 2.414 (about 60 deg diagonal FOV), h_F = 10.
near: 2.414
far: 10.0
resolution: 256
lamp_intensity: 16.0
gamma: 2.2
exposure_ratio: 1.0
