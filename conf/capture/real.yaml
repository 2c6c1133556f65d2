# The paper's real-capture setup (Sec. 5.1.2): about 40 deg FOV, h_N = 4, h_F = 12.
near: 4.0
far: 12.0
resolution: 256
lamp_intensity: 16.0
gamma: 2.2
exposure_ratio: 1.0  # near exposure / far exposure; set from the photos' metadata
