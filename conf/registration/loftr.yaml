# kornia LoFTR dense matches + MAGSAC homography (needs pretrained weights, never downloaded).
name: loftr
weights: null  # checkpoint file; null: <torch hub dir>/checkpoints/loftr_<pretrained>.ckpt
pretrained: outdoor  # kornia weights: outdoor | indoor | indoor_new (file name, model variant)
max_side: 640  # long side (px) LoFTR sees; its cost grows with the area
confidence: 0.5  # matches below this coarse matching score are dropped
min_inliers: 12  # fewer inliers is a failure
threshold_px: 2.0  # MAGSAC++ inlier threshold, near pixels at matching size
refine_side: 512  # near long side (px) of the final ECC polish; null: none
max_corner_spread: 0.03  # share of the near side the corners may move between fits to inlier subsets; null: unchecked
device: null  # torch device; null: cuda when available, else cpu
perspective_std: 0.02  # prior std of the perspective terms (a hand-held tilt), applied to matches that pass the spread check; null: none
