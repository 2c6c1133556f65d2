# OpenCV SIFT + ratio test + MAGSAC homography (offline; the default).
name: sift
max_side: 1600  # long side (px) the detector sees; null: full size
ratio: 0.75  # Lowe's ratio test threshold
min_inliers: 12  # fewer inliers is a failure
threshold_px: 2.0  # MAGSAC++ inlier threshold, near pixels at detection size
max_features: 20000  # keypoints kept per image, strongest first (0: all)
contrast_thresholds: [0.04, 0.01]  # SIFT contrast thresholds, tried in turn while matches are few
refine_side: 512  # near long side (px) of the final ECC polish; null: none
images: [plain, flat]  # grey images tried in turn (flat: log luminance without the flash's shading)
max_corner_spread: 0.03  # share of the near side the corners may move between fits to inlier subsets; null: unchecked
perspective_std: 0.02  # prior std of the perspective terms (a hand-held tilt), applied to matches that pass the spread check; null: none
