"""The capture layer: real photo pairs (registration, the material square, capture-quality
checks).
"""
