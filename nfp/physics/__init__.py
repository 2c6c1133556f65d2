"""The physics layer: SVBRDF maps, the exact renderer, the relation map, capture noise, error
metrics, procedural textures. Imports nothing of nfp above the base (errors, registry,
plugins).
"""
