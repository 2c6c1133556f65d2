# Hand-held capture noise (paper Sec. 3.2.4); see plugins/noise/handheld.py for the parametrisation.
name: handheld
xy_std: 0.2  # std of the flash/camera offset along x and y
z_std: 1.0  # std of the offset along z
min_height: 0.5  # the offset height is floored at this fraction of h
sigma_mean_near: 0.001  # linear-space mean of the near image's noise level
sigma_mean_far: 0.005  # linear-space mean of the far image's noise level
sigma_std: 0.03  # linear-space std of both noise levels
sigma_max: 0.1  # cap on a drawn noise level
position_scale: 1.0  # multiplies the offsets (0 = none, 1 = training range)
snr_scale: 1.0  # multiplies the noise level
