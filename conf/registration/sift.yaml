# OpenCV SIFT + ratio test + MAGSAC homography (offline; the default).
name: sift
