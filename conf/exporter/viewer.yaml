# Self-contained WebGL 2 relighting viewer, viewer.html (plugins/exporter/viewer.py).
name: viewer
title: null  # the page's title; null = the output folder's name
camera_height: ${capture.near}  # the fixed camera at (0, 0, h): the near photo's
lamp_intensity: ${capture.lamp_intensity}  # E of the point light (CONVENTIONS section 3)
display_size: 512  # CSS width of the canvas in pixels; its resolution is the maps' resolution
