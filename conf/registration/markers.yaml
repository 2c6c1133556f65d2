# ArUco / AprilTag markers seen in both photos, matched by id + RANSAC homography.
name: markers
dictionary: DICT_APRILTAG_36h11  # OpenCV dictionary: DICT_APRILTAG_36h11, DICT_4X4_50, ...
max_side: 2048  # long side (px) the detector sees; null: full size
threshold_px: 3.0  # RANSAC inlier threshold, near pixels at detection size
min_markers: 1  # common markers needed (4 corners each)
