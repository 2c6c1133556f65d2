"""The learning layer: networks, the material model and its bundles, tiled estimation,
refiners, training data, the material bank and the Lightning stages.
"""
